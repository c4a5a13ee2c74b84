"""Hand-eye calibration accuracy in simulation: 10 set-ups (both platforms, each camera, the true camera pose moved
up to 5 cm and 5 deg away from the configured one, which is then only the starting guess), the project's solver
(OpenCV's robot-world closed form + a least-squares refinement) against OpenCV's classic ``calibrateHandEye``
(Tsai, Park, Daniilidis: closed forms) on the very same views, and the guess itself.

    python bench/calibrate.py [--setups 10] [--views 15] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import time
from datetime import date
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.config import Pose
from qdgrasp.platforms.platform import Platform
from qdgrasp.skills.calibrate.run import calibrate_in_sim

BASELINES = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


def _error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(A) @ B
    return 1e3 * float(np.linalg.norm(d[:3, 3])), float(
        np.degrees(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))
    )


def _moved(platform: Platform, camera: str, rng: np.random.Generator) -> tuple[Platform, np.ndarray]:
    """The platform with its camera really somewhere else (the simulator renders from there)."""
    cam = platform.config.cameras[camera]
    d = np.eye(4)
    d[:3, :3] = Rotation.from_rotvec(np.radians(rng.uniform(-5, 5, 3)) / np.sqrt(3)).as_matrix()
    d[:3, 3] = rng.uniform(-0.05, 0.05, 3) / np.sqrt(3)
    T = cam.T_W_C.matrix() @ d
    pose = Pose(xyz=T[:3, 3].tolist(), quat=Rotation.from_matrix(T[:3, :3]).as_quat().tolist())
    cams = {**platform.config.cameras, camera: cam.model_copy(update={"T_W_C": pose})}
    config = platform.config.model_copy(update={"cameras": cams})
    return Platform(config, platform.folder, platform.lines, platform.description), T


def _opencv(T_W_G, T_C_T, method: int) -> np.ndarray:
    """Eye-to-hand with ``calibrateHandEye``: the arm's poses inverted give the camera in the world."""
    inv = [np.linalg.inv(T) for T in T_W_G]
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in inv],
        [T[:3, 3:4] for T in inv],
        [T[:3, :3] for T in T_C_T],
        [T[:3, 3:4] for T in T_C_T],
        method=method,
    )
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, np.ravel(t)
    return X


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setups", type=int, default=10)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    platforms = [load_platform(n) for n in available()]
    with_cameras = [(p, c) for p in platforms if p.name != "scaffolded_from_template" for c in p.config.cameras]
    rows = []
    load = os.getloadavg()[0]
    for i in range(args.setups):
        base, camera = with_cameras[i % len(with_cameras)]
        moved, truth = _moved(base, camera, rng)
        t = time.perf_counter()
        cal = calibrate_in_sim(
            moved, camera, views=args.views, prior_T_W_C=base.config.cameras[camera].T_W_C.matrix(), seed=args.seed + i
        )
        row = {"platform": base.name, "camera": camera, "views": cal.used, "seconds": time.perf_counter() - t}
        row["ours"] = _error(truth, cal.result.T_W_C)
        row["guess"] = _error(truth, cal.prior_T_W_C)
        for name, method in BASELINES.items():
            row[name] = _error(truth, _opencv(cal.T_W_G, cal.T_C_T, method))
        rows.append(row)
        print(
            f"{i + 1:2d} {base.name:8s} {camera:9s} views {cal.used:2d}"
            + "".join(f"  {n} {row[n][0]:5.2f} mm {row[n][1]:5.3f} deg" for n in ["ours"])
            + "".join(f"  {n} {row[n][0]:6.2f} mm {row[n][1]:5.3f} deg" for n in BASELINES)
            + f"  guess {row['guess'][0]:5.1f} mm {row['guess'][1]:4.2f} deg  {row['seconds']:.1f} s",
            flush=True,
        )
    summary = {}
    for name in ["ours", *BASELINES, "guess"]:
        mm = np.array([r[name][0] for r in rows])
        deg = np.array([r[name][1] for r in rows])
        summary[name] = {
            "median_mm": float(np.median(mm)),
            "max_mm": float(mm.max()),
            "median_deg": float(np.median(deg)),
            "max_deg": float(deg.max()),
        }
        print(
            f"{name:11s} median {np.median(mm):6.2f} mm {np.median(deg):5.3f} deg"
            f"   max {mm.max():6.2f} mm {deg.max():5.3f} deg"
        )
    if args.out:
        result = {
            "date": date.today().isoformat(),
            "machine": f"{host.node()} {os.cpu_count()} cores",
            "load_before": load,
            "load_after": os.getloadavg()[0],
            "command": "python bench/calibrate.py " + " ".join(argv or []),
            "rows": rows,
            "summary": summary,
        }
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
