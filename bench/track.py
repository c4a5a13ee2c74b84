"""Tracking benchmark: the tracker against re-running detection + estimation (``locate``) on every frame, both timed
on the same pre-rendered frames (rendering excluded from both; its time is reported beside).

The cracker box moved smoothly on the table (up to 5 mm/frame and ±23° of yaw), seen from a 45° mount, as in
``qdgrasp bench perception``'s tracking run; frames stamped at ``--fps`` (the tracker's velocity filter runs on the
stamps). The tracker runs on every frame (it needs the previous pose); the
baseline on every ``--stride``-th frame, interleaved with it. Accuracy: drift of the box's centre and ADD.

    python bench/track.py [--frames 300] [--stride 10] [--fps 30] [--out runs/bench/track.json]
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import cpu_model

from qdgrasp.perception.locate import locate
from qdgrasp.perception.track import Tracker
from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.sim.camera import render
from qdgrasp.skills.bench.benchmark import model_geometry, pose_errors
from qdgrasp.skills.bench.scenes import SceneMaker, look_at


def poses(T0: np.ndarray, frames: int) -> list[np.ndarray]:
    out = []
    for k in range(frames):
        T = T0.copy()
        T[:2, 3] += [0.08 * np.sin(2 * np.pi * k / 150), 0.05 * np.sin(2 * np.pi * k / 100)]
        c, s = np.cos(0.4 * np.sin(2 * np.pi * k / 200)), np.sin(0.4 * np.sin(2 * np.pi * k / 200))
        T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T0[:3, :3]
        out.append(T)
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--stride", type=int, default=10, help="the baseline runs on every stride-th frame")
    ap.add_argument("--platform", help="default: the first discovered platform with a camera")
    ap.add_argument("--camera", help="default: its first camera")
    ap.add_argument("--object", default="cracker_box")
    ap.add_argument("--fps", type=float, default=30.0, help="the frames' stamps: k / fps")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    name = args.platform or first_platform("has a camera", lambda p: bool(p.config.cameras))
    platform = load_platform(name)
    maker = SceneMaker(platform, args.camera or next(iter(platform.config.cameras)), seed=0)
    try:
        scene = maker.make(maker.objects.index(args.object), distractors=0, mount="45deg")
        w = maker.world
        g = model_geometry(scene.target)
        cam = look_at(scene.T_W_O[:3, 3] + np.array([0.45, 0.25, 0.45]), scene.T_W_O[:3, 3])
        first = render(w.client, maker.camera, T_W_C=cam, noise="d435", rng=maker.rng)
        truth = poses(scene.T_W_O, args.frames)
        frames, render_s = [], []
        for k, T in enumerate(truth):
            w.set_object_pose("o0", T)
            t0 = time.perf_counter()
            frames.append(render(w.client, maker.camera, T_W_C=cam, noise="d435", rng=maker.rng, stamp=k / args.fps))
            render_s.append(time.perf_counter() - t0)
    finally:
        maker.close()
    est = locate(first, scene.target)
    tracker = Tracker(scene.target, est.best.T_W_O, est.stats["table"])
    centre = g.model.mesh.bounding_box.centroid
    track_cpu: list[float] = []  # CPU seconds (this process, all threads): what a loaded machine does not inflate
    track_s, locate_s, drift, err, lost, locate_ok = [], [], [], [], 0, 0
    for k, (frame, T) in enumerate(zip(frames, truth, strict=True)):
        t0, c0 = time.perf_counter(), time.process_time()
        st = tracker.update(frame)
        track_s.append(time.perf_counter() - t0)
        track_cpu.append(time.process_time() - c0)
        lost += st.lost
        drift.append(np.linalg.norm((st.T_W_O[:3, :3] @ centre + st.T_W_O[:3, 3]) - (T[:3, :3] @ centre + T[:3, 3])))
        err.append(pose_errors(g, st.T_W_O, T)["error"])
        if k % args.stride == 0:
            t0 = time.perf_counter()
            e = locate(frame, scene.target)
            locate_s.append(time.perf_counter() - t0)
            locate_ok += bool(pose_errors(g, e.best.T_W_O, T)["success"])
    result = {
        "date": str(date.today()),
        "cpu_model": cpu_model(),
        "object": scene.target,
        "frames": args.frames,
        "tracker_ms_median": 1e3 * float(np.median(track_s)),
        "tracker_hz": float(1 / np.mean(track_s)),
        "tracker_cpu_ms_median": 1e3 * float(np.median(track_cpu)),
        "tracker_cpu_hz": float(1 / np.mean(track_cpu)),
        "camera": f"{maker.camera.width}x{maker.camera.height}",
        "load_1min": os.getloadavg()[0],
        "locate_ms_median": 1e3 * float(np.median(locate_s)),
        "locate_hz": float(1 / np.mean(locate_s)),
        "locate_frames": len(locate_s),
        "locate_success": locate_ok / len(locate_s),
        "render_ms_median": 1e3 * float(np.median(render_s)),
        "mean_drift_mm": 1e3 * float(np.mean(drift)),
        "max_drift_mm": 1e3 * float(np.max(drift)),
        "mean_error_mm": 1e3 * float(np.mean(err)),
        "lost_frames": int(lost),
    }
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
