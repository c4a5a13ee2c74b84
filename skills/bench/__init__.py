"""Perception evaluation on simulated scenes: the harness behind ``qdgrasp bench perception``."""

from __future__ import annotations

import os


def open3d():
    """Open3D (the ``bench`` extra) with one OpenMP thread unless OMP_NUM_THREADS says otherwise: its default of a
    thread per core oversubscribes a loaded machine, and its baseline times would mean nothing. ImportError when it
    is not installed, or installed without the system library it loads (Debian: ``apt install libusb-1.0-0``)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # read when Open3D's OpenMP runtime loads, at the first import
    try:
        import open3d as o3d
    except ImportError as exc:
        if isinstance(exc, ModuleNotFoundError):
            raise
        raise ImportError(f"open3d is installed but does not load: {exc} (Debian: apt install libusb-1.0-0)") from exc

    return o3d
