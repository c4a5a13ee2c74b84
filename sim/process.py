"""``qdgrasp sim-server`` as a child process, on endpoints of its own so that several never hear each other.

Used by the tests, the benchmarks and anyone who wants a simulated robot behind the real driver."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

from qdgrasp.platforms.platform import Platform
from qdgrasp.sim.world import pose_to_pb


def private_endpoints(platform: Platform) -> Platform:
    """The platform on a random LCM port and CAN multicast group (loopback only, ttl=0)."""
    rng = random.Random(os.getpid() * 7919 + time.monotonic_ns())
    port = rng.randrange(20000, 60000)
    group = f"239.74.{rng.randrange(1, 254)}.{rng.randrange(1, 254)}"
    return platform.with_endpoints(lcm_url=f"udpm://239.255.76.67:{port}?ttl=0", can_channel=group)


class SimServerProcess:
    """The robot side in another process; ``kill()`` is the 'server killed' fault, ``start()`` a restart."""

    def __init__(self, platform: Platform, objects: dict | None = None):
        self.platform = platform
        self.objects = objects or {}  # catalogue name -> T_W_O in the server's world
        self.proc: subprocess.Popen | None = None

    def start(self, timeout: float = 60.0) -> SimServerProcess:
        args = [sys.executable, "-m", "qdgrasp.skills.cli", "sim-server", "--platform", str(self.platform.folder)]
        for t in self.platform.config.driver.transports.values():
            if t.kind == "lcm":
                args += ["--lcm-url", t.url]
            else:
                args += ["--can-channel", t.channel, "--can-interface", t.interface]
        for name, T in self.objects.items():
            pos, quat = pose_to_pb(T)
            args += ["--object", f"{name}@" + ",".join(f"{v:.9g}" for v in [*pos, *quat])]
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
