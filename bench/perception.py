"""Perception benchmark on two independent scene generators with Open3D's baselines in the same run, as markdown
tables (skills/bench/benchmark.py does the work; ``qdgrasp bench perception`` is the same with its defaults).

    nice -n 10 python bench/perception.py --scenes 60 --out docs/bench/perception

Open3D runs with one OpenMP thread unless OMP_NUM_THREADS says otherwise (``qdgrasp.skills.bench.open3d``), as
perception's torch does.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from qdgrasp.skills.bench.benchmark import KEYS, available_generators, run_benchmark

COLUMNS = ("n", "top1", "topk", "strict_add_top1", "adds_top1", "open3d", "open3d_adds", "open3d8", "open3d8_topk")


def table(title: str, groups: dict[str, dict]) -> str:
    head = f"| {title} | " + " | ".join(COLUMNS) + " |\n|" + "---|" * (len(COLUMNS) + 1) + "\n"
    cell = lambda v: "-" if v is None else f"{v:.0%}" if isinstance(v, float) else str(v)  # noqa: E731
    return head + "".join(f"| {k} | " + " | ".join(cell(g.get(c)) for c in COLUMNS) + " |\n" for k, g in groups.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--generators", default=",".join(available_generators()))
    ap.add_argument("--no-baselines", action="store_true")
    ap.add_argument("--track-frames", type=int, default=0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--objects", help="comma-separated targets (default: the whole catalogue)")
    args = ap.parse_args()
    s = run_benchmark(
        args.scenes,
        args.out,
        seed=args.seed,
        track_frames=args.track_frames,
        generators=tuple(args.generators.split(",")),
        baselines=not args.no_baselines,
        objects=args.objects.split(",") if args.objects else None,
    )
    print(table("all", {"all": {k: s.get(k) for k in (*KEYS, "n", "strict_add_top1")}}))
    for facet in ("generator", "mount", "upright", "object", "part"):
        print(table(facet, s.get(f"by_{facet}", {})))
    keys = ("runtime_median_s", "runtime_p90_s", "open3d_median_s", "open3d8_median_s", "failures")
    keys += ("lost_detections", "wrong_object", "false_detections", "false_rate", "seconds", "load_average")
    print(json.dumps({k: s[k] for k in keys}, indent=1))


if __name__ == "__main__":
    main()
