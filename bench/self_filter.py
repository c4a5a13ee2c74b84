"""The robot self-filter (perception/self_filter.py) against pybullet's segmentation, an independent witness (its
renderer, visual meshes and kinematics; the filter: collision shapes, pinocchio), on every camera of every platform.

For random in-limit configurations that keep the arm off the table and 2.5 cm from two objects standing near it:
the robot's valid pixels missed, the objects' pixels falsely marked, with the camera's extrinsic exact and wrong by
a hand-eye calibration error (3, 5, 10 mm in a random direction, and 0.3 deg per 5 mm); the time per 640x480 frame
against the detector's on the same frame (the baseline, same run); and, on an empty table, what the detector calls
each shipped object, unmarked and marked (a region on the robot taken for an object).

    python bench/self_filter.py --configurations 20 --out docs/bench/perception/self_filter.json
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from pathlib import Path
from statistics import median

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import loadavg, machine, now

from qdgrasp.errors import PerceptionError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.perception.detect import GeometricDetector
from qdgrasp.perception.self_filter import RobotSelfFilter
from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.driver import RobotState
from qdgrasp.sim.world import World

OBJECTS = ("mug", "tomato_soup_can", "pudding_box", "power_drill", "bowl")
NEAR = (("mug", 0.35, 0.25), ("tomato_soup_can", 0.45, -0.2))
ERRORS_MM = (0.0, 3.0, 5.0, 10.0)


def _miscalibrated(T_W_C: np.ndarray, mm: float, rng: np.random.Generator) -> np.ndarray:
    """``T_W_C`` off by ``mm`` in a random direction and turned 0.06 deg per mm about a random axis."""
    d = rng.normal(size=3)
    axis = rng.normal(size=3)
    T = np.array(T_W_C, float)
    T[:3, 3] += d / np.linalg.norm(d) * mm / 1000.0
    T[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(0.06 * mm)).as_matrix() @ T[:3, :3]
    return T


def _detections(detector: GeometricDetector, frame, world: World) -> list[dict]:
    out = []
    for name in OBJECTS:
        try:
            det = detector.detect(frame, name)
        except PerceptionError:
            continue
        seg, fit = det.candidates[0]
        on_robot = float(np.mean(frame.segmentation[seg.mask] == world.robot))
        out.append({"object": name, "fit": round(fit, 3), "share_on_robot": round(on_robot, 3)})
    return out


def run(platform_name: str, n: int, seed: int) -> dict:
    platform = load_platform(platform_name)
    sf, detector = RobotSelfFilter(platform), GeometricDetector()
    rng = np.random.default_rng(seed)
    rows, empty = [], []
    with World(platform, seed=seed) as world:
        for camera in platform.config.cameras:  # the empty table, at home
            frame = world.render(camera)
            state = RobotState(*world.arm_state(), world.gripper_state())
            empty.append(
                {
                    "camera": camera,
                    "unmarked": _detections(detector, frame, world),
                    "marked": _detections(detector, sf.apply(frame, state), world),
                }
            )
        for name, x, y in NEAR:
            world.add_object(name, rest_pose(load_object(name), xy=(x, y), table_height=world.table_height))
        world.step(100)
        objects = list(world.objects.values())
        for q in world.clear_configurations(n - 1, rng):
            world.reset_robot(q)
            for camera in platform.config.cameras:
                frame = world.render(camera)
                valid = np.isfinite(frame.depth)
                robot = (frame.segmentation == world.robot) & valid
                on_objects = np.isin(frame.segmentation, objects) & valid
                row = {"camera": camera, "q": np.round(q, 3).tolist(), "robot_pixels": int(robot.sum())}
                for mm in ERRORS_MM:
                    seen = frame if mm == 0 else dataclasses.replace(frame, T_W_C=_miscalibrated(frame.T_W_C, mm, rng))
                    t = time.perf_counter()
                    marked = sf.mask(seen, q, world.gripper_state())
                    dt = time.perf_counter() - t
                    row[f"{mm:g}mm"] = {
                        "missed": int((robot & ~marked).sum()),
                        "object_pixels": int(on_objects.sum()),
                        "objects_marked": int((marked & on_objects).sum()),
                        "ms": 1e3 * dt,
                    }
                t = time.perf_counter()
                with contextlib.suppress(PerceptionError):
                    detector.detect(frame, "mug")
                row["detect_ms"] = 1e3 * (time.perf_counter() - t)
                rows.append(row)
    return {"platform": platform_name, "rows": rows, "empty_table": empty, "summary": _summary(rows, empty)}


def _summary(rows: list[dict], empty: list[dict]) -> dict:
    out = {}
    for mm in ERRORS_MM:
        k = f"{mm:g}mm"
        robot = sum(r["robot_pixels"] for r in rows)
        objs = sum(r[k]["object_pixels"] for r in rows)
        out[k] = {
            "robot_missed_share": sum(r[k]["missed"] for r in rows) / max(robot, 1),
            "worst_frame_missed_share": max(r[k]["missed"] / max(r["robot_pixels"], 1) for r in rows),
            "objects_marked_share": sum(r[k]["objects_marked"] for r in rows) / max(objs, 1),
            "frames_with_object_marked": sum(r[k]["objects_marked"] > 0 for r in rows),
        }
    out["frames"] = len(rows)
    out["mask_ms_median"] = median(r["0mm"]["ms"] for r in rows)
    out["detect_ms_median"] = median(r["detect_ms"] for r in rows)
    out["empty_table_false_detections"] = {kind: sum(len(e[kind]) for e in empty) for kind in ("unmarked", "marked")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", help="comma-separated (default: every discovered one)")
    ap.add_argument("--configurations", type=int, default=20, help="per platform, home included")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    load_before = loadavg()
    results = []
    for name in args.platforms.split(",") if args.platforms else available():
        r = run(name, args.configurations, args.seed)
        s = r["summary"]
        print(
            f"{name}: {s['frames']} frames; robot missed {100 * s['0mm']['robot_missed_share']:.2f} % "
            f"(10 mm off: {100 * s['10mm']['robot_missed_share']:.2f} %), object pixels marked "
            f"{100 * s['0mm']['objects_marked_share']:.3f} %; mask {s['mask_ms_median']:.0f} ms vs detect "
            f"{s['detect_ms_median']:.0f} ms; empty-table detections {s['empty_table_false_detections']}",
            flush=True,
        )
        results.append(r)
    record = {
        "date": now(),
        "machine": machine(),
        "load_before": load_before,
        "load_after": loadavg(),
        "command": "python bench/self_filter.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "results": results,
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
