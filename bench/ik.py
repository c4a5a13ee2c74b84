"""IK benchmark: success rate and time per solve, per backend, on every shipped arm.

Single solves (one call per target) and one batch of 10,000 targets; random reachable targets are the FK of
uniform random configurations within the limits. The baseline, run in the same process, is the textbook pinocchio
closed-loop IK a user would write by hand (damped least squares, Python loop, clip to limits, random restarts), and
TRAC-IK (``pytracik``, the ``bench`` extra: KDL's Newton + SQP in C++, "Speed" mode, 5 ms timeout, the same limits,
seeded at home like ours) on the same targets. Success: within 1 mm and 1 degree, no limit violated (checked here
with pinocchio FK, not the solver's word).

    python bench/ik.py [--platforms fr3,ur5_sih] [--single 1000] [--batch 10000] [--load] [--out runs/bench/ik.json]

``--load`` starts 2 busy processes (pure Python spin loops, one per core of the 2-core reference machine) for the
whole run, and ends them after: the single-solve times of a loaded machine (a test suite or a training beside).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import busy, cpu_model

from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.kinematics.pinocchio_backend import build_arm_model

BASELINES = ("baseline", "tracik")  # run in the same process, on the same targets


class TracIK:
    """TRAC-IK on the platform's merged URDF, base link to the TCP's link; the TCP offset and base pose applied."""

    def __init__(self, p, lower, upper, timeout=0.005):
        import pytracik

        self._pt = pytracik
        tcp = p.config.arm.tcp
        urdf = p.description.urdf_path.read_text()
        self.solver = pytracik.TRAC_IK(
            p.config.robot.base_links[0], tcp.link, urdf, timeout, 1e-5, pytracik.SolveType.Speed
        )
        if pytracik.get_num_joints(self.solver) != len(lower):
            raise ValueError(f"TRAC-IK chain {p.config.robot.base_links[0]} -> {tcp.link}: not the arm's joints")
        pytracik.set_joint_limits(self.solver, lower, upper)
        self.B_W = np.linalg.inv(p.T_W_B)
        self.off_inv = np.linalg.inv(tcp.offset.matrix())
        self.seed = p.home

    def ik(self, T: np.ndarray) -> np.ndarray:
        T_link = self.B_W @ T @ self.off_inv
        x, y, z, w = Rotation.from_matrix(T_link[:3, :3]).as_quat()
        r = self._pt.ik(self.solver, self.seed, *T_link[:3, 3], x, y, z, w)
        return np.asarray(r[1:]) if r[0] >= 0 else np.full(len(self.seed), np.nan)


def baseline_ik(model, data, fid, T_W_B, T_target, q0, lower, upper, rng, iters=200, restarts=10):
    """pinocchio's documented CLIK loop, plus clipping and random restarts: the hand-written baseline."""
    target = pin.SE3(np.linalg.inv(T_W_B) @ T_target)
    q = q0.copy()
    for attempt in range(restarts + 1):
        if attempt:
            q = rng.uniform(np.maximum(lower, -np.pi), np.minimum(upper, np.pi))
        for _ in range(iters):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector
            if np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3:
                return q
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
            q = np.clip(pin.integrate(model, q, dq), lower, upper)
    return q


def verify(kin, q, T) -> np.ndarray:
    finite = np.isfinite(np.atleast_2d(q)).all(axis=1)  # NaN: the solver reported no solution
    q = np.where(finite[:, None], np.atleast_2d(q), kin.lower)
    Ts = kin.fk(q)
    pos = np.linalg.norm(Ts[:, :3, 3] - T[:, :3, 3], axis=1)
    cos = (np.trace(np.swapaxes(Ts[:, :3, :3], 1, 2) @ T[:, :3, :3], axis1=1, axis2=2) - 1) / 2
    ang = np.arccos(np.clip(cos, -1, 1))
    return finite & (pos < 1e-3) & (ang < np.radians(1)) & kin.within_limits(np.atleast_2d(q))


