"""``qdgrasp bench perception``: pose accuracy (ADD / ADD-S), top-1 / top-K success, runtime and tracking drift on
synthetic scenes, beside baselines run on the same scenes: a principal-axes + ICP estimator (what one writes
without a library), and Open3D's FPFH + RANSAC + ICP where Open3D is installed.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.icp import FINE_GATES, icp
from qdgrasp.perception.locate import locate
from qdgrasp.perception.metrics import pose_errors
from qdgrasp.perception.track import Tracker
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.camera import backproject
from qdgrasp.sim.camera import render
from qdgrasp.skills.perception.scenes import SceneMaker, look_at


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


def open3d_baseline(points: np.ndarray, name: str):
    """FPFH + RANSAC + point-to-plane ICP with Open3D, or None when Open3D is not installed."""
    try:
        import open3d as o3d
    except ImportError:
        return None
    g = model_geometry(name)
    voxel = 0.005

    def prep(p):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
        pc = pc.voxel_down_sample(voxel)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        f = o3d.pipelines.registration.compute_fpfh_feature(
            pc, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
        )
        return pc, f

    src, fs = prep(g.points)
    dst, fd = prep(points)
    reg = o3d.pipelines.registration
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
    return np.asarray(fine.transformation)


def run_benchmark(
    n_scenes: int = 200,
    out: Path | None = None,
    platform: str = "fr3",
    camera: str = "front_45",
    seed: int = 0,
    track_frames: int = 300,
    progress=print,
) -> dict:
    plat = load_platform(platform)
    maker = SceneMaker(plat, camera, seed=seed)
    rows = []
    t_start = time.perf_counter()
    try:
        for i in range(n_scenes):
            scene = maker.make(i)
            g = model_geometry(scene.target)
            row = {
                "scene": i,
                "object": scene.target,
                "mount": scene.mount,
                "distance": round(scene.distance, 3),
                "distractors": len(scene.distractors),
            }
            try:
                est = locate(scene.frame, scene.target)
                errs = [pose_errors(g, h.T_W_O, scene.T_W_O) for h in est.hypotheses]
                row.update(
                    top1=bool(errs[0]["success"]),
                    topk=any(e["success"] for e in errs),
                    k=len(errs),
                    error_mm=errs[0]["error"] * 1e3,
                    rotation_deg=errs[0]["rotation_deg"],
                    translation_mm=errs[0]["translation_m"] * 1e3,
                    runtime_s=est.runtime,
                    failure=None,
                )
            except PerceptionError as exc:
                row.update(top1=False, topk=False, k=0, runtime_s=None, failure=str(exc))
            truth = scene.frame.segmentation == scene.target_body
            pts = backproject(scene.frame, truth)
            row["visible_px"] = int(truth.sum())
            if len(pts) >= 30:
                t0 = time.perf_counter()
                T_b = pca_icp(pts, scene.target, scene.frame.T_W_C[:3, 3])
                row["pca_icp"] = bool(pose_errors(g, T_b, scene.T_W_O)["success"])
                row["pca_icp_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                T_o = open3d_baseline(pts, scene.target)
                if T_o is not None:
                    row["open3d"] = bool(pose_errors(g, T_o, scene.T_W_O)["success"])
                    row["open3d_s"] = time.perf_counter() - t0
            rows.append(row)
            if (i + 1) % 10 == 0 or i + 1 == n_scenes:
                progress(
                    f"  {i + 1}/{n_scenes} scenes: top-1 {np.mean([r['top1'] for r in rows]):.0%}, "
                    f"top-K {np.mean([r['topk'] for r in rows]):.0%} ({time.perf_counter() - t_start:.0f} s)"
                )
        tracking = run_tracking(maker, track_frames, progress) if track_frames else None
    finally:
        maker.close()
    summary = summarise(rows, tracking)
    summary.update(platform=platform, camera=camera, seed=seed, scenes=n_scenes)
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


def summarise(rows: list[dict], tracking: dict | None) -> dict:
    def share(key, subset=rows):
        vals = [r[key] for r in subset if key in r]
        return round(float(np.mean(vals)), 3) if vals else None

    times = [r["runtime_s"] for r in rows if r.get("runtime_s") is not None]
    by = defaultdict(list)
    for r in rows:
        by[("object", r["object"])].append(r)
        by[("mount", r["mount"])].append(r)
    return {
        "top1": share("top1"),
        "topk": share("topk"),
        "runtime_median_s": round(float(np.median(times)), 3) if times else None,
        "runtime_p90_s": round(float(np.percentile(times, 90)), 3) if times else None,
        "pca_icp_top1": share("pca_icp"),
        "open3d_top1": share("open3d"),
        "failures": sum(r["failure"] is not None for r in rows),
        "by_object": {
            k[1]: {"n": len(v), "top1": share("top1", v), "topk": share("topk", v)}
            for k, v in by.items()
            if k[0] == "object"
        },
        "by_mount": {
            k[1]: {"n": len(v), "top1": share("top1", v), "topk": share("topk", v)}
            for k, v in by.items()
            if k[0] == "mount"
        },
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
