"""``qdgrasp bench perception``: pose accuracy on scenes from two independent generators (the project's pybullet
scenes, ``scenes.py``, and Open3D ray casting, ``raycast.py``: every stable resting pose, cut and occluded targets),
per object, mount and generator: top-1 / top-K under the declared symmetry, strict ADD for the objects without one,
ADD-S for all; false detections on absent-target queries and lost detections on present ones; runtime; tracking
drift. Baselines on the same scenes and the target's true pixels: a principal-axes + ICP estimator, Open3D's
FPFH + RANSAC + ICP single-shot and its 8-hypothesis variant rescored by depth agreement (``pip install
qdgrasp[bench]``).
"""

from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qdgrasp.errors import PerceptionError, QDGraspError
from qdgrasp.objects import catalogue
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.icp import FINE_GATES, icp
from qdgrasp.perception.locate import locate
from qdgrasp.perception.metrics import SUCCESS_FRACTION, pose_errors
from qdgrasp.perception.parts import part_of, part_votes
from qdgrasp.perception.score import DepthAgreement
from qdgrasp.perception.track import Tracker
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.camera import backproject
from qdgrasp.sim.camera import render
from qdgrasp.skills.bench import open3d
from qdgrasp.skills.bench.scenes import SceneMaker, look_at


def pca_icp(points: np.ndarray, name: str, camera: np.ndarray) -> np.ndarray:
    """Baseline: align the principal axes of the observed points with the model's (4 proper sign choices), ICP each,
    keep the best fitness. Given the ground-truth object pixels, as the published baseline was."""
    g = model_geometry(name)

    def axes(p):
        c = p.mean(axis=0)
        return c, np.linalg.eigh(np.cov((p - c).T))[1][:, ::-1]

    c_obs, a_obs = axes(points)
    c_mod, a_mod = axes(g.points)
    cands = []
    for sx, sy in [(1, 1), (1, -1), (-1, 1), (-1, -1)]:
        A = a_obs * [sx, sy, sx * sy * np.linalg.det(a_obs) * np.linalg.det(a_mod)]
        T = np.eye(4)
        T[:3, :3] = A @ a_mod.T
        T[:3, 3] = c_obs - T[:3, :3] @ c_mod
        cands.append(T)
    T, fit, _ = icp(g, points[:: max(1, len(points) // 800)], np.array(cands), camera, FINE_GATES, exact=True)
    return T[int(np.argmax(fit))]


def open3d_hypotheses(points: np.ndarray, name: str, n: int = 1, seed: int = 0) -> list[np.ndarray] | None:
    """FPFH + RANSAC + point-to-plane ICP with Open3D, ``n`` times with different RANSAC seeds (its 8-hypothesis
    variant); None when Open3D is not installed (``pip install qdgrasp[bench]``)."""
    try:
        o3d = open3d()
    except ImportError:
        return None
    g = model_geometry(name)
    voxel = 0.005
    reg = o3d.pipelines.registration

    def prep(p):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
        pc = pc.voxel_down_sample(voxel)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        f = reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))
        return pc, f

    src, fs = prep(g.points)
    dst, fd = prep(points)
    out = []
    for k in range(n):
        o3d.utility.random.seed(seed + k)
        ransac = reg.registration_ransac_based_on_feature_matching(
            src,
            dst,
            fs,
            fd,
            True,
            1.5 * voxel,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel)],
            reg.RANSACConvergenceCriteria(100000, 0.999),
        )
        fine = reg.registration_icp(src, dst, voxel, ransac.transformation, reg.TransformationEstimationPointToPlane())
        out.append(np.asarray(fine.transformation))
    return out


def open3d_baseline(points: np.ndarray, name: str) -> np.ndarray | None:
    """Open3D's single-shot FPFH + RANSAC + ICP pose, or None when Open3D is not installed."""
    poses = open3d_hypotheses(points, name)
    return None if poses is None else poses[0]


GENERATORS = ("pybullet", "raycast")
ABSENT = ("other_object", "removed", "out_of_view", "hidden")  # "hidden": the raycast generator's board


def available_generators() -> tuple[str, ...]:
    """The generators this install can run: the ray-cast one needs Open3D (``pip install qdgrasp[bench]``)."""
    try:
        open3d()
    except ImportError:
        return GENERATORS[:1]
    return GENERATORS


