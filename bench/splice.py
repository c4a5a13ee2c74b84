"""Splice benchmark: how long ``Driver.splice`` takes (its check and swap), how soon the robot side receives the
first spliced command, and how long building a continuation takes, beside a fresh ``execute`` of a continuation of
the same path from rest (the baseline: what a caller without splicing does after stopping), in the same run.

The real driver against ``qdgrasp sim-server`` in another process (loopback, private endpoints); a listener of our
own on the arm's command channel stamps what the robot side receives. Per trial: a motion runs (0.15 of the limits);
at 30 % of it, ``splice_point(--lead)``, ``continuation`` onto a path to a shifted goal, ``splice``; then, at rest,
``execute`` of a continuation of a path to the next goal from rest. The splice's first command is the first one
sampled at or after the splice point (its send stamp against the motion's start), so its latency is the lead plus
up to a period; the call's own time is what bounds the lead from below (lead >= call + one command period).

    python bench/splice.py [--platform ur5_sih] [--trials 20] [--lead 0.02] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import loadavg, machine, now

from qdgrasp.errors import DriverError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.continuation import continuation
from qdgrasp.platforms.trajectory import JointTrajectory, SplicePoint
from qdgrasp.sim.process import SimServerProcess, private_endpoints


class Listener:
    """Arm commands on the channel: (receipt monotonic s, send stamp wall s)."""

    def __init__(self, arm):
        from qdgrasp.platforms.transports.lcm_bus import LcmBus
        from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_command
        from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_command

        self.got: list[tuple[float, float]] = []
        self.bus = LcmBus(arm.url)
        kind = lcmt_panda_command if arm.protocol == "drake_panda" else lcmt_joint_command
        self.bus.subscribe(arm.command_channel, kind, lambda m: self.got.append((time.monotonic(), m.utime * 1e-6)))
        self.bus.start()

    def first(self, after_wall: float, timeout: float = 5.0) -> float | None:
        """Receipt time of the first command sent at or after ``after_wall`` (wall clock)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            hit = next((r for r, s in list(self.got) if s >= after_wall), None)
            if hit is not None:
                return hit
            time.sleep(0.002)
        return None


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def trial(driver, platform, listener: Listener, lead: float, k: int) -> dict:
    lim, sign = platform.limits, 1.0 if k % 2 == 0 else -1.0
    q = driver.read_state().q
    goal = platform.home + sign * 0.25
    motion = driver.execute(JointTrajectory.linear(q, goal, lim.velocity, lim.acceleration, 0.15), blocking=False)
    while motion.progress < 0.3 and not motion.done:
        time.sleep(0.002)
    row: dict = {}
    running = driver._running()  # the motion's clock against the wall clock, for the send stamps
    if running is None:
        raise DriverError(f"the motion ended before the splice: {motion.error}")
    t_motion = running[2]
    wall_t0 = time.time() - t_motion
    point = driver.splice_point(lead)
    path = np.linspace(point.q, goal + 0.1 * sign, 20)
    cont, row["build_ms"], _ = _timed(lambda: continuation(platform, point, path))
    t_call = time.monotonic()
    try:
        _, row["splice_ms"], row["splice_cpu_ms"] = _timed(lambda: driver.splice(point, cont))
        hit = listener.first(wall_t0 + point.t)
        row["splice_first_command_ms"] = None if hit is None else (hit - t_call) * 1e3
    except DriverError as exc:
        row["refused"] = str(exc)[:100]
    motion.wait(motion.duration + 10)
    # the baseline: from rest, a fresh execute of a continuation of the path to the next goal
    q = driver.read_state().q
    rest = SplicePoint(0.0, q, np.zeros_like(q), np.zeros_like(q))
    base = continuation(platform, rest, np.linspace(q, platform.home, 20))
    t_call, t_wall = time.monotonic(), time.time()
    motion, row["execute_ms"], row["execute_cpu_ms"] = _timed(lambda: driver.execute(base, blocking=False))
    hit = listener.first(t_wall + row["execute_ms"] * 1e-3)  # the first tick after execute returned
    row["execute_first_command_ms"] = None if hit is None else (hit - t_call) * 1e3
    motion.wait(motion.duration + 10)
    return row


def _stats(rows, key) -> dict | None:
    a = np.array([r[key] for r in rows if r.get(key) is not None])
    if not len(a):
        return None
    return {"n": len(a), "median": round(float(np.median(a)), 2), "p90": round(float(np.percentile(a, 90)), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", default="ur5_sih")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--lead", type=float, default=0.02, help="s ahead of now for the splice point")
    ap.add_argument("--out")
    args = ap.parse_args()
    platform = private_endpoints(load_platform(args.platform))
    result = {"date": now(), "machine": machine(), "loadavg_at_start": loadavg(), "platform": args.platform}
    result["lead_ms"] = args.lead * 1e3
    server = SimServerProcess(platform).start()
    rows = []
    try:
        with platform.driver_class()(platform) as driver:
            listener = Listener(platform.config.driver.transports["arm"])
            try:
                for k in range(args.trials):
                    try:
                        rows.append(trial(driver, platform, listener, args.lead, k))
                    except DriverError as exc:  # the robot side stalled on a loaded machine: counted, skipped
                        rows.append({"failed": str(exc)[:100]})
                        time.sleep(0.5)
            finally:
                listener.bus.close()
    finally:
        server.kill()
    result["loadavg_at_end"] = loadavg()
    result["refused"] = sum("refused" in r for r in rows)
    result["refusals"] = sorted({r["refused"].split("refused: ", 1)[-1][:40] for r in rows if "refused" in r})
    result["failed"] = [r["failed"] for r in rows if "failed" in r]
    for key in (
        "splice_ms",
        "splice_cpu_ms",
        "splice_first_command_ms",
        "build_ms",
        "execute_ms",
        "execute_cpu_ms",
        "execute_first_command_ms",
    ):
        result[key] = _stats(rows, key)
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
