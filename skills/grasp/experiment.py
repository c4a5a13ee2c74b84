"""The paper's adaptation experiment (facts §2), plus the check it lacks.

For each object, ``trajectories`` repertoire trajectories are drawn at random and adapted to every object pose of a
grid in front of the robot; a pose scores the number of adapted trajectories the feasibility filter keeps:
translation only (``grid`` x ``grid`` positions, counts 0..5) and translation + rotation (``grid/2`` squared
positions x 2 rotations about y in [0, pi/6] x 3 about z in [0, 4 pi/3], counts 0..30), at each height. Then a random
sample of the feasible adapted grasps is executed in simulation at its new pose, beside the same trajectories at
``O_sim``: the grasp success rate the paper did not measure. At each pose the executed trajectory is the one the
selection strategy (``robust`` by default) ranks first among the feasible.

The grid is in the paper's frame: x lateral in [-0.4, 0.4], y pointing away from the robot in [0.2, 0.9], z up. The
robot faces +x of its base frame, so a grid point maps to base = (y, -x, z) (``paper_to_base``), then to the world
by the base pose; the rotation grid's axes follow the same map (its tilt is about the paper's y, the base's x).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, FilterConfig
from qdgrasp.skills.grasp.feasible import adapt_set, feasible_at
from qdgrasp.skills.grasp.repertoire import Repertoire, find_repertoire
from qdgrasp.skills.grasp.scene import collision_scene
from qdgrasp.skills.grasp.select import DEFAULT_STRATEGY, rank

X_RANGE, Y_RANGE = (-0.4, 0.4), (0.2, 0.9)  # paper frame: x lateral, y away from the robot
# paper axes as base-frame vectors (columns): paper x -> base -y, paper y -> base +x, z -> z; base = M @ paper
PAPER_TO_BASE = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
FRAME_NOTE = "paper frame: x lateral, y away from the robot; base = (y, -x, z)"


def paper_to_base(xyz) -> np.ndarray:
    """Grid coordinates (paper frame) to the robot's base frame: (x, y, z) -> (y, -x, z)."""
    return np.asarray(xyz, float) @ PAPER_TO_BASE.T


@dataclass
class GridResult:
    object: str
    kind: str  # "translation" or "rotation"
    height: float
    xs: np.ndarray
    ys: np.ndarray
    counts: np.ndarray  # (len(xs), len(ys)) feasible trajectories per position
    maximum: int
    seconds: float
    feasible_examples: list  # (T_W_O, trajectory index, verdict) for the execution check


def _poses(rep: Repertoire, T_W_B: np.ndarray, xs, ys, height, rotations):
    """Object poses at paper-frame grid points (x, y) and ``height`` above the training pose, each turned by the
    paper-frame rotations (about the object's position); world frame."""
    R_WB = T_W_B[:3, :3]
    out = []
    for x in xs:
        for y in ys:
            for R in rotations:
                T = rep.T_W_Osim.copy()
                T[:3, :3] = R_WB @ PAPER_TO_BASE @ R @ PAPER_TO_BASE.T @ R_WB.T @ T[:3, :3]
                base = paper_to_base([x, y, 0.0])
                base[2] = (np.linalg.inv(T_W_B) @ rep.T_W_Osim[:, 3])[2] + height
                T[:3, 3] = (T_W_B @ np.append(base, 1.0))[:3]
                out.append(T)
    return np.array(out)


@dataclass
class GridPairs:
    """The (trajectory, object pose) pairs of one grid: adapted trajectories, flattened pose-major per pick."""

    poses: np.ndarray  # (P,4,4)
    n: int  # positions per axis
    rotations: int
    trajectories: list  # adapted (M,4,4), len P * len(picks)
    closing: list
    synergies: list
    keys: list  # (pose index, pick index)


