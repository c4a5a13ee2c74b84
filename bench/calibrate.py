"""Hand-eye calibration accuracy in simulation: 10 set-ups (both platforms, each camera, the true camera pose moved
up to 5 cm and 5 deg away from the configured one, which is then only the starting guess), the project's solver
(OpenCV's robot-world closed form + a least-squares refinement) against OpenCV's classic ``calibrateHandEye``
(Tsai, Park, Daniilidis: closed forms) on the very same views, and the guess itself.

Eye-in-hand rows (``--mount wrist``): 10 set-ups of a wrist camera (both platforms; the true ``T_L_C`` up to 2 cm and
5 deg from the nominal mount, which is the guess; the board lying on the table up to 5 cm and 30 deg from its
nominal place), D435 depth and pixel noise, the project's solver (``calibrateHandEye`` + the least-squares refinement
over the board's corners) against ``calibrateHandEye`` alone with Tsai, Park and Daniilidis on the same views.

    python bench/calibrate.py [--mount fixed|wrist|both] [--setups 10] [--views 15] [--out FILE.json]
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
from qdgrasp.platforms.config import Camera, Pose
from qdgrasp.platforms.platform import Platform
from qdgrasp.skills.calibrate.board import Board
from qdgrasp.skills.calibrate.handeye import hand_eye
from qdgrasp.skills.calibrate.run import calibrate_in_sim
from qdgrasp.skills.calibrate.wrist import board_on_table, calibrate_wrist_in_sim

# the nominal wrist mounts (as a lab would first measure them): (link, T_L_C) by platform
WRIST_MOUNTS = {
    "fr3": ("panda_hand", Pose(xyz=[0.06, 0.0, 0.03], rpy=[0.0, 0.0, 1.5708])),
    "ur5_sih": ("tool0", Pose(xyz=[0.0, -0.09, 0.03], rpy=[0.0, 0.0, 0.0])),
}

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


def _perturbed(T: np.ndarray, mm: float, deg: float, rng: np.random.Generator) -> np.ndarray:
    d = np.eye(4)
    d[:3, :3] = Rotation.from_rotvec(np.radians(rng.uniform(-deg, deg, 3)) / np.sqrt(3)).as_matrix()
    d[:3, 3] = rng.uniform(-mm, mm, 3) / 1e3 / np.sqrt(3)
    return T @ d


def _with_wrist(platform: Platform, T_L_C: np.ndarray) -> Platform:
    """The platform with one more camera, 'wrist' (D435 intrinsics and noise), really at ``T_L_C`` on its link."""
    link = WRIST_MOUNTS[platform.name][0]
    pose = Pose(xyz=T_L_C[:3, 3].tolist(), quat=Rotation.from_matrix(T_L_C[:3, :3]).as_quat().tolist())
    cam = Camera(width=640, height=480, fx=615.0, fy=615.0, cx=320.0, cy=240.0, link=link, T_L_C=pose)
    config = platform.config.model_copy(update={"cameras": {**platform.config.cameras, "wrist": cam}})
    return Platform(config, platform.folder, platform.lines, platform.description)


def wrist_rows(setups: int, views: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed + 1)
    bases = [load_platform(n) for n in available() if n in WRIST_MOUNTS]
    rows = []
    for i in range(setups):
        base = bases[i % len(bases)]
        nominal = WRIST_MOUNTS[base.name][1].matrix()
        truth = _perturbed(nominal, 20.0, 5.0, rng)
        platform = _with_wrist(base, truth)
        plate = board_on_table(base)
        plate[:3, :3] = Rotation.from_euler("z", rng.uniform(-30, 30), degrees=True).as_matrix()
        plate[:2, 3] += rng.uniform(-0.05, 0.05, 2)
        t = time.perf_counter()
        cal = calibrate_wrist_in_sim(
            platform, "wrist", views=views, prior_T_L_C=nominal, T_W_plate=plate, seed=seed + i
        )
        row = {"platform": base.name, "camera": "wrist", "views": cal.used, "seconds": time.perf_counter() - t}
        row["ours"] = _error(truth, cal.result.T_L_C)
        row["guess"] = _error(truth, nominal)
        for name in BASELINES:
            row[name] = _error(truth, hand_eye(cal.T_W_L, cal.T_C_T, name))
        row["board"] = _error(plate @ Board().T_plate_board, cal.result.T_W_T)
        rows.append(row)
        _print_row(i, row)
    return rows


def _print_row(i: int, row: dict) -> None:
    print(
        f"{i + 1:2d} {row['platform']:8s} {row['camera']:9s} views {row['views']:2d}"
        + f"  ours {row['ours'][0]:5.2f} mm {row['ours'][1]:5.3f} deg"
        + "".join(f"  {n} {row[n][0]:6.2f} mm {row[n][1]:5.3f} deg" for n in BASELINES)
        + f"  guess {row['guess'][0]:5.1f} mm {row['guess'][1]:4.2f} deg"
        + (f"  board {row['board'][0]:4.1f} mm" if "board" in row else "")
        + f"  {row['seconds']:.1f} s",
        flush=True,
    )


def _summary(rows: list[dict]) -> dict:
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
    return summary


def fixed_rows(setups: int, views: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    platforms = [load_platform(n) for n in available()]
    with_cameras = [
        (p, c)
        for p in platforms
        if p.name != "scaffolded_from_template"
        for c, cam in p.config.cameras.items()
        if not cam.on_link
    ]
    rows = []
    for i in range(setups):
        base, camera = with_cameras[i % len(with_cameras)]
        moved, truth = _moved(base, camera, rng)
        t = time.perf_counter()
        cal = calibrate_in_sim(
            moved, camera, views=views, prior_T_W_C=base.config.cameras[camera].T_W_C.matrix(), seed=seed + i
        )
        row = {"platform": base.name, "camera": camera, "views": cal.used, "seconds": time.perf_counter() - t}
        row["ours"] = _error(truth, cal.result.T_W_C)
        row["guess"] = _error(truth, cal.prior_T_W_C)
        for name, method in BASELINES.items():
            row[name] = _error(truth, _opencv(cal.T_W_G, cal.T_C_T, method))
        rows.append(row)
        _print_row(i, row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mount", choices=["fixed", "wrist", "both"], default="both", help="eye-to-hand, eye-in-hand")
    ap.add_argument("--setups", type=int, default=10)
    ap.add_argument("--views", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    result = {}
    if args.mount in ("fixed", "both"):
        print("eye-to-hand (a world-fixed camera, the board on the flange)")
        rows = fixed_rows(args.setups, args.views, args.seed)
        result["eye_to_hand"] = {"rows": rows, "summary": _summary(rows)}
    if args.mount in ("wrist", "both"):
        print("eye-in-hand (a wrist camera, the board on the table)")
        rows = wrist_rows(args.setups, args.views, args.seed)
        result["eye_in_hand"] = {"rows": rows, "summary": _summary(rows)}
    if args.out:
        result |= {
            "date": date.today().isoformat(),
            "machine": f"{host.node()} {os.cpu_count()} cores",
            "load_before": load,
            "load_after": os.getloadavg()[0],
            "command": "python bench/calibrate.py " + " ".join(argv or []),
        }
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
