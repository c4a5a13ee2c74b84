"""Every benchmark bench/all.py runs: its command at the documented ("full") and the quick size, and how its result
file reads as measures (ours beside the baseline run in the same process).

A measure: ``(name, unit, ours, baseline, kind)``; ``kind`` is "time" (lower is better), "rate" (higher is better)
or "accuracy" (higher is better, not expected to change with load). Each benchmark script writes one JSON file
(``{out}``) or folder (``{outdir}``); nothing here measures, it only reads.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from statistics import median

Measure = tuple[str, str, float | None, float | None, str]


@dataclass(frozen=True)
class Bench:
    name: str
    title: str
    command: list[str]  # argv after the interpreter; {out} / {outdir} are replaced
    full: list[str]
    quick: list[str]
    baseline: str  # what the baseline column is
    measures: Callable[[dict], list[Measure]]  # from the result as stored
    result_file: str = ""  # inside {outdir}, for benchmarks that write a folder


def read_result(out: Path, result_file: str) -> dict:
    """The script's result: its JSON file, or for a folder its ``result_file`` plus each JSONL file as a list."""
    if not result_file:
        return json.loads(out.read_text())
    result = json.loads((out / result_file).read_text())
    for f in sorted(out.glob("*.jsonl")):
        result[f.stem] = [json.loads(line) for line in f.read_text().splitlines() if line]
    return result


def _ik(d: dict) -> list[Measure]:
    rows = d["rows"]
    out: list[Measure] = []
    for plat in dict.fromkeys(r["platform"] for r in rows):
        pick = {(r["backend"], r["mode"]): r for r in rows if r["platform"] == plat}
        ours, trac, clik = pick.get(("pinocchio", "single")), pick.get(("tracik", "single")), pick["baseline", "single"]
        if ours and trac:
            out.append(
                (f"{plat} single solve, median (vs TRAC-IK)", "ms", ours["median_ms"], trac["median_ms"], "time")
            )
            out.append((f"{plat} single solve, p95 (vs TRAC-IK)", "ms", ours["p95_ms"], trac["p95_ms"], "time"))
            out.append(
                (
                    f"{plat} success 1 mm / 1° (vs TRAC-IK)",
                    "%",
                    100 * ours["success"],
                    100 * trac["success"],
                    "accuracy",
                )
            )
            out.append(
                (f"{plat} single solve, median (vs CLIK loop)", "ms", ours["median_ms"], clik["median_ms"], "time")
            )
        batch = pick.get(("pinocchio", "batch"))
        if batch and trac:
            out.append(
                (
                    f"{plat} batch solves/s (vs TRAC-IK looped)",
                    "1/s",
                    batch["solves_per_s"],
                    trac["solves_per_s"],
                    "rate",
                )
            )
    return out