def bench_platform(name: str, n_single: int, n_batch: int, backends: list[str]) -> list[dict]:
    p = load_platform(name)
    ref = p.kinematics("pinocchio")
    rng = np.random.default_rng(0)
    T_all = ref.fk(rng.uniform(ref.lower, ref.upper, (max(n_single, n_batch), ref.n)))
    rows = []
    ref.ik(T_all[0])  # compile
    for backend in [*BASELINES, *backends]:
        n = n_single if backend in (*BASELINES, "pinocchio") else max(100, n_single // 5)
        T = T_all[:n]
        times, qs = [], []
        if backend == "baseline":
            model, fid = build_arm_model(p)
            data = model.createData()
            brng = np.random.default_rng(1)
            for Ti in T:
                t0 = time.perf_counter()
                qs.append(baseline_ik(model, data, fid, p.T_W_B, Ti, p.home, ref.lower, ref.upper, brng))
                times.append(time.perf_counter() - t0)
        elif backend == "tracik":
            solver = TracIK(p, ref.lower, ref.upper)
            for Ti in T:
                t0 = time.perf_counter()
                qs.append(solver.ik(Ti))
                times.append(time.perf_counter() - t0)
        else:
            kin = p.kinematics(backend)
            for Ti in T:
                t0 = time.perf_counter()
                qs.append(kin.ik(Ti).q)
                times.append(time.perf_counter() - t0)
        ok = verify(ref, np.array(qs), T)
        row = {
            "platform": name,
            "backend": backend,
            "mode": "single",
            "targets": n,
            "success": float(ok.mean()),
            "median_ms": 1e3 * float(np.median(times)),
            "p95_ms": 1e3 * float(np.percentile(times, 95)),
            "solves_per_s": n / float(np.sum(times)),
        }
        rows.append(row)
        print(_fmt(row), flush=True)
        if backend not in BASELINES and n_batch:
            nb = max(100, n_batch // 50) if backend == "pybullet" else n_batch  # pybullet: ~25 solves/s
            kin = p.kinematics(backend)
            t0 = time.perf_counter()
            res = kin.ik_batch(T_all[:nb])
            dt = time.perf_counter() - t0
            ok = verify(ref, res.q, T_all[:nb])
            row = {
                "platform": name,
                "backend": backend,
                "mode": "batch",
                "targets": nb,
                "success": float(ok.mean()),
                "median_ms": None,
                "p95_ms": None,
                "solves_per_s": nb / dt,
                "wall_s": dt,
            }
            rows.append(row)
            print(_fmt(row), flush=True)
    return rows


def _fmt(r: dict) -> str:
    med = "-" if r["median_ms"] is None else f"{r['median_ms']:.3f}"
    p95 = "-" if r["p95_ms"] is None else f"{r['p95_ms']:.3f}"
    return (
        f"| {r['platform']} | {r['backend']} | {r['mode']} | {r['targets']} | {100 * r['success']:.2f}% | "
        f"{med} | {p95} | {r['solves_per_s']:.0f} |"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", help="comma-separated (default: every discovered platform)")
    ap.add_argument("--backends", default="pinocchio,placo,pybullet", help="ours; the baselines always run")
    ap.add_argument("--single", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=10000)
    ap.add_argument("--load", action="store_true", help="run with 2 busy processes beside it")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    args.platforms = args.platforms or ",".join(available())
    with busy(2 if args.load else 0):
        _main(args)


def _main(args) -> None:
    load = "2 busy processes beside it" if args.load else "no added load"
    print(f"IK benchmark, {date.today()}, {cpu_model()}, {os.cpu_count()} CPUs, {load}")
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    print("| platform | backend | mode | targets | success | median ms | p95 ms | solves/s |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for name in args.platforms.split(","):
        rows += bench_platform(name, args.single, args.batch, args.backends.split(","))
    for name in args.platforms.split(","):
        base = next(r for r in rows if r["platform"] == name and r["backend"] == "tracik")
        for r in rows:
            if r["platform"] == name and r["backend"] != "tracik":
                ratio = r["solves_per_s"] / base["solves_per_s"]
                print(f"{name} {r['backend']} {r['mode']}: {ratio:.1f}x TRAC-IK's solves/s")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"date": str(date.today()), "cpus": os.cpu_count(), "load": args.load, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
