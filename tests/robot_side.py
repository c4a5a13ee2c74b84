"""Start ``qdgrasp sim-server`` as a real subprocess on endpoints of its own, so tests never hear each other."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

from qdgrasp.platforms.platform import Platform


def private_endpoints(platform: Platform) -> Platform:
    rng = random.Random(os.getpid() * 7919 + time.monotonic_ns())
    port = rng.randrange(20000, 60000)
    group = f"239.74.{rng.randrange(1, 254)}.{rng.randrange(1, 254)}"
    return platform.with_endpoints(lcm_url=f"udpm://239.255.76.67:{port}?ttl=0", can_channel=group)


class SimServerProcess:
    """The robot side in another process; ``kill()`` is the 'server killed' fault, ``start()`` a restart."""

    def __init__(self, platform: Platform):
        self.platform = platform
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 60.0) -> SimServerProcess:
        args = [sys.executable, "-m", "qdgrasp.skills.cli", "sim-server", "--platform", str(self.platform.folder)]
        for name, t in self.platform.config.driver.transports.items():
            if t.kind == "lcm":
                args += ["--lcm-url", t.url]
            else:
                args += ["--can-channel", t.channel, "--can-interface", t.interface]
            del name
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + timeout
        lines = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "sim-server ready" in line:
                return self
        self.kill()
        raise RuntimeError("sim-server did not start:\n" + "".join(lines))

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> str:
        """Graceful stop; returns what the server printed after 'ready' (its statistics line)."""
        if self.proc is None or self.proc.poll() is not None:
            return ""
        self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=10)
        return out
