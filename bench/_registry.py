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
    record: str = ""  # the harness's record in docs/bench/ (default <name>.json; another where that is the script's)

    @property
    def record_file(self) -> str:
        return self.record or f"{self.name}.json"

    @property
    def script(self) -> str | None:
        """The bench/*.py file this benchmark runs (None for a ``qdgrasp`` subcommand)."""
        return next((a for a in self.command if a.endswith(".py")), None)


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
    pca_top1 = s.get("pca_icp", s.get("pca_icp_top1"))  # the summary's key before and after it was renamed
    out: list[Measure] = [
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
            None if pca_top1 is None else 100 * pca_top1,
            "accuracy",
        ),
    ]
    if s.get("open3d") is not None:
        out.append(
            ("estimate, median (vs Open3D RANSAC + ICP)", "s", s["runtime_median_s"], s["open3d_median_s"], "time")
        )
        out.append(("top-1 success (vs Open3D RANSAC + ICP)", "%", 100 * s["top1"], 100 * s["open3d"], "accuracy"))
    out.append(("top-K success", "%", 100 * s["topk"], None, "accuracy"))
    return out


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
    ag = d.get("agreement", {})
    same = ag.get("after_vs_itself_chunks_reversed")
    if same:
        out.append(
            (
                f"same result, {ag['genomes']} genomes, chunks dealt in reverse (vs the old episode fed in reverse)",
                "%",
                100 * min(same.values()) / ag["genomes"],
                100 * min(ag["before_vs_itself_reversed"].values()) / ag["genomes"],
                "accuracy",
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
    normal = d.get("lcm_stream_normal")  # the stream with driver.realtime: off (records before it have none)
    return [
        ("status latency, median (vs LCM memq://)", "ms", s["latency_ms_median"], m["latency_ms_median"], "time"),
        (
            "status latency, p99 (vs normal scheduling)" if normal else "status latency, p99 (vs LCM memq://)",
            "ms",
            s["latency_ms_p99"],
            normal["latency_ms_p99"] if normal else m["latency_ms_p99"],
            "time",
        ),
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


def _calibrate(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for key, label in (("eye_to_hand", "fixed camera"), ("eye_in_hand", "wrist camera")):
        if key not in d:
            continue
        sm = d[key]["summary"]
        best = min(("tsai", "park", "daniilidis"), key=lambda k: sm[k]["median_mm"])  # the best closed form here
        out.append(
            (
                f"{label}: position error, median (vs {best}, the best closed form)",
                "mm",
                sm["ours"]["median_mm"],
                sm[best]["median_mm"],
                "accuracy_lower",
            )
        )
        out.append(
            (
                f"{label}: rotation error, median (vs {best})",
                "deg",
                sm["ours"]["median_deg"],
                sm[best]["median_deg"],
                "accuracy_lower",
            )
        )
        out.append(
            (f"{label}: one calibration, median", "s", median(r["seconds"] for r in d[key]["rows"]), None, "time")
        )
    return out


def _status_gaps(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for name in dict.fromkeys(r["platform"] for r in d["rows"]):
        normal, rt = (
            next(r for r in d["rows"] if r["platform"] == name and (r["rt_priority"] > 0) == k) for k in (0, 1)
        )
        out.append(
            (
                f"{name}: longest status gap (vs the robot side at SCHED_RR)",
                "ms",
                normal["gap_max_ms"],
                rt["gap_max_ms"],
                "time",
            )
        )
        out.append((f"{name}: gaps over 150 ms", "", normal["gaps_over_150_ms"], rt["gaps_over_150_ms"], "time"))
    return out


def _camera_stream(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for r in d["rows"]:
        tag = f"{r['platform']} {r['camera']}"
        out.append(
            (f"{tag}: frames/s on LCM (vs rendered in-process)", "1/s", r.get("fps"), r["in_process_fps"], "rate")
        )
        out.append((f"{tag}: capture to receipt, median", "ms", r.get("latency_p50_ms"), None, "time"))
        out.append((f"{tag}: capture to receipt, p99", "ms", r.get("latency_p99_ms"), None, "time"))
        out.append((f"{tag}: frames lost", "%", 100 * r.get("loss", 1.0), None, "accuracy_lower"))
    return out


def _dynamic(d: dict) -> list[Measure]:
    cells: dict[tuple, dict] = {}
    for c in d["results"]:
        cells.setdefault((c["platform"], c["object"], c["scenario"], c["size"]), {})[c["pipeline"]] = c
    out: list[Measure] = []
    for (plat, obj, kind, size), by in cells.items():
        ours, base = by.get("closed_loop"), by.get("open_loop")
        unit = "cm/s" if kind == "conveyor" else "cm"
        tag = f"{plat} {obj}, {kind} {size:g} {unit}"
        if ours:
            n = ours["runs"]
            b = base or {}
            out.append(
                (
                    f"{tag}: success of {n} (vs open loop)",
                    "%",
                    100 * ours["success"],
                    100 * b["success"] if b else None,
                    "accuracy",
                )
            )
            out.append(
                (
                    f"{tag}: grasp time, median (vs open loop)",
                    "s",
                    ours["grasp_s_median"],
                    b.get("grasp_s_median"),
                    "time",
                )
            )
    return out


def _monitor(d: dict) -> list[Measure]:
    m, b = d["monitored"], d["baseline"]
    return [
        (
            f"tick at 50 Hz, mean, {d['monitor']} monitor polled (vs no monitor)",
            "ms",
            m["mean_ms"],
            b["mean_ms"],
            "time",
        ),
        (f"tick at 50 Hz, p99, {d['monitor']} monitor polled (vs no monitor)", "ms", m["p99_ms"], b["p99_ms"], "time"),
    ]


def _presence(d: dict) -> list[Measure]:
    h = d["held_out_all"]
    return [
        (
            f"false detections, held out ({h['absent_queries']} absent queries)",
            "%",
            100 * h["false_rate"],
            None,
            "accuracy_lower",
        ),
        (
            f"lost detections, held out ({h['present_queries']} present queries)",
            "%",
            100 * h["lost_rate"],
            None,
            "accuracy_lower",
        ),
        ("presence, CPU per present query, median", "s", h["present_cpu_median_s"], None, "time"),
    ]


def _robot_world(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for r in d["rows"]:
        tag = f"{r['platform']}, {r['poses']} poses"
        out.append(
            (
                f"{tag}: success, world: robot (vs world: sim)",
                "%",
                100 * r["robot"]["success"],
                100 * r["sim"]["success"],
                "accuracy",
            )
        )
        out.append(
            (
                f"{tag}: grasp, median, world: robot (vs world: sim)",
                "s",
                r["robot"]["seconds_median"],
                r["sim"]["seconds_median"],
                "time",
            )
        )
    return out


def _rtde_bridge(d: dict) -> list[Measure]:
    o, b = d["bridge"], d["baseline_direct_ur_rtde"]
    return [
        (
            "command to controller, median (vs servoJ called directly)",
            "ms",
            o["latency_ms_p50"],
            b["latency_ms_p50"],
            "time",
        ),
        (
            "command to controller, p99 (vs servoJ called directly)",
            "ms",
            o["latency_ms_p99"],
            b["latency_ms_p99"],
            "time",
        ),
        (
            "servoJ received/s (vs servoJ called directly)",
            "1/s",
            o["servoj_received_per_s"],
            b["servoj_received_per_s"],
            "rate",
        ),
    ]


def _simcheck(d: dict) -> list[Measure]:
    s = d["summary"]
    pct = lambda x: None if x is None else 100 * x  # noqa: E731
    out: list[Measure] = [
        (
            f"Filter + check of the top {s['top']}, median per pose (vs Filter alone)",
            "s",
            s["median_filter_plus_check_s"],
            s["median"]["filter_s"],
            "time",
        ),
        (
            f"first candidate succeeds, {s['poses']} poses (vs Filter's first, unchecked)",
            "%",
            pct(s["success_checked_first"]),
            pct(s["success_unchecked_first"]),
            "accuracy",
        ),
    ]
    agreement = s.get("agreement")  # verdicts against executions, where the script measures them
    if agreement and agreement.get("pairs"):
        out.append(
            (
                f"check's verdict agrees with the execution, {agreement['pairs']} pairs",
                "%",
                100 * agreement["agree"],
                None,
                "accuracy",
            )
        )
    return out


def _face_seeds(d: dict) -> list[Measure]:
    tried = f"{d['object']}@{d['face']} on {d['platform']}"
    return [
        (
            f"another face's grasps that grasp at once, {tried}",
            "%",
            100 * d["succeeded"] / d["genomes"],
            None,
            "accuracy",
        )
    ]


def _splice(d: dict) -> list[Measure]:
    return [
        (
            "first new command after the call, median (vs execute from rest)",
            "ms",
            d["splice_first_command_ms"]["median"],
            d["execute_first_command_ms"]["median"],
            "time",
        ),
        ("the call, median (vs execute from rest)", "ms", d["splice_ms"]["median"], d["execute_ms"]["median"], "time"),
        ("building a continuation, median", "ms", d["build_ms"]["median"], None, "time"),
    ]


def _self_filter(d: dict) -> list[Measure]:
    out: list[Measure] = []
    for r in d["results"]:
        s, plat = r["summary"], r["platform"]
        out += [
            (
                f"{plat} mask per 640x480 frame, median (vs detect)",
                "ms",
                s["mask_ms_median"],
                s["detect_ms_median"],
                "time",
            ),
            (f"{plat} robot pixels marked", "%", 100 * (1 - s["0mm"]["robot_missed_share"]), None, "accuracy"),
            (
                f"{plat} robot pixels marked, camera 10 mm off",
                "%",
                100 * (1 - s["10mm"]["robot_missed_share"]),
                None,
                "accuracy",
            ),
            (f"{plat} object pixels marked", "%", 100 * s["0mm"]["objects_marked_share"], None, "accuracy_lower"),
            (
                f"{plat} empty table: objects detected on the robot (vs unmarked)",
                "",
                s["empty_table_false_detections"]["marked"],
                s["empty_table_false_detections"]["unmarked"],
                "accuracy_lower",
            ),
        ]
    return out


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
        ["bench/perception.py", "--out", "{outdir}", "--track-frames", "0"],
        ["--scenes", "200"],
        ["--scenes", "10"],
        "PCA + ICP on true pixels; Open3D RANSAC + ICP",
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
        record="filter_all.json",  # filter.json is the filter's published record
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
        ["--agree", "20", "--rounds", "2", "--chunk", "10", "--cells-budget", "50", "--cells-repeats", "1"],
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
    Bench(
        "calibrate",
        "Hand-eye calibration",
        ["bench/calibrate.py", "--out", "{out}"],
        ["--setups", "10", "--views", "15"],
        ["--setups", "2", "--views", "8"],
        "OpenCV calibrateHandEye, best of Tsai/Park/Daniilidis",
        _calibrate,
        record="calibrate_all.json",  # calibrate.json is the published full-size run
    ),
    Bench(
        "camera_stream",
        "Camera stream on LCM",
        ["bench/camera_stream.py", "--out", "{out}"],
        ["--seconds", "20"],
        ["--seconds", "8"],
        "the same camera rendered in-process",
        _camera_stream,
    ),
    Bench(
        "status_gaps",
        "A sim-server's status gaps",
        ["bench/status_gaps.py", "--out", "{out}"],
        ["--seconds", "30"],
        ["--platform", "ur5_sih", "--seconds", "5"],
        "the robot side at real-time priority",
        _status_gaps,
    ),
    Bench(
        "robot_world",
        "world: robot against a sim-server",
        ["bench/robot_world.py", "--out", "{out}"],
        ["--poses", "30"],
        ["--platforms", "fr3", "--poses", "1"],
        "world: sim on the same poses",
        _robot_world,
    ),
    Bench(
        "rtde_bridge",
        "UR RTDE bridge",
        ["bench/rtde_bridge.py", "--out", "{out}"],
        ["--seconds", "10"],
        ["--seconds", "3"],
        "servoJ called directly through ur-rtde",
        _rtde_bridge,
        record="rtde_bridge_all.json",  # rtde_bridge.json is the script's own default output
    ),
    Bench(
        "splice",
        "Trajectory splice",
        ["bench/splice.py", "--out", "{out}"],
        ["--platform", "ur5_sih", "--trials", "20"],
        ["--platform", "ur5_sih", "--trials", "4"],
        "execute from rest",
        _splice,
    ),
    Bench(
        "simcheck",
        "Simulation check of candidates",
        ["bench/simcheck.py", "--out", "{out}"],
        ["--poses", "10", "--top", "3"],
        ["--poses", "2", "--top", "2"],
        "Filter alone",
        _simcheck,
    ),
    Bench(
        "face_seeds",
        "Seeds for a resting face",
        ["bench/face_seeds.py", "--out", "{out}"],
        ["--platform", "fr3", "--object", "mug", "--face", "1", "--seeds", "platforms/fr3/repertoires/mug.npz"],
        ["--platform", "fr3", "--object", "mug", "--face", "1", "--seeds", "platforms/fr3/repertoires/mug.npz"],
        "-",
        _face_seeds,
    ),
    Bench(
        "dynamic",
        "Closed-loop grasping",
        ["bench/dynamic.py", "--out", "{out}"],
        ["--runs", "30"],
        ["--platforms", "fr3", "--objects", "mug", "--speeds", "2", "--pushes", "", "--runs", "3"],
        "the open-loop pipeline on the same seeds",
        _dynamic,
    ),
    Bench(
        "presence",
        "Presence decision",
        ["bench/presence.py", "--out", "{out}"],
        ["--scenes", "120", "--held-out", "120", "--raycast", "60", "--workers", "2"],
        ["--from-records", "docs/bench/perception/presence_records.json"],
        "-",
        _presence,
    ),
    Bench(
        "monitor",
        "Live monitoring",
        ["bench/monitor.py", "--out", "{out}"],
        ["--seconds", "10", "--phases", "4"],
        ["--seconds", "2", "--phases", "2"],
        "the same tree without the monitor",
        _monitor,
    ),
    Bench(
        "self_filter",
        "Robot self-filter",
        ["bench/self_filter.py", "--out", "{out}"],
        ["--configurations", "20"],
        ["--configurations", "3"],
        "the detector on the same frame",
        _self_filter,
    ),
]

# bench/*.py files that are not benchmarks: modules a benchmark imports
NOT_BENCHMARKS = {"all.py", "qd_episode_before.py"}
