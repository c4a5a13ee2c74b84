"""The simulated robot side as a process: its command line, and a child process on endpoints of its own, so that
several never hear each other.

``qdgrasp sim-server`` parses the arguments defined here (``add_arguments``) and calls ``run``; the CLI calls into
sim, never the reverse. ``SimServerProcess`` is used by the tests, the benchmarks, the mission sessions and anyone who
wants a simulated robot behind the real driver. The child never outlives its parent: it starts through this module's
``__main__`` (``python -m qdgrasp.sim.process PARENT_PID --platform ...``), which asks Linux for a
parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGTERM)``) before it imports anything heavy. That is done in the child
itself rather than in a ``preexec_fn``, which is unsafe in a parent that runs threads (LCM, the drivers). Linux
ties the signal to the parent *thread*: start the server from a thread that outlives its use (the main thread,
or the thread that runs the whole mission, as the executive does)."""

from __future__ import annotations

import argparse
import ctypes
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from typing import TYPE_CHECKING

from qdgrasp.errors import QDGraspError

if TYPE_CHECKING:  # a type only: the CLI imports this module to build its parser and must stay light
    from qdgrasp.platforms.platform import Platform

PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_TIMEOUT = 10.0  # s a graceful stop may take before the child is killed
#: s the drivers allow between statuses of a robot side simulated on this machine (``world: sim-server``, tests):
#: a process sharing the CPU, which a busy machine leaves unscheduled for 150-800 ms now and then (2 cores, a load
#: of 3-19: docs/benchmarks.md); a real robot's controller is never, and its drivers keep the platform's status
#: timeout (150 ms for the arms)
SHARED_HOST_STATUS_TIMEOUT = 0.5
RT_PRIORITY = 10  # the SCHED_RR priority to ask for (``realtime``): opt-in, see SimServerProcess


def private_endpoints(platform: Platform) -> Platform:
    """The platform on a random LCM port and CAN multicast group (loopback only, ttl=0)."""
    from qdgrasp.platforms.transports.network import free_udp_port

    rng = random.Random(os.getpid() * 7919 + time.monotonic_ns())
    port = free_udp_port(rng, span=2)  # the status/command port and the cameras' next one
    group = f"239.74.{rng.randrange(1, 254)}.{rng.randrange(1, 254)}"
    return platform.with_endpoints(lcm_url=f"udpm://239.255.76.67:{port}?ttl=0", can_channel=group)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The robot side's options (``qdgrasp sim-server`` and this module's ``__main__`` share them)."""
    parser.add_argument("--platform", required=True)
    parser.add_argument("--gui", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    parser.add_argument("--lcm-url", help="override the platform's LCM URL (e.g. another udpm port)")
    parser.add_argument("--can-channel", help="override the platform's CAN channel")
    parser.add_argument("--can-interface", help="override the platform's python-can interface")
    parser.add_argument("--object", action="append", help="NAME@x,y,z,qx,qy,qz,qw: a catalogue object on the table")
    parser.add_argument(
        "--cameras",
        nargs="?",
        const="",
        metavar="NAMES",
        help="publish the platform's cameras (all, or these comma-separated) rendered from the live scene, as drake "
        "lcmt_image_array on QDGRASP_RGBD_<NAME>",
    )
    parser.add_argument("--camera-rate", type=float, help="frames/s per camera, at most (default 1)")
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the robot side at SCHED_RR priority N (1-99; needs root or CAP_SYS_NICE; default 0: off), as a "
        "robot's controller runs on its own real-time computer",
    )
    return parser


def realtime(priority: int) -> bool:
    """Run this thread, and the threads it starts from now on, at SCHED_RR ``priority``. A real robot's controller
    is not slowed by the load of the computer that runs the mission; a simulated one at real-time priority is not
    either, so a fault the driver reports is the driver's own view, not a starved robot side. False where not
    allowed: it then shares the CPU as any process. Start child processes under ``normal_priority()``."""
    if priority <= 0 or not hasattr(os, "SCHED_RR"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(min(priority, 99)))
    except OSError:
        return False
    return True


@contextmanager
def normal_priority():
    """This thread at normal priority meanwhile: a process it starts (the camera process) inherits that."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    if policy == os.SCHED_OTHER:
        yield
        return
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)


