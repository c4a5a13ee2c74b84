"""Calibrate perception's presence decision: the threshold on the presence score (perception/presence.py) below
which the named object is reported not in view.

Scenes come from the project's generator (skills/perception/scenes.py). Each gives one present-target query (the
target asked for) and up to three absent-target ones: another catalogue object asked for (not on the table: the
target and the distractors stand where it would be), the same camera after the target is taken away (only the
distractors, or an empty table), the camera turned so that the target is out of its field of view. The exponent
of the size fit and the threshold are chosen on the scenes of one seed (fewest false + lost detections, then the
widest margin) and measured on the scenes of another seed; the result is written for perception to read.

    nice -n 5 python bench/presence.py --scenes 40 --out perception/presence.json

``--threads N`` instead times N pose estimates with torch at one thread (perception's setting,
perception/threads.py) and at torch's default (one per core), alternating on the same scenes, under the current
load.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from pathlib import Path

import numpy as np

from qdgrasp.errors import PerceptionError
from qdgrasp.objects import catalogue
from qdgrasp.perception.detect import GeometricDetector
from qdgrasp.perception.locate import estimate
from qdgrasp.perception.presence import presence_score
from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.skills.perception.scenes import SceneMaker

EXPONENTS = [(a, b) for a in (0.0, 0.5, 1.0, 2.0) for b in (0.0, 0.5, 1.0, 2.0)]  # of the size fit, the fitness
KINDS = ("present", "other_object", "removed", "out_of_view")


def query(detector: GeometricDetector, frame, name: str) -> tuple[float, float, float] | None:
    """(agreement, size fit, fitness) of the best hypothesis for ``name``; None when detection says not in view."""
    try:
        est = estimate(frame, detector.detect(frame, name), presence=False)
    except PerceptionError:
        return None
    return est.best.score, est.stats["size_fit"], est.best.fitness


def records(platform: str, seed: int, scenes: int, deadline: float) -> list[dict]:
    """One record per query: kind, object asked for, scene index, (agreement, fit, fitness) or None."""
    p = load_platform(platform)
    maker = SceneMaker(p, next(iter(p.config.cameras)), seed=seed)
    detector, rng, out = GeometricDetector(), np.random.default_rng(seed), []
    try:
        for i in range(scenes):
            if time.monotonic() > deadline:
                break
            s = maker.make(i)
            other = str(rng.choice([o for o in catalogue() if o not in {s.target, *s.distractors}]))
            frames = {"present": (s.frame, s.target), "other_object": (s.frame, other)}
            frames["out_of_view"] = (maker.absent(s, "out_of_view"), s.target)
            frames["removed"] = (maker.absent(s, "removed"), s.target)
            for kind in KINDS:
                frame, name = frames[kind]
                if frame is not None:
                    out.append(
                        {"kind": kind, "object": name, "scene": i, "mount": s.mount, "q": query(detector, frame, name)}
                    )
    finally:
        maker.close()
    return out


def scores(recs: list[dict], w: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Presence scores of the present and the absent queries (0 where detection already said not in view)."""
    p = [presence_score(*r["q"], exponents=w) if r["q"] else 0.0 for r in recs]
    present = np.array([x for x, r in zip(p, recs, strict=True) if r["kind"] == "present"])
    absent = np.array([x for x, r in zip(p, recs, strict=True) if r["kind"] != "present"])
    return present, absent


def choose(recs: list[dict]) -> tuple[tuple[float, float], float]:
    """(exponents, threshold) with the lowest worse rate of false and lost detections (the goals are rates, and
    absent queries outnumber present ones three to one), then the fewest errors, then the widest margin."""
    best = None
    for w in EXPONENTS:
        present, absent = scores(recs, w)
        values = np.unique(np.concatenate([present, absent, [0.0, 1.0]]))
        for lo, hi in itertools.pairwise(values):
            t = 0.5 * (lo + hi)
            false, lost = (absent >= t).mean(), (present < t).mean()
            key = (max(false, lost), false + lost, -(hi - lo))
            if best is None or key < best[0]:
                best = (key, w, float(t))
    return best[1], best[2]


