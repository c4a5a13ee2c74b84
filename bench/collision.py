"""Collision check benchmark: one configuration through coal's naive broad phase (bounding boxes first, the exact
test only for pairs whose boxes overlap) against every active pair tested exactly (``exhaustive=True``, the plain
reference), interleaved on the same configurations: microseconds per check and verdict agreement.

FR3 with the table and the mug (its mesh at the training pose), random configurations within the limits.

    python bench/collision.py [--configs 2000] [--rounds 5] [--out runs/bench/collision.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import cpu_model

from qdgrasp.objects import load_object
from qdgrasp.platforms import first_platform, load_platform


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=2000)
    ap.add_argument("--platform", help="default: the first discovered platform")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    p = load_platform(args.platform or first_platform())
    checker = p.collision()
    checker.add_table(0.0)
    T = np.eye(4)
    T[:3, 3] = [0.55, 0.0, 0.0]
    mug = load_object("mug")
    checker.add_mesh("object", mug.mesh.vertices, mug.mesh.faces, T)
    Q = np.random.default_rng(0).uniform(p.limits.lower, p.limits.upper, (args.configs, p.n_arm))
    checker.in_collision(Q[0])
    times: dict[str, list[float]] = {"broad_phase": [], "exhaustive": []}
    verdicts: dict[str, list[bool]] = {k: [] for k in times}
    chunks = np.array_split(np.arange(len(Q)), args.rounds)
    for r, idx in enumerate(chunks):
        for mode in ("broad_phase", "exhaustive") if r % 2 == 0 else ("exhaustive", "broad_phase"):
            t0 = time.perf_counter()
            v = [checker.in_collision(Q[i], exhaustive=mode == "exhaustive") for i in idx]
            times[mode].append((time.perf_counter() - t0) / len(idx))
            verdicts[mode] += v
    order = {k: np.array(v) for k, v in verdicts.items()}  # both in configuration order
    result = {
        "date": str(date.today()),
        "cpu_model": cpu_model(),
        "configs": args.configs,
        "broad_phase_us": 1e6 * float(np.median(times["broad_phase"])),
        "exhaustive_us": 1e6 * float(np.median(times["exhaustive"])),
        "colliding_share": float(np.mean(order["exhaustive"])),
        "agreement": float(np.mean(order["broad_phase"] == order["exhaustive"])),
    }
    print(json.dumps(result, indent=2))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
