"""Fault-to-stop benchmark: how long from a fault to the failed motion (and the last arm command), and how often
the driver trips without one, on this machine idle and loaded.

The real driver against ``qdgrasp sim-server`` in another process (loopback, private endpoints). Per trial an arm
motion runs (0.2 x the velocity limits), then one fault is injected and the time from just before the injection
to the motion's failure is taken (the driver stops streaming in the same tick, so that is also its last command):

- ``kill``: SIGKILL of the sim-server (detected by the status timeout, 150 ms);
- ``sigterm``: SIGTERM of the sim-server (it says it is stopping; then the timeout would catch it too);
- ``hand_fault``: one SIH status frame with the FAULT flag, sent from this process on the hand's CAN bus (ur5_sih);
  on a platform without a CAN hand, the sim-server's own hand fault (SIGUSR1);
- ``second_publisher``: statuses of another robot (its own clock) on the arm's status channel, from this process.

Load: ``--busy`` processes spinning beside it (default 2, the standard load), started and ended here; each
scenario runs idle first (the baseline) and then loaded. False trips: the driver connected and holding for
``--hold-minutes`` with the load beside it, read every 10 ms; any DriverError there is spurious.

    python bench/faults.py [--trials 20] [--busy 2] [--hold-minutes 2] [--platform ur5_sih] [--out FILE.json]
                           [--load idle|loaded|both] [--scenarios kill,sigterm,hand_fault,second_publisher]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from datetime import date

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.sim.process import SimServerProcess, private_endpoints

SCENARIOS = ("kill", "sigterm", "hand_fault", "second_publisher")
GOAL_MS = 200.0


class Load:
    """``n`` processes that spin on a core each until closed."""

    def __init__(self, n: int):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]

    def close(self) -> None:
        for p in self.procs:
            p.kill()
            p.wait(timeout=10)


def _connect(platform):
    driver = platform.driver_class()(platform)
    driver.connect(timeout=10.0)
    return driver


def _start_motion(driver, platform, k: int):
    q = driver.read_state().q
    target = platform.home + (0.5 if k % 2 == 0 else 0.0)
    if np.abs(target - q).max() < 0.2:
        target = platform.home + 0.25
    traj = JointTrajectory.linear(q, target, platform.limits.velocity, platform.limits.acceleration, scale=0.2)
    motion = driver.execute(traj, blocking=False)
    deadline = time.monotonic() + 5.0
    while motion.progress < 0.1 and not motion.done and time.monotonic() < deadline:
        time.sleep(0.005)
    return motion


def _healthy(driver, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            driver.read_state()
            return True
        except DriverError:
            time.sleep(0.02)
    return False


class Bench:
    def __init__(self, platform):
        self.platform = platform
        self.server = SimServerProcess(platform).start()
        self.driver = _connect(platform)
        hand = platform.config.driver.transports.get("hand")
        self.can_hand = hand if hand is not None and hand.kind == "can" else None
        self.bus = None
        if self.can_hand is not None:
            import can

            self.bus = can.Bus(interface=hand.interface, channel=hand.channel, hop_limit=0)
        self.rival = open_link(platform.config.driver.transports["arm"], platform.n_arm, server=True)

    def close(self) -> None:
        self.driver.close()
        self.server.kill()
        self.rival.close()
        if self.bus is not None:
            self.bus.shutdown()

    def _inject(self, scenario: str) -> float:
        if scenario == "kill":
            t0 = time.monotonic()
            self.server.proc.send_signal(signal.SIGKILL)
        elif scenario == "sigterm":
            t0 = time.monotonic()
            self.server.proc.send_signal(signal.SIGTERM)
        elif scenario == "hand_fault" and self.bus is not None:
            import can

            q = np.array(list(self.driver.read_state().gripper.values()))
            frame = sih_can.encode_status(self.driver.hand.scaling, q, sih_can.FLAG_FAULT, 0)
            msg = can.Message(arbitration_id=self.can_hand.node_ids["status"], data=frame, is_extended_id=False)
            t0 = time.monotonic()
            self.bus.send(msg)
        elif scenario == "hand_fault":
            t0 = time.monotonic()
            self.server.proc.send_signal(signal.SIGUSR1)
        else:  # second_publisher: another robot's status (its own clock, the same q) at 1 kHz for 0.5 s
            q = self.driver.read_state().q
            z = np.zeros_like(q)

            def publish():
                for _ in range(500):
                    self.rival.publish(q, z, q, z, False)
                    time.sleep(0.001)

            self._publisher = threading.Thread(target=publish, daemon=True)
            t0 = time.monotonic()
            self._publisher.start()
        return t0

    def _recover(self, scenario: str) -> None:
        if scenario in ("kill", "sigterm"):
            self.server.proc.wait(timeout=10)
            self.server.start()
        elif scenario == "hand_fault" and self.bus is None:
            self.server.proc.send_signal(signal.SIGUSR1)
        elif scenario == "second_publisher":  # latched until reconnect
            self._publisher.join()
            self.driver.close()
            self.driver = _connect(self.platform)
        if not _healthy(self.driver):
            raise RuntimeError(f"{scenario}: the driver did not recover")

    def trial(self, scenario: str, k: int) -> dict:
        motion = _start_motion(self.driver, self.platform, k)
        if motion.done:
            raise RuntimeError(f"{scenario}: motion ended before the fault: {motion.error}")
        t0 = self._inject(scenario)
        motion._done.wait(10.0)
        t1 = time.monotonic()
        error = str(motion.error) if motion.error is not None else "no error: motion completed"
        self._recover(scenario)
        return {"ms": (t1 - t0) * 1e3, "error": error.split("motion aborted: ", 1)[-1][:90]}


def _summary(ms: list[float]) -> dict:
    a = np.array(ms)
    return {
        "trials": len(a),
        "median_ms": round(float(np.median(a)), 1),
        "p90_ms": round(float(np.percentile(a, 90)), 1),
        "max_ms": round(float(a.max()), 1),
        "within_goal": int((a <= GOAL_MS).sum()),
    }


def stops(platform, trials: int, busy: int, loads: list[str], scenarios: list[str]) -> dict:
    out = {}
    for load_name in loads:
        load = Load(busy if load_name == "loaded" else 0)
        bench = Bench(platform)
        try:
            for scenario in scenarios:
                rows = [bench.trial(scenario, k) for k in range(trials)]
                causes = sorted({re.sub(r"\d+(\.\d+)?", "N", r["error"]) for r in rows})
                out[f"{scenario}/{load_name}"] = {**_summary([r["ms"] for r in rows]), "causes": causes}
                print(scenario, load_name, json.dumps(out[f"{scenario}/{load_name}"]), flush=True)
        finally:
            bench.close()
            load.close()
    return out


def false_trips(platform, minutes: float, busy: int) -> dict:
    """The driver holding with the load beside it: every DriverError is a false trip (nothing is wrong)."""
    load = Load(busy)
    server = SimServerProcess(platform).start()
    try:
        driver = _connect(platform)
        reads, kinds, errors_at, relatched_at = 0, Counter(), [], []
        epochs = (driver.arm.epoch, getattr(driver.hand, "epoch", 0))
        worst_gap = 0.0
        last = time.monotonic()
        end = last + minutes * 60
        while time.monotonic() < end:
            try:
                driver.read_state()
            except DriverError as exc:
                kinds[re.sub(r"\d+(\.\d+)?", "N", str(exc))] += 1
                errors_at.append(time.monotonic())
            now_epochs = (driver.arm.epoch, getattr(driver.hand, "epoch", 0))
            if now_epochs != epochs:  # the robot side's own clock was silent past the timeout, then came back
                relatched_at.append(time.monotonic())
                epochs = now_epochs
            reads += 1
            time.sleep(0.01)
            now = time.monotonic()
            worst_gap, last = max(worst_gap, now - last), now
        driver.close()
    finally:
        server.kill()
        load.close()
    return {
        "minutes": minutes,
        "busy_processes": busy,
        "reads": reads,
        "errors": sum(kinds.values()),
        "by_message": dict(kinds.most_common(5)),
        # an error followed within 1 s by a re-latch: the simulated robot itself fell silent (it shares the loaded
        # machine); the others are the driver's own: false trips
        "robot_side_silences": len(relatched_at),
        "errors_during_robot_side_silences": sum(any(0 <= r - e <= 1.0 for r in relatched_at) for e in errors_at),
        "false_trips": sum(not any(0 <= r - e <= 1.0 for r in relatched_at) for e in errors_at),
        "worst_gap_between_reads_ms": round(worst_gap * 1e3, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", default="ur5_sih")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--busy", type=int, default=2)
    ap.add_argument("--hold-minutes", type=float, default=2.0, help="0: no false-trip run")
    ap.add_argument("--load", choices=["idle", "loaded", "both"], default="both", help="for the fault-to-stop runs")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated subset; empty: none")
    ap.add_argument("--out")
    args = ap.parse_args()
    platform = private_endpoints(load_platform(args.platform))
    t0 = time.monotonic()
    result = {
        "date": str(date.today()),
        "platform": args.platform,
        "cpus": os.cpu_count(),
        "loadavg_at_start": os.getloadavg(),
        "goal_ms": GOAL_MS,
        "busy_processes": args.busy,
        "stops": stops(
            platform,
            args.trials,
            args.busy,
            ["idle", "loaded"] if args.load == "both" else [args.load],
            [s for s in args.scenarios.split(",") if s],
        ),
        "false_trips": false_trips(platform, args.hold_minutes, args.busy) if args.hold_minutes > 0 else None,
    }
    result["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(result, indent=2))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