def rates(recs: list[dict], w: tuple[float, float], t: float) -> dict:
    present, absent = scores(recs, w)
    by_kind = {}
    for kind in KINDS[1:]:
        _, a = scores([r for r in recs if r["kind"] in ("present", kind)], w)
        by_kind[kind] = {"false": int((a >= t).sum()), "of": len(a)}
    return {
        "false_detections": int((absent >= t).sum()),
        "absent_scenes": len(absent),
        "false_rate": float((absent >= t).mean()) if len(absent) else None,
        "lost_detections": int((present < t).sum()),
        "present_scenes": len(present),
        "lost_rate": float((present < t).mean()) if len(present) else None,
        "absent_by_kind": by_kind,
        "present_margin": float(present.min() - t) if len(present) else None,
        "absent_margin": float(t - absent.max()) if len(absent) else None,
    }


def threads_bench(platform: str, n: int, seed: int) -> dict:
    """Seconds per estimate with 1 thread and with torch's default, paired on the same frames."""
    from qdgrasp.perception.threads import torch

    default = os.cpu_count() or 1
    p = load_platform(platform)
    maker = SceneMaker(p, next(iter(p.config.cameras)), seed=seed)
    detector, times = GeometricDetector(), {1: [], default: []}
    try:
        for i in range(n):
            s = maker.make(i)
            det = detector.detect(s.frame, s.target)
            for k in (1, default) if i % 2 else (default, 1):
                torch.set_num_threads(k)
                t = time.perf_counter()
                estimate(s.frame, det, presence=False)
                times[k].append(time.perf_counter() - t)
    finally:
        torch.set_num_threads(1)
        maker.close()
    return {
        "estimates": n,
        "median_s": {f"{k} thread(s)": round(float(np.median(v)), 3) for k, v in times.items()},
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", help="whose first camera sees the scenes (default: the first with a camera)")
    ap.add_argument("--scenes", type=int, default=40, help="scenes per split (each gives up to 4 queries)")
    ap.add_argument("--train-seed", type=int, default=101)
    ap.add_argument("--test-seed", type=int, default=202)
    ap.add_argument("--budget", type=float, default=540.0, help="seconds in all; each split stops at its half")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "perception" / "presence.json")
    ap.add_argument("--records", type=Path, help="also write every query's scores here (JSON)")
    ap.add_argument("--from-records", type=Path, help="choose and measure on the scores saved by --records")
    ap.add_argument("--threads", type=int, default=0, help="time this many estimates at 1 vs default threads")
    args = ap.parse_args()
    platform = args.platform or first_platform("has a camera", lambda p: bool(p.config.cameras))
    if args.threads:
        print(json.dumps(threads_bench(platform, args.threads, args.test_seed), indent=2))
        return
    start = time.monotonic()
    if args.from_records:
        saved = json.loads(args.from_records.read_text())
        train, test = saved["train"], saved["held_out"]
    else:
        train = records(platform, args.train_seed, args.scenes, start + args.budget / 2)
        test = records(platform, args.test_seed, args.scenes, start + args.budget)
    w, t = choose(train)
    result = {
        "threshold": round(t, 4),
        "fit_exponent": w[0],
        "fitness_exponent": w[1],
        "score": "agreement * size_fit ** fit_exponent * fitness ** fitness_exponent (perception/presence.py)",
        "command": f"nice -n 5 python bench/presence.py --scenes {args.scenes} --budget {args.budget:g}"
        + (f" --from-records {args.from_records}" if args.from_records else ""),
        "train": {"seed": args.train_seed, "scenes": len({r["scene"] for r in train}), **rates(train, w, t)},
        "held_out": {"seed": args.test_seed, "scenes": len({r["scene"] for r in test}), **rates(test, w, t)},
        "seconds": round(time.monotonic() - start, 1),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    if args.records and not args.from_records:
        args.records.write_text(json.dumps({"train": train, "held_out": test}, indent=1))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