def run(args: argparse.Namespace) -> int:
    """Serve the platform named by ``args`` (from ``add_arguments``) until stopped; the exit status."""
    rt = realtime(args.rt_priority)  # first: before any import starts a thread
    if args.rt_priority > 0 and not rt:
        print(f"sim-server: real-time priority {args.rt_priority} not allowed; normal priority", flush=True)
    from qdgrasp.platforms import load_platform
    from qdgrasp.sim.server import serve
    from qdgrasp.sim.world import pb_to_pose

    platform = load_platform(args.platform).with_endpoints(args.lcm_url, args.can_channel, args.can_interface)
    objects = {}
    for spec in args.object or []:
        name, _, values = spec.partition("@")
        try:
            v = [float(x) for x in values.split(",")]
            if len(v) != 7:
                raise ValueError
        except ValueError:
            raise QDGraspError(f"--object {spec!r}: expected NAME@x,y,z,qx,qy,qz,qw") from None
        objects[name] = pb_to_pose(v[:3], v[3:])
    cameras = None
    if args.cameras is not None:
        cameras = args.cameras.split(",") if args.cameras else list(platform.config.cameras)
    serve(
        platform,
        gui=args.gui,
        seed=args.seed,
        duration=args.duration,
        objects=objects,
        cameras=cameras,
        camera_rate=args.camera_rate,
    )
    return 0


def die_with_parent(parent: int) -> None:
    """Have the kernel send SIGTERM when the parent dies; exit now if it already has (a no-op off Linux)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:  # the parent died between fork and prctl
        os._exit(1)


class SimServerProcess:
    """The robot side in another process; ``kill()`` is the 'server killed' fault, ``start()`` a restart."""

    def __init__(
        self,
        platform: Platform,
        objects: dict | None = None,
        cameras: list[str] | None = None,
        camera_rate: float | None = None,
        rt_priority: int = 0,
    ):
        """``rt_priority``: the robot side's SCHED_RR priority where allowed (``realtime``; 0: normal, the default until
        a restarted real-time robot side is understood: its first status was once 0.08 rad off its start)."""
        self.platform = platform
        self.rt_priority = rt_priority
        self.objects = objects or {}  # catalogue name -> T_W_O in the server's world
        self.cameras, self.camera_rate = cameras or [], camera_rate  # rendered live, published as image arrays
        self.proc: subprocess.Popen | None = None
        self._lines: queue.Queue[str | None] = queue.Queue()

    def start(self, timeout: float = 60.0, cancelled: Callable[[], bool] | None = None) -> SimServerProcess:
        """Start the child and wait for its 'ready' line; ``cancelled()`` true aborts the wait (the child is killed)."""
        from qdgrasp.sim.world import pose_to_pb

        args = [sys.executable, "-m", "qdgrasp.sim.process", str(os.getpid())]
        args += ["--platform", str(self.platform.folder), "--rt-priority", str(self.rt_priority)]
        for t in self.platform.config.driver.transports.values():
            if t.kind == "lcm":
                args += ["--lcm-url", t.url]
            else:
                args += ["--can-channel", t.channel, "--can-interface", t.interface]
        for name, T in self.objects.items():
            pos, quat = pose_to_pb(T)
            args += ["--object", f"{name}@" + ",".join(f"{v:.9g}" for v in [*pos, *quat])]
        if self.cameras:
            args += ["--cameras", ",".join(self.cameras)]
            if self.camera_rate:
                args += ["--camera-rate", str(self.camera_rate)]
        # its own session: a Ctrl-C in the terminal reaches the parent, which stops the driver before the robot side
        self.proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        self._lines = queue.Queue()
        threading.Thread(target=self._read, args=(self.proc, self._lines), daemon=True).start()
        deadline = time.monotonic() + timeout
        lines = []
        while time.monotonic() < deadline:
            if cancelled is not None and cancelled():
                self.kill()
                raise QDGraspError("sim-server start cancelled")
            try:
                line = self._lines.get(timeout=0.1)
            except queue.Empty:
                continue
            if line is None:
                break
            lines.append(line)
            if "sim-server ready" in line:
                return self
        self.kill()
        raise QDGraspError("sim-server did not start:\n" + "".join(lines))

    @staticmethod
    def _read(proc: subprocess.Popen, lines: queue.Queue) -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> str:
        """Graceful stop (SIGTERM, then SIGKILL after STOP_TIMEOUT); returns what the server printed after 'ready'."""
        if self.proc is None or self.proc.poll() is not None:
            return ""
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.kill()
        out = []
        while True:
            try:
                line = self._lines.get(timeout=1.0)
            except queue.Empty:
                break
            if line is None:
                break
            out.append(line)
        return "".join(out)


def main(argv: list[str]) -> int:
    """``python -m qdgrasp.sim.process PARENT_PID <options>``: die with the parent, then serve."""
    die_with_parent(int(argv[0]))
    args = add_arguments(argparse.ArgumentParser(prog="python -m qdgrasp.sim.process PARENT_PID")).parse_args(argv[1:])
    try:
        return run(args)
    except QDGraspError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