def _plan(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for kind, label in (("free", "straight goal"), ("box", "box on the straight line")):
        o, b = d[f"ours_{kind}"]["median"], d[f"baseline_{kind}"]["median"]
        if o and b:
            out.append((f"plan, {label}, median", "ms", 1e3 * o["plan_s"], 1e3 * b["plan_s"], "time"))
            out.append((f"executed motion, {label}, median", "s", o["duration_s"], b["duration_s"], "accuracy_lower"))
    return out


def _sim(d: dict) -> list[Measure]:
    return [
        (
            "steps/s, our world with arm control (vs bare pybullet)",
            "1/s",
            d["world_with_arm_control_steps_per_s"],
            d["baseline_bare_steps_per_s"],
            "rate",
        ),
        (
            "steps/s, our world at rest (vs bare pybullet)",
            "1/s",
            d["world_steps_per_s"],
            d["baseline_bare_steps_per_s"],
            "rate",
        ),
        (
            "steps/s, object sleeping (vs bare pybullet)",
            "1/s",
            d["world_object_sleeping_steps_per_s"],
            d["baseline_bare_steps_per_s"],
            "rate",
        ),
        ("RGB-D frame 320x240, D435 noise", "ms", d["render_320x240_ms_median"], None, "time"),
        ("RGB-D frame 640x480, D435 noise", "ms", d["render_640x480_ms_median"], None, "time"),
    ]


def _track(d: dict) -> list[Measure]:
    return [
        (
            "per frame, median (vs locate every frame), rendering excluded",
            "ms",
            d["tracker_ms_median"],
            d["locate_ms_median"],
            "time",
        ),
        ("mean drift of the centre", "mm", d["mean_drift_mm"], None, "accuracy_lower"),
        ("frame rendering, median (not in either)", "ms", d["render_ms_median"], None, "time"),
    ]


def _perception(d: dict) -> list[Measure]:
    s = d
    pca = [r["pca_icp_s"] for r in d.get("scenes", []) if "pca_icp_s" in r]
    return [
        (
            "estimate, median (vs PCA + ICP on true pixels)",
            "s",
            s["runtime_median_s"],
            median(pca) if pca else None,
            "time",
        ),
        (
            "top-1 success (vs PCA + ICP on true pixels)",
            "%",
            100 * s["top1"],
            100 * s["pca_icp_top1"] if s["pca_icp_top1"] is not None else None,
            "accuracy",
        ),
        ("top-K success", "%", 100 * s["topk"], None, "accuracy"),
    ]


def _collision(d: dict) -> list[Measure]:
    return [
        ("one check, median (vs every pair exactly)", "us", d["broad_phase_us"], d["exhaustive_us"], "time"),
        ("verdict agreement", "%", 100 * d["agreement"], None, "accuracy"),
    ]


def _filter(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for r in d.get("rows", []):
        tag = f"{r['platform']} {r['kind']}, {r['pairs']} pairs"
        out.append(
            (f"{tag} (vs filter_reference, scaled)", "s", r["batched_s"], r["filter_reference_s_scaled"], "time")
        )
        out.append(
            (f"{tag}, one branch (vs filter_reference)", "s", r["one_branch_s"], r["filter_reference_s_scaled"], "time")
        )
        out.append(
            (
                f"{tag}, agreement with the independent reference",
                "%",
                100 * r["agreement_independent"],
                None,
                "accuracy",
            )
        )
    return out


def _adapt(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for name, o in d["objects"].items():
        for g in o["grids"]:
            if g["height"] == 0.0:
                tag = f"{name} {g['kind']} grid, {g['pairs']} pairs, z = 0"
                out.append((f"{tag}: adapt + filter", "s", g["seconds"], None, "time"))
                out.append((f"{tag}: feasible", "%", 100 * g["feasible_fraction"], None, "accuracy"))
        ex = o.get("execution")
        if ex and ex.get("executed"):
            out.append(
                (
                    f"{name}: executed success at new poses (vs the same at O_sim), {ex['executed']} grasps",
                    "%",
                    100 * ex["success_adapted"],
                    100 * ex["success_at_O_sim"],
                    "accuracy",
                )
            )
    return out


def _qd(d: dict) -> list[Measure]:
    rate = d.get("evals_per_s_per_core")
    out: list[Measure] = [("evaluations/s per core, random genomes", "1/s", rate, None, "rate")]
    scs, rand = d.get("me-scs"), d.get("me-rand")
    if scs and rand:
        out.append(
            (
                f"successful cells at {d['budget']} evaluations (vs ME-rand)",
                "cells",
                scs["successful_cells"],
                rand["successful_cells"],
                "accuracy",
            )
        )
        out.append(
            (
                "evaluations/s, ME-scs on the workers (vs ME-rand)",
                "1/s",
                scs["evals_per_s"],
                rand["evals_per_s"],
                "rate",
            )
        )
    return out


def _qd_cost(d: dict) -> list[Measure]:
    out: list[Measure] = []
    if "per_core" in d:
        pc = d["per_core"]
        out.append(
            (
                "evaluations/s per core (vs the previous episode)",
                "1/s",
                pc["after"]["evals_per_s"],
                pc["before"]["evals_per_s"],
                "rate",
            )
        )
    if "two_cores" in d:
        tc = d["two_cores"]
        out.append(
            (
                "successful cells per minute, 2 workers (vs the previous episode)",
                "1/min",
                median(r["cells_per_min"] for r in tc["after"]),
                median(r["cells_per_min"] for r in tc["before"]),
                "rate",
            )
        )
    return out


def _grasp(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for r in d["results"]:
        out.append(
            (
                f"{r['platform']} success (sim truth; paper's real robots 61 %)",
                "%",
                100 * r["success"],
                None,
                "accuracy",
            )
        )
        out.append((f"{r['platform']} grasp task, median", "s", r["task_s_median"], None, "time"))
        out.append((f"{r['platform']} tick, mean", "ms", r["tick_ms_mean"], None, "time"))
    return out


def _transport(d: dict) -> list[Measure]:
    s, m = d["lcm_stream"], d["lcm_memq_baseline"]
    return [
        ("status latency, median (vs LCM memq://)", "ms", s["latency_ms_median"], m["latency_ms_median"], "time"),
        ("status latency, p99 (vs LCM memq://)", "ms", s["latency_ms_p99"], m["latency_ms_p99"], "time"),
        ("status loss", "%", 100 * s["status_loss"], None, "accuracy_lower"),
        ("CAN round trip, median", "ms", d["can_udp_multicast"]["rtt_ms_median"], None, "time"),
    ]


def _limits(d: dict) -> list[Measure]:
    rows = d["rows"]
    out: list[Measure] = []
    for label in ("10 s, 10 ms waypoints", "100 s, 10 ms waypoints", "3600 s, 10 ms waypoints"):
        r = [x for x in rows if x.get("trajectory") == label]
        if r:
            r = r[-1]  # pass 2: the warm process
            old = r["old_s"] if r["old_s"] == r["old_s"] else None  # NaN: not run
            out.append(
                (
                    f"check {label.split(',')[0]} trajectory (vs the old sampled check)",
                    "ms",
                    1e3 * r["exact_s"],
                    None if old is None else 1e3 * old,
                    "time",
                )
            )
    return out


def _faults(d: dict) -> list[Measure]:
    return [
        (f"{k.split('/')[0]}: fault to stop, median", "ms", v["median_ms"], None, "time") for k, v in d["stops"].items()
    ]


BENCHES = [
    Bench(
        "ik",
        "IK",
        ["bench/ik.py", "--out", "{out}"],
        ["--single", "1000", "--batch", "10000"],
        ["--single", "100", "--batch", "2000", "--backends", "pinocchio"],
        "TRAC-IK / CLIK loop",
        _ik,
    ),
    Bench(
        "plan",
        "Approach planning",
        ["bench/plan.py", "--out", "{out}"],
        ["--queries", "30"],
        ["--queries", "12"],
        "plain OMPL RRTConnect",
        _plan,
    ),
    Bench(
        "sim",
        "Simulation",
        ["bench/sim.py", "--out", "{out}"],
        ["--steps", "20000", "--rounds", "10"],
        ["--steps", "4000", "--rounds", "4", "--frames", "3"],
        "bare pybullet",
        _sim,
    ),
    Bench(
        "collision",
        "Collision check",
        ["bench/collision.py", "--out", "{out}"],
        ["--configs", "2000", "--rounds", "5"],
        ["--configs", "400", "--rounds", "4"],
        "every pair, exact",
        _collision,
    ),
    Bench(
        "track",
        "Tracking",
        ["bench/track.py", "--out", "{out}"],
        ["--frames", "300", "--stride", "10"],
        ["--frames", "40", "--stride", "10"],
        "locate every frame",
        _track,
    ),
    Bench(
        "perception",
        "Pose estimation",
        ["-m", "qdgrasp.skills.cli", "bench", "perception", "--out", "{outdir}", "--track-frames", "0"],
        ["--scenes", "200"],
        ["--scenes", "10"],
        "PCA + ICP on true pixels",
        _perception,
        result_file="summary.json",
    ),
    Bench(
        "filter",
        "Feasibility filter",
        ["bench/filter.py", "--out", "{out}"],
        ["--repeat", "3", "--reference-sample", "500", "--independent-sample", "300"],
        [
            "--platforms",
            "fr3",
            "--kinds",
            "translation",
            "--grid",
            "20",
            "--repeat",
            "1",
            "--reference-sample",
            "50",
            "--independent-sample",
            "20",
        ],
        "filter_reference",
        _filter,
    ),
    Bench(
        "adapt",
        "Adaptation experiment",
        ["-m", "qdgrasp.skills.cli", "bench", "adapt", "--platform", "fr3", "--out", "{outdir}"],
        ["--objects", "mug,power_drill,pudding_box", "--grid", "50", "--execute", "30"],
        ["--objects", "mug", "--grid", "10", "--heights", "0", "--execute", "3"],
        "the same grasps at O_sim",
        _adapt,
        result_file="adaptation.json",
    ),
    Bench(
        "qd",
        "QD training",
        ["bench/qd.py", "--out", "{outdir}", "--checkpoints", "{outdir}/checkpoints"],
        ["--budget", "20000", "--workers", "2"],
        ["--budget", "100", "--workers", "2"],
        "ME-rand",
        _qd,
        result_file="fr3_mug.json",
    ),
    Bench(
        "qd_cost",
        "QD evaluation cost",
        ["bench/qd_cost.py", "--out", "{out}"],
        ["--agree", "120", "--rounds", "4", "--chunk", "50", "--cells-budget", "400"],
        ["--skip", "agree,cells", "--rounds", "2", "--chunk", "15"],
        "the previous episode",
        _qd_cost,
    ),
    Bench(
        "grasp",
        "Grasp missions",
        ["bench/grasp.py", "--out", "{out}"],
        ["--runs", "50"],
        ["--platforms", "fr3", "--runs", "2"],
        "(paper's real robots, not a run)",
        _grasp,
    ),
    Bench(
        "transport",
        "Transports",
        ["bench/transport.py", "--out", "{out}"],
        ["--seconds", "10"],
        ["--seconds", "3", "--frames", "500"],
        "LCM memq://",
        _transport,
    ),
    Bench(
        "limits",
        "Motion limit check",
        ["bench/limits.py", "--out", "{out}"],
        [],
        ["--repeat", "3", "--old-max-duration", "10"],
        "old sampled check",
        _limits,
    ),
    Bench(
        "faults",
        "Fault to stop",
        ["bench/faults.py", "--load", "idle", "--hold-minutes", "0", "--out", "{out}"],
        [],
        ["--scenarios", "hand_fault,second_publisher", "--trials", "5"],
        "-",
        _faults,
    ),
]