def grid_poses(
    rep: Repertoire, kind: str, grid: int, height: float, T_W_B=None, seed: int = 0
) -> tuple[np.ndarray, int, int]:
    """The object poses of a grid (P,4,4), positions per axis and rotations per position. ``kind``: "translation",
    "rotation" (the paper's 6 rotations at half the positions per axis) or "random_rotation" (every position with
    its own random yaw and a tilt of up to 30 degrees about a random horizontal axis: the rotated grid the filter is
    verified on)."""
    T_W_B = np.eye(4) if T_W_B is None else np.asarray(T_W_B, float)
    if kind in ("translation", "random_rotation"):
        n = grid
        rotations = [np.eye(3)]
    else:
        n = max(2, grid // 2)
        rotations = [
            Rotation.from_euler("zy", [rz, ry]).as_matrix()
            for ry in np.linspace(0, np.pi / 6, 2)
            for rz in np.linspace(0, 4 * np.pi / 3, 3)
        ]
    xs, ys = np.linspace(*X_RANGE, n), np.linspace(*Y_RANGE, n)
    poses = _poses(rep, T_W_B, xs, ys, height, rotations)
    if kind == "random_rotation":
        rng = np.random.default_rng(seed)
        axis = rng.uniform(0, 2 * np.pi, len(poses))
        tilt = Rotation.from_rotvec(
            np.radians(rng.uniform(0, 30, len(poses)))[:, None] * np.c_[np.cos(axis), np.sin(axis), 0 * axis]
        )
        R = (Rotation.from_euler("z", rng.uniform(0, 2 * np.pi, len(poses))[:, None]) * tilt).as_matrix()
        poses[:, :3, :3] = T_W_B[:3, :3] @ R @ T_W_B[:3, :3].T @ poses[:, :3, :3]
    return poses, n, len(rotations)


def grid_pairs(
    rep: Repertoire, kind: str, grid: int, height: float, picks: np.ndarray, T_W_B=None, seed: int = 0
) -> GridPairs:
    """The picked trajectories adapted to every pose of a grid (``grid_poses``), as the filter's batch input."""
    poses, n, rotations = grid_poses(rep, kind, grid, height, T_W_B, seed)
    adapted = adapt_set(rep, poses, picks)
    out = GridPairs(poses, n, rotations, [], [], [], [])
    for j, k in enumerate(adapted.indices):
        t = rep.trajectories[k]
        for p in range(len(poses)):
            out.trajectories.append(adapted.tcp[p][j])
            out.closing.append(t.closing_index)
            out.synergies.append(t.synergy)
            out.keys.append((p, j))
    return out


def grid_filter(platform, cfg: FilterConfig | None = None) -> FeasibilityFilter:
    """The filter of the experiment: the robot and the table."""
    return FeasibilityFilter(platform, collision_scene(platform, 0.0), cfg=cfg or FilterConfig())


def run_grid(platform, rep: Repertoire, kind: str, grid: int, height: float, picks: np.ndarray) -> GridResult:
    filt = grid_filter(platform)
    t0 = time.perf_counter()
    poses, n, rotations = grid_poses(rep, kind, grid, height, platform.T_W_B)
    verdicts = feasible_at(filt, rep, poses, picks)  # [pose][pick]
    seconds = time.perf_counter() - t0
    counts = np.array([sum(v.feasible for v in per_pose) for per_pose in verdicts], int)
    examples = [
        (poses[p], int(picks[j]), verdicts[p][j])
        for j in range(len(picks))
        for p in range(len(poses))
        if verdicts[p][j].feasible
    ]
    per_position = counts.reshape(n, n, rotations).sum(axis=2)
    xs, ys = np.linspace(*X_RANGE, n), np.linspace(*Y_RANGE, n)
    return GridResult(rep.object, kind, height, xs, ys, per_position, len(picks) * rotations, seconds, examples)


def plot_grid(res: GridResult, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    im = ax.imshow(
        res.counts.T,
        origin="lower",
        cmap="viridis",
        vmin=0,
        vmax=res.maximum,
        aspect="auto",
        extent=[res.xs[0], res.xs[-1], res.ys[0], res.ys[-1]],
    )
    fig.colorbar(im, ax=ax, label=f"valid trajectories (of {res.maximum})")
    ax.set_xlabel("x (m, lateral; base y = -x)")
    ax.set_ylabel("y (m, away from the robot; base x = y)")
    ax.set_title(f"{res.object}: {res.kind}, z = {res.height:.1f} m\n{FRAME_NOTE}", fontsize=9)
    fig.tight_layout()
    path = out / f"{res.object}_{res.kind}_z{res.height:.1f}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def execute_sample(
    platform_name: str,
    rep: Repertoire,
    examples: list,
    n: int,
    rng,
    strategy: str = DEFAULT_STRATEGY,
    sim_check: int = 0,
    estimate_error: tuple[float, float] = (5.0, 5.0),
) -> dict:
    """At ``n`` random grid poses where the object rests on the table (moved, turned about z only) with a feasible
    adapted trajectory, execute in simulation the one ``strategy`` ranks first among the feasible (the filter's joint
    path, as a mission executes it), and the same trajectory at ``O_sim`` (replayed as trained); return both success
    rates.

    ``sim_check`` > 0: as a simulation world's mission does (SimCheck), the first ``sim_check`` ranked candidates are
    checked first in a physics copy with the object at an estimate ``estimate_error`` (mm, deg) off the truth, in a
    random direction (the perception error the check cannot see), and the first kept one is executed at the truth;
    a pose whose candidates all failed the check counts as a failure there."""
    from qdgrasp.skills.grasp.flow import Candidate, Candidates
    from qdgrasp.skills.grasp.simcheck import PhysicsCopy, check_candidates
    from qdgrasp.skills.grasp.train.evaluate import Evaluator

    by_pose: dict[bytes, tuple[np.ndarray, dict]] = {}
    for T, k, verdict in examples:
        if (
            abs(T[2, 3] - rep.T_W_Osim[2, 3]) < 1e-9
            and abs(T[2, 2] * rep.T_W_Osim[2, 2] + T[1, 2] * rep.T_W_Osim[1, 2]) > 0.999
        ):
            by_pose.setdefault(T.tobytes(), (T, {}))[1][k] = verdict
    if not by_pose:
        return {"executed": 0, "strategy": strategy, "sim_check": sim_check}
    poses = list(by_pose.values())
    pick = rng.choice(len(poses), size=min(n, len(poses)), replace=False)
    home = Evaluator.at_repertoire(rep)
    table = home.world.table_height  # the scene the repertoire was trained in (not the object frame's height)
    copy = PhysicsCopy(load_platform(platform_name), rep.object, table) if sim_check else None
    adapted_ok = at_sim_ok = refused = checks = 0
    used: dict[int, int] = {}  # trajectory -> poses it was executed at
    missed: list[dict] = []  # the failures at new poses: which trajectory, how far the object was moved, why
    try:
        for i in pick:
            T_W_O, verdicts = poses[i]
            feasible = np.zeros(len(rep), bool)
            feasible[list(verdicts)] = True
            order = rank(rep, feasible, strategy)
            if copy is not None:
                T_est = _off_by(T_W_O, *estimate_error)
                cands = Candidates(rep.object, T_est, [Candidate(k, verdicts[k]) for k in order])
                kept, results = check_candidates(copy, rep, cands, sim_check)
                checks += len(results)
                refused += not kept.items
                order = list(kept.indices) or order[:1]  # all refused: the first still counts at O_sim
            t, v = rep.trajectories[order[0]], verdicts[order[0]]
            at_sim_ok += home.replay(t.tcp_poses, t.closing_index, t.synergy).success
            if copy is None or kept.items:
                moved = np.linalg.inv(rep.T_W_Osim) @ T_W_O
                run = home.execute(v.q, v.closing, t.synergy, object_offset=moved)
                adapted_ok += run.success
                if not run.success:
                    shift = T_W_O[:2, 3] - rep.T_W_Osim[:2, 3]  # world frame
                    missed.append({"trajectory": order[0], "moved_xy_m": shift.round(3).tolist(), "why": run.reason})
            used[order[0]] = used.get(order[0], 0) + 1
    finally:
        home.close()
        if copy is not None:
            copy.close()
    out = {
        "executed": len(pick),
        "strategy": strategy,
        "sim_check": sim_check,
        "success_adapted": adapted_ok / len(pick),
        "success_at_O_sim": at_sim_ok / len(pick),
        "trajectories_used": {str(k): n for k, n in sorted(used.items())},
        "missed": missed,
    }
    if sim_check:
        out.update(estimate_error=list(estimate_error), checks=checks, all_candidates_refused=refused)
    return out


def _off_by(T_W_O: np.ndarray, mm: float, deg: float) -> np.ndarray:
    """``T_W_O`` moved ``mm`` in a random horizontal direction and turned ``deg`` about the vertical (random sign).
    Drawn from a generator seeded by the pose: the experiment's own draws (trajectories, poses) stay those of a run
    without the check, so both runs compare the same grasps."""
    rng = np.random.default_rng(np.abs(np.round(T_W_O[:3, 3] * 1e6)).astype(np.int64))
    a, turn = rng.uniform(0, 2 * np.pi), np.radians(deg) * rng.choice([-1.0, 1.0])
    T = np.array(T_W_O, float)
    T[:3, :3] = Rotation.from_euler("z", turn).as_matrix() @ T[:3, :3]
    T[:2, 3] += mm / 1000.0 * np.array([np.cos(a), np.sin(a)])
    return T


def _bench_repertoire(platform, obj: str) -> Repertoire:
    """``NAME``: the platform's ``repertoires/NAME.npz``; ``NAME@FACE``: its repertoire for that resting face."""
    name, at, face = obj.partition("@")
    return find_repertoire(platform, name, int(face) if at else None)


def run_experiment(
    platform_name: str,
    objects: list[str],
    out: Path,
    grid: int = 50,
    trajectories: int = 5,
    heights=(0.0, 0.2, 0.4),
    execute: int = 20,
    seed: int = 0,
    progress=print,
    strategy: str = DEFAULT_STRATEGY,
    sim_check: int = 0,
    estimate_error: tuple[float, float] = (5.0, 5.0),
) -> dict:
    platform = load_platform(platform_name)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    summary = {
        "platform": platform_name,
        "grid": grid,
        "trajectories": trajectories,
        "heights": list(heights),
        "frame": FRAME_NOTE,
        "strategy": strategy,
        "objects": {},
    }
    rows = []
    for obj in objects:
        rep = _bench_repertoire(platform, obj)
        picks = rng.choice(len(rep), size=min(trajectories, len(rep)), replace=False)
        entry = {"picked": picks.tolist(), "grids": []}
        examples = []
        for kind in ("translation", "rotation"):
            for h in heights:
                res = run_grid(platform, rep, kind, grid, h, picks)
                if kind == "translation" and h == 0.0:
                    examples = res.feasible_examples
                png = plot_grid(res, out)
                n_pairs = res.counts.size * res.maximum
                entry["grids"].append(
                    {
                        "kind": kind,
                        "height": h,
                        "seconds": res.seconds,
                        "pairs": n_pairs,
                        "feasible_fraction": float(res.counts.sum() / n_pairs),
                        "png": png.name,
                    }
                )
                for (i, x), (j, y) in ((a, b) for a in enumerate(res.xs) for b in enumerate(res.ys)):
                    bx, by, _ = paper_to_base([x, y, 0.0])
                    rows.append(
                        [
                            obj,
                            kind,
                            h,
                            f"{x:.4f}",
                            f"{y:.4f}",
                            f"{bx:.4f}",
                            f"{by:.4f}",
                            int(res.counts[i, j]),
                            res.maximum,
                        ]
                    )
                progress(
                    f"{obj} {kind} z={h}: {100 * entry['grids'][-1]['feasible_fraction']:.1f}% feasible, "
                    f"{n_pairs} (trajectory, pose) pairs in {res.seconds:.1f} s -> {png}"
                )
        entry["execution"] = (
            execute_sample(platform_name, rep, examples, execute, rng, strategy, sim_check, estimate_error)
            if execute
            else {}
        )
        progress(f"{obj} execution check: {entry['execution']}")
        summary["objects"][obj] = entry
    with open(out / "adaptation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["object", "kind", "height", "x", "y", "base_x", "base_y", "valid", "max"])
        w.writerows(rows)
    (out / "adaptation.json").write_text(json.dumps(summary, indent=2))
    return summary
