"""Is there a screen for pybullet's GUI? Asked before connecting: without an X server pybullet prints "cannot
connect to X server" and ends the whole process (or leaves a mission waiting on it) instead of raising."""

from __future__ import annotations

import os
import re
import socket
import sys

from qdgrasp.errors import QDGraspError


def require_display() -> None:
    """Raise QDGraspError, saying what to do, when the X display pybullet's GUI would open is not reachable."""
    if not sys.platform.startswith("linux"):
        return  # pybullet uses the native window system there
    display = os.environ.get("DISPLAY", "")
    if not display:
        raise QDGraspError(
            "--gui needs a display, and DISPLAY is not set (no X server): run on a desktop, forward X "
            "(ssh -X), start a virtual one (xvfb-run), or leave out --gui"
        )
    if not _reachable(display):
        raise QDGraspError(f"--gui: cannot connect to the X server of DISPLAY={display}; check it, or leave out --gui")


def _reachable(display: str) -> bool:
    m = re.fullmatch(r"(?P<host>[^:]*):(?P<n>\d+)(\.\d+)?", display)
    if m is None:
        return True  # a form we do not know: let pybullet try
    host, n = m.group("host"), int(m.group("n"))
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(1.0)
                s.connect(f"/tmp/.X11-unix/X{n}")
        else:
            socket.create_connection((host, 6000 + n), timeout=1.0).close()
    except OSError:
        return False
    return True
