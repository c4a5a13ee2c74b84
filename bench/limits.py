"""Limit-check benchmark: the exact check of what a driver streams (``check_trajectory``) against the old sampled
check (every 4 ms, trusting the trajectory's derivatives; copied below as the baseline) in the same run, per
trajectory length and per waypoint count, plus the issue's reproductions (which each checker accepts).

    python bench/limits.py [--platform fr3] [--repeat 20] [--old-max-duration 100] [--out FILE.json]

Trajectories: rest-to-rest Hermite waves (0.2 rad, at most 0.3 rad/s) with a waypoint every 10 ms for the durations
0.1 to 3600 s, and 10 s ones with 50, 1k and 10k waypoints. Times are the best of ``--repeat`` runs (of 3 for the
long ones); the old checker is skipped above ``--old-max-duration`` s (it grows linearly: 189 s at 3600 s). The table
is measured twice: in a fresh process, and again after the 1 h case, when glibc's malloc has raised its mmap
threshold and arrays of 0.1-20 MB no longer cost fresh page faults (the steady state of a long-running driver).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.platforms.trajectory import JointTrajectory, TrajectoryError, check_trajectory


# -- the baseline: check_trajectory as it was before issue 12 ------------------------------------------------------
def old_check_trajectory(traj, joint_names, limits, q_measured=None, start_tolerance=0.02, tolerance=1e-6, dt=0.004):
    if traj.n != len(joint_names):
        raise TrajectoryError(f"trajectory has {traj.n} joints; the arm has {len(joint_names)} ({list(joint_names)})")
    if q_measured is not None:
        gap = np.abs(traj.q[0] - np.asarray(q_measured))
        j = int(np.argmax(gap))
        if gap[j] > start_tolerance:
            raise TrajectoryError("trajectory starts away from the measured position")
    times, q, dq = traj.dense(dt)
    _refuse(q < limits.lower - tolerance, q, limits.lower, times, joint_names, "position", "below the lower limit")
    _refuse(q > limits.upper + tolerance, q, limits.upper, times, joint_names, "position", "above the upper limit")
    _refuse(
        np.abs(dq) > limits.velocity * (1 + 1e-6) + tolerance,
        np.abs(dq),
        limits.velocity,
        times,
        joint_names,
        "velocity",
        "above the velocity limit",
    )
    ddq = np.gradient(dq, times, axis=0)
    _refuse(
        np.abs(ddq) > limits.acceleration * (1 + 1e-2) + tolerance,
        np.abs(ddq),
        limits.acceleration,
        times,
        joint_names,
        "acceleration",
        "above the acceleration limit",
    )


def _refuse(bad, values, limit, times, names, what, how) -> None:
    if not np.any(bad):
        return
    k, j = np.argwhere(bad)[0]
    raise TrajectoryError(f"refused: {what} of joint '{names[j]}' is {values[k, j]:.4f} at t={times[k]:.3f} s, {how}")


# -- the benchmark --------------------------------------------------------------------------------------------------
def wave(platform, duration: float, waypoints: int) -> JointTrajectory:
    """home + A sin^2(pi k t / T): at rest at both ends, k cycles of about 2 s each (A = 0.2 rad, less below 2 s)."""
    k = max(1, round(duration / 2))
    a = 0.2 * min(1.0, (duration / 2) ** 2)
    t = np.linspace(0.0, duration, waypoints)
    w = np.pi * k / duration
    q = platform.home + a * np.sin(w * t)[:, None] ** 2
    dq = a * w * np.sin(2 * w * t)[:, None] * np.ones(platform.n_arm)
    dq[[0, -1]] = 0.0
    return JointTrajectory(t, q, dq)


def best_of(fn, repeat: int) -> tuple[float, float, str]:
    """Best wall-clock and best CPU (this process) seconds over ``repeat`` runs, and the verdict. On a machine
    shared with other jobs the CPU time is the stabler figure; the wall time is what a caller waits."""
    wall, cpu, verdict = np.inf, np.inf, ""
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            fn()
            verdict = "accepted"
        except TrajectoryError as exc:
            verdict = f"refused ({exc})"
        wall, cpu = min(wall, time.perf_counter() - start), min(cpu, time.process_time() - start_cpu)
    return wall, cpu, verdict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--old-max-duration", type=float, default=100.0)
    ap.add_argument("--out")
    args = ap.parse_args()
    args.platform = args.platform or first_platform()
    p = load_platform(args.platform)
    names, lim, period = p.arm_joints, p.limits, 1.0 / p.config.driver.command_rate
    cases = [(f"{d:g} s, 10 ms waypoints", d, round(d / 0.01) + 1) for d in (0.1, 1, 10, 100, 3600)]
    cases += [(f"10 s, {n} waypoints", 10.0, n) for n in (50, 1000, 10000)]
    rows = []
    for pass_ in (1, 2):  # 2: the same process after the 1 h case (glibc then keeps large blocks: no page faults)
        head = f"{'exact wall / CPU (ms)':>22} {'old wall / CPU (ms)':>22} {'speed-up':>8}"
        print(f"pass {pass_}\n{'trajectory':<26} {'waypoints':>9} {head}")
        for label, duration, n in cases:
            traj = wave(p, duration, n)
            repeat = args.repeat if n <= 20000 else 3
            new_s, new_cpu, new_v = best_of(lambda: check_trajectory(traj, names, lim, period=period), repeat)  # noqa: B023
            old_s, old_cpu, old_v = (np.nan, np.nan, "not run")
            if duration <= args.old_max_duration:
                old_s, old_cpu, old_v = best_of(lambda: old_check_trajectory(traj, names, lim), min(repeat, 5))  # noqa: B023
            rows.append(
                dict(
                    trajectory=label,
                    waypoints=n,
                    exact_s=new_s,
                    exact_cpu_s=new_cpu,
                    exact=new_v,
                    old_s=old_s,
                    old_cpu_s=old_cpu,
                    old=old_v,
                )
            )
            print(
                f"{label:<26} {n:>9} {new_s * 1e3:>10.3f} / {new_cpu * 1e3:>9.3f}"
                f" {old_s * 1e3:>10.1f} / {old_cpu * 1e3:>9.1f} {old_cpu / new_cpu:>7.0f}x  {new_v}"
            )
    q0, e = p.home, np.eye(p.n_arm)[0]
    v = 0.9 * lim.velocity[0] * e
    repros = {
        "step 1 rad in 0.1 ms (t=[0, 0.0039, 0.004, 1])": JointTrajectory(
            [0, 0.0039, 0.004, 1], [q0, q0, q0 + e, q0 + e]
        ),
        "1 rad in 1 ms with dq = 0": JointTrajectory([0, 0.001], [q0, q0 + e], np.zeros((2, p.n_arm))),
        "starts and ends at 0.9 v_max": JointTrajectory([0, 0.1], [q0, q0 + 0.1 * v], np.stack([v, v])),
    }
    print("reproductions:")
    for label, traj in repros.items():
        *_, new_v = best_of(lambda: check_trajectory(traj, names, lim, q0, period=period), 1)  # noqa: B023
        *_, old_v = best_of(lambda: old_check_trajectory(traj, names, lim, q0), 1)  # noqa: B023
        rows.append(dict(reproduction=label, exact=new_v, old=old_v))
        print(f"  {label}: old {old_v.split(' (')[0]}, exact {new_v}")
    load = os.getloadavg()[0]
    print(f"platform {p.name}, load average {load:.2f} on {os.cpu_count()} CPUs, {date.today()}")
    if args.out:
        Path(args.out).write_text(json.dumps(dict(platform=p.name, load=load, rows=rows), indent=1))


if __name__ == "__main__":
    main()