def _makers(generators, platform: str, camera: str, seed: int, objects: list[str] | None = None) -> dict:
    makers = {}
    for gen in generators:
        if gen == "pybullet":
            makers[gen] = SceneMaker(load_platform(platform), camera, seed=seed, objects=objects, stances="any")
        elif gen == "raycast":
            from qdgrasp.skills.bench.raycast import RaycastMaker

            makers[gen] = RaycastMaker(seed=seed + 1, objects=objects)
        else:
            raise QDGraspError(f"unknown scene generator '{gen}'; known: {', '.join(GENERATORS)}")
    return makers


def evaluate(scene, baselines: bool = True) -> dict:
    """One present-target query: ours (top-1 and top-K under the declared symmetry, strict ADD, ADD-S, the chosen
    region's overlap with the target), Open3D single-shot and its 8 hypotheses rescored by depth agreement."""
    g = model_geometry(scene.target)
    truth = scene.frame.segmentation == scene.target_body
    row = {"visible_px": int(truth.sum()), "symmetric": g.symmetric, "part_visible": part_visible(scene)}
    try:
        est = locate(scene.frame, scene.target)
        errs = [pose_errors(g, h.T_W_O, scene.T_W_O) for h in est.hypotheses]
        ok = [e["success"] for e in errs]
        row.update(
            top1=ok[0],
            topk=any(ok),
            rank=ok.index(True) if any(ok) else None,
            k=len(errs),
            add_mm=errs[0]["add"] * 1e3,
            adds_mm=errs[0]["adds"] * 1e3,
            add_top1=errs[0]["add"] < SUCCESS_FRACTION * g.diameter,
            adds_top1=errs[0]["adds"] < SUCCESS_FRACTION * g.diameter,
            gap=float(min(est.gap, 1.0)),
            part=float(est.best.part),
            wrong_object=bool((est.segment.mask & truth).sum() < 0.5 * est.segment.pixels),
            runtime_s=est.runtime,
            failure=None,
        )
    except PerceptionError as exc:
        row.update(top1=False, topk=False, add_top1=False, adds_top1=False, runtime_s=None, failure=str(exc)[:200])
    pts = backproject(scene.frame, truth)
    if baselines and len(pts) >= 30:
        camera = scene.frame.T_W_C[:3, 3]
        row["pca_icp"] = bool(pose_errors(g, pca_icp(pts, scene.target, camera), scene.T_W_O)["success"])
        t0 = time.perf_counter()
        single = open3d_hypotheses(pts, scene.target)
        if single is not None:
            row["open3d_s"] = time.perf_counter() - t0
            e = pose_errors(g, single[0], scene.T_W_O)
            row["open3d"], row["open3d_adds"] = bool(e["success"]), bool(e["adds"] < SUCCESS_FRACTION * g.diameter)
            t0 = time.perf_counter()
            eight = np.stack(open3d_hypotheses(pts, scene.target, n=8, seed=1))
            scorer = DepthAgreement(scene.frame, _roi(truth), 2, mask=truth)
            agreement, _ = scorer(eight, g.points[g.sparse[:1500]], g.normals[g.sparse[:1500]])
            row["open3d8_s"] = time.perf_counter() - t0
            ok8 = [pose_errors(g, T, scene.T_W_O)["success"] for T in eight]
            row["open3d8"], row["open3d8_topk"] = bool(ok8[int(np.argmax(agreement))]), any(ok8)
    return row


PART_VISIBLE = 0.25  # of a part's pixels at the true pose, the net share seen for the part to count as visible


def part_visible(scene) -> bool | None:
    """Whether the target's declared part (the mug's handle) is visible at its true pose (parts.py); None for an
    object without one."""
    found = part_of(model_geometry(scene.target))
    if found is None:
        return None
    g = model_geometry(scene.target)
    net, cover = part_votes(scene.frame, scene.T_W_O[None], g.points[found[1]], g.normals[found[1]])
    return bool(net[0] >= PART_VISIBLE * max(cover[0], 1))


def _roi(mask: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(mask)
    m = max(10, int(0.5 * max(np.ptp(xs), np.ptp(ys))))
    return xs.min() - m, ys.min() - m, xs.max() + 1 + m, ys.max() + 1 + m


def absent_query(maker, scene, kind: str, rng: np.random.Generator) -> dict | None:
    """One absent-target query: passed (a false detection) or not; None when this kind of frame cannot be made."""
    name = scene.target
    if kind == "other_object":
        frame = scene.frame
        name = str(rng.choice([o for o in catalogue() if o not in {scene.target, *scene.distractors}]))
    else:
        frame = maker.absent(scene, kind)
    if frame is None:
        return None
    try:
        locate(frame, name)
        detected = True
    except PerceptionError:
        detected = False
    return {"kind": kind, "asked": name, "false_detection": detected}


def run_benchmark(
    n_scenes: int = 200,
    out: Path | None = None,
    platform: str = "fr3",
    camera: str = "front_45",
    seed: int = 0,
    track_frames: int = 300,
    progress=print,
    generators: tuple[str, ...] | None = None,
    baselines: bool = True,
    absent: bool = True,
    objects: list[str] | None = None,
) -> dict:
    """Scenes alternate between ``generators`` (default: both where Open3D is installed); each gives one
    present-target query and one absent-target one. ``objects``: the targets (default: the whole catalogue)."""
    generators = generators or available_generators()
    makers = _makers(generators, platform, camera, seed, objects)
    rng = np.random.default_rng(seed)
    rows = []
    t_start = time.perf_counter()
    try:
        for i in range(n_scenes):
            gen = generators[i % len(generators)]
            maker = makers[gen]
            scene = maker.make(i // len(generators))
            row = {
                "scene": i,
                "generator": gen,
                "object": scene.target,
                "mount": scene.mount,
                "upright": bool(scene.upright),
                "distance": round(scene.distance, 3),
                "distractors": len(scene.distractors),
                **evaluate(scene, baselines),
            }
            if absent:
                kinds = ABSENT if gen == "raycast" else ABSENT[:3]
                row["absent"] = absent_query(maker, scene, kinds[(i // len(generators)) % len(kinds)], rng)
            rows.append(row)
            if (i + 1) % 10 == 0 or i + 1 == n_scenes:
                progress(
                    f"  {i + 1}/{n_scenes} scenes: top-1 {np.mean([r['top1'] for r in rows]):.0%}, "
                    f"top-K {np.mean([r['topk'] for r in rows]):.0%} ({time.perf_counter() - t_start:.0f} s)"
                )
        tracking = None
        if track_frames and "pybullet" in makers:
            tracking = run_tracking(makers["pybullet"], track_frames, progress)
    finally:
        for m in makers.values():
            m.close()
    summary = summarise(rows, tracking)
    summary.update(platform=platform, camera=camera, seed=seed, scenes=n_scenes, generators=list(generators))
    summary.update(seconds=round(time.perf_counter() - t_start, 1), load_average=[round(x, 2) for x in os.getloadavg()])
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        plot(rows, out / "perception.png")
    return summary


def run_tracking(maker: SceneMaker, frames: int, progress=print, name: str = "cracker_box") -> dict:
    """Track ``name`` moved smoothly (translation up to 5 mm/frame, yaw) over ``frames`` frames; compare with
    re-running ``locate`` every frame (the baseline a tracker must beat on rate)."""

    scene = maker.make(maker.objects.index(name) if name in maker.objects else 0, distractors=0, mount="45deg")
    w = maker.world
    g = model_geometry(scene.target)
    T0 = scene.T_W_O
    cam = look_at(T0[:3, 3] + np.array([0.45, 0.25, 0.45]), T0[:3, 3])
    est = locate(render(w.client, maker.camera, T_W_C=cam, noise="d435", rng=maker.rng), scene.target)
    tracker = Tracker(scene.target, est.best.T_W_O, est.stats["table"])
    drift, adds_err, times, lost = [], [], [], 0
    centre = g.model.mesh.bounding_box.centroid
    for k in range(frames):
        T = T0.copy()
        T[:2, 3] += [0.08 * np.sin(2 * np.pi * k / 150), 0.05 * np.sin(2 * np.pi * k / 100)]
        c, s = np.cos(0.4 * np.sin(2 * np.pi * k / 200)), np.sin(0.4 * np.sin(2 * np.pi * k / 200))
        T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T0[:3, :3]
        w.set_object_pose("o0", T)
        st = tracker.update(render(w.client, maker.camera, T_W_C=cam, noise="d435", rng=maker.rng))
        times.append(st.runtime)
        lost += st.lost
        drift.append(np.linalg.norm((st.T_W_O[:3, :3] @ centre + st.T_W_O[:3, 3]) - (T[:3, :3] @ centre + T[:3, 3])))
        adds_err.append(pose_errors(g, st.T_W_O, T)["error"])
    t0 = time.perf_counter()
    for _ in range(5):
        locate(render(w.client, maker.camera, T_W_C=cam, noise="d435", rng=maker.rng), scene.target)
    locate_s = (time.perf_counter() - t0) / 5
    result = {
        "object": scene.target,
        "frames": frames,
        "mean_drift_mm": float(np.mean(drift) * 1e3),
        "max_drift_mm": float(np.max(drift) * 1e3),
        "mean_error_mm": float(np.mean(adds_err) * 1e3),
        "rate_hz": float(1 / np.mean(times)),
        "median_ms": float(np.median(times) * 1e3),
        "lost_frames": int(lost),
        "locate_every_frame_hz": float(1 / locate_s),
    }
    progress(f"  tracking {frames} frames: drift {result['mean_drift_mm']:.1f} mm mean, {result['rate_hz']:.0f} Hz")
    return result


KEYS = ("top1", "topk", "add_top1", "adds_top1", "pca_icp", "open3d", "open3d_adds", "open3d8", "open3d8_topk")


def _rates(rows: list[dict]) -> dict:
    def share(key):
        vals = [r[key] for r in rows if r.get(key) is not None]
        return round(float(np.mean(vals)), 3) if vals else None

    out = {"n": len(rows), **{k: share(k) for k in KEYS}}
    strict = [r["add_top1"] for r in rows if not r["symmetric"]]
    out["strict_add_top1"] = round(float(np.mean(strict)), 3) if strict else None  # non-symmetric objects only
    return out


def summarise(rows: list[dict], tracking: dict | None) -> dict:
    def median(key, subset=rows):
        vals = [r[key] for r in subset if r.get(key) is not None]
        return round(float(np.median(vals)), 3) if vals else None

    by = defaultdict(lambda: defaultdict(list))
    for r in rows:
        for facet in ("generator", "object", "mount", "upright"):
            by[facet][str(r[facet])].append(r)
        if r.get("part_visible") is not None:  # the handle's side: is it decided when the handle is seen?
            by["part"][f"{r['object']} part {'visible' if r['part_visible'] else 'hidden'}"].append(r)
    absent = [r["absent"] for r in rows if r.get("absent")]
    kinds = defaultdict(list)
    for a in absent:
        kinds[a["kind"]].append(a["false_detection"])
    lost = [r["failure"] is not None and "not in view" in r["failure"] for r in rows]
    return {
        **_rates(rows),
        "runtime_median_s": median("runtime_s"),
        "runtime_p90_s": round(float(np.percentile([r["runtime_s"] for r in rows if r["runtime_s"]], 90)), 3)
        if any(r["runtime_s"] for r in rows)
        else None,
        "open3d_median_s": median("open3d_s"),
        "open3d8_median_s": median("open3d8_s"),
        "failures": sum(r["failure"] is not None for r in rows),
        "lost_detections": int(np.sum(lost)),
        "wrong_object": int(sum(bool(r.get("wrong_object")) for r in rows)),
        "false_detections": {k: {"false": int(np.sum(v)), "of": len(v)} for k, v in kinds.items()},
        "false_rate": round(float(np.mean([a["false_detection"] for a in absent])), 3) if absent else None,
        **{f"by_{facet}": {k: _rates(v) for k, v in sorted(groups.items())} for facet, groups in by.items()},
        "tracking": tracking,
    }


def plot(rows: list[dict], path: Path) -> None:
    objects = sorted({r["object"] for r in rows})
    fig, ax = plt.subplots(figsize=(10, 4))
    x = np.arange(len(objects))
    for off, key, label in [(-0.27, "top1", "ours top-1"), (0.0, "topk", "ours top-K"), (0.27, "pca_icp", "PCA+ICP")]:
        vals = [np.mean([r.get(key, False) for r in rows if r["object"] == o]) for o in objects]
        ax.bar(x + off, vals, width=0.27, label=label)
    ax.set_xticks(x, objects, rotation=30, ha="right")
    ax.set_ylabel("success (ADD / ADD-S < 0.1 d)")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
