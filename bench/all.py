"""Every benchmark, one command: each run idle and beside the standard background load, its result recorded with the
machine, and docs/benchmarks.md's generated tables rewritten from those records.

    python bench/all.py                 # the documented sizes (hours on 2 cores)
    python bench/all.py --quick         # small sizes (~10 min on 2 cores, idle and loaded)
    python bench/all.py --only ik,plan --loads idle
    python bench/all.py --docs-only     # rewrite the tables from docs/bench/*.json, run nothing

Each benchmark runs as its own process (``bench/<name>.py ... --out FILE``, the baseline inside it), twice: "idle"
(nothing added: on a shared machine, whatever else runs; the load average is recorded before and after) and
"loaded" (two busy processes started and stopped here, bench/_load.py). The record, docs/bench/<name>.json (or the
``record`` its entry names where that file is the script's own), holds per load: the command, size, date, git
commit, machine and CPU model, load average before and after, the thread policy (qdgrasp/threads.py), wall time,
exit status and the script's own result. Loads not re-run keep their previous record. docs/benchmarks.md is edited
only between ``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->`` markers (and the ``index`` block): prose around
them stays; a block not in the file yet is added at its end.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _load import BUSY, busy, git_commit, loadavg, machine, now
from _registry import BENCHES, Bench, read_result

from qdgrasp import threads

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "benchmarks.md"
GOAL_SLOWDOWN = 2.0  # loaded against idle, for every timing
LOADS = ("idle", "loaded")


def shown(argv: list[str]) -> str:
    """A command as a user types it."""
    return shlex.join(["python", *argv]).replace("python -m qdgrasp.skills.cli", "qdgrasp")


def without(argv: list[str], marker: str) -> list[str]:
    """``argv`` less the arguments containing ``marker`` (the run's own output paths) and the flags naming them."""
    out: list[str] = []
    for a in argv:
        if marker in a:
            if out and out[-1].startswith("--"):
                out.pop()
            continue
        out.append(a)
    return out


def thread_policy() -> dict:
    """What the benchmark processes start with: the policy's counts and the environment they inherit."""
    return {
        "cores": threads.cores(),
        "numba_threads": threads.numba_threads(),
        "torch_threads": threads.torch_threads(),
        **{k: os.environ.get(k) for k in (*threads.PASSIVE_WAITS, threads.NUMBA_ENV, threads.TORCH_ENV)},
    }


def run_one(b: Bench, size: str, load: str, logs: Path, timeout: float) -> dict:
    """Run one benchmark once; its record (the result read back, or the error and the log's tail)."""
    work = Path(tempfile.mkdtemp(prefix=f"{b.name}-{load}-", dir=logs))
    out = work / "result" if b.result_file else work / "result.json"
    args = [a.replace("{out}", str(out)).replace("{outdir}", str(out)) for a in b.command]
    argv = [sys.executable, *args, *(b.full if size == "full" else b.quick)]
    log = logs / f"{b.name}-{load}.log"
    rec = {
        "command": shown(without(argv[1:], str(work))),
        "size": size,
        "load": load,
        "background": f"{BUSY} busy processes" if load == "loaded" else "none added",
        "date": now(),
        "commit": git_commit(ROOT),
        "machine": machine(),
        "threads": thread_policy(),
        "loadavg_before": loadavg(),
    }
    print(f"[{now()}] {b.name} ({size}, {load}): {' '.join(argv[1:])}", flush=True)
    t0 = time.monotonic()
    ran = work / "threads.json"  # what the benchmark's own pools ran with, written as it exits (qdgrasp/threads.py)
    env = {**os.environ, threads.REPORT_ENV: str(ran)}
    with busy(BUSY if load == "loaded" else 0), log.open("w") as f:
        rc = run_bounded(argv, env, f, timeout)
        rec["loadavg_after"] = loadavg()
    rec["wall_s"] = round(time.monotonic() - t0, 1)
    rec["returncode"] = rc
    rec["threads_ran"] = json.loads(ran.read_text()) if ran.exists() else None  # None: it never loaded the policy
    path = out / b.result_file if b.result_file else out
    if path.exists():  # after a timeout too: scripts that write as they go keep what they measured
        rec["result"] = read_result(out, b.result_file)
        measures(b, rec)
    if rc != 0:
        tail = [line for line in log.read_text(errors="replace").splitlines() if line.strip()][-5:]
        rec["error"] = f"exit {rc}" + (" (partial result)" if "result" in rec else "") + ": " + " | ".join(tail)
    print(
        f"  {rec['wall_s']} s, load {rec['loadavg_before'][0]} -> {rec['loadavg_after'][0]}, {rec.get('error', 'ok')}",
        flush=True,
    )
    return rec


def run_bounded(argv: list[str], env: dict, log, timeout: float) -> int | str:
    """Run a benchmark in its own process group; past ``timeout`` the whole group is stopped (its pool workers
    and servers too, not only the script). Its exit status, or "timeout"."""
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout"
    finally:  # also after a normal exit: a script may leave children behind in its group
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def measures(b: Bench, rec: dict) -> list:
    """The record's measures, read from its stored result (again at every rewrite: the reading may have changed)."""
    rec.pop("measures", None)
    if "result" in rec:
        try:
            rec["measures"] = [list(m) for m in b.measures(rec["result"])]
            if rec.get("error", "").startswith("result not understood"):
                del rec["error"]
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            rec["error"] = f"result not understood: {type(exc).__name__}: {exc}"
    return rec.get("measures", [])


# -- tables ------------------------------------------------------------------------------------------------------
def _num(x: float | None) -> str:
    if x is None:
        return "-"
    a = abs(x)
    return f"{x:,.0f}" if a >= 100 else f"{x:.1f}" if a >= 10 else f"{x:.2f}" if a >= 0.1 else f"{x:.3f}"


def slowdown(kind: str, idle: float | None, loaded: float | None) -> float | None:
    """How many times worse under load (> 1: worse), for timings and rates; None for accuracies."""
    if idle is None or loaded is None or kind.startswith("accuracy") or idle <= 0 or loaded <= 0:
        return None
    return loaded / idle if kind == "time" else idle / loaded


def _ratio(x: float | None, flag: bool = True) -> str:
    if x is None:
        return "-"
    return f"**{x:.2f}x**" if flag and x > GOAL_SLOWDOWN else f"{x:.2f}x"


def _vs(kind: str, ours: float | None, base: float | None) -> str:
    """Ours against the baseline, as "N x faster" for timings and rates, the difference for accuracies."""
    if ours is None or base is None:
        return "-"
    if kind.startswith("accuracy"):
        return f"{ours - base:+.1f}"
    if ours <= 0 or base <= 0:
        return "-"
    r = base / ours if kind == "time" else ours / base
    return f"{r:.1f}x faster" if r >= 1 else f"{1 / r:.1f}x slower"


def comparable(runs: dict) -> dict:
    """The records (by load) at the newest record's size: idle and loaded stand side by side only at one size, so a
    full run supersedes the other load's older quick record (and the other way round)."""
    if not runs:
        return runs
    size = max(runs.values(), key=lambda r: r["date"])["size"]
    return {load: r for load, r in runs.items() if r["size"] == size}


def rows(doc: dict) -> list[dict]:
    """The measures of both loads side by side."""
    runs = doc.get("runs", {})
    by: dict[str, dict] = {}
    for load in LOADS:
        for name, unit, ours, base, kind in runs.get(load, {}).get("measures", []):
            r = by.setdefault(name, {"measure": name, "unit": unit, "kind": kind})
            r[load], r[f"{load}_base"] = ours, base
    return list(by.values())


def _commit(c: str | None) -> str:
    return "?" if not c else c[:10] + (" (with uncommitted changes)" if c.endswith("-dirty") else "")


def _run_line(rec: dict) -> str:
    m = rec["machine"]
    t = rec["threads"]
    ran = rec.get("threads_ran")
    if ran is None:
        pools = f"policy numba {t['numba_threads']}, torch {t['torch_threads']}"
        pools += " (not loaded by it)" if "threads_ran" in rec else ""
    else:
        pools = f"numba {ran.get('numba_threads', 'not loaded')}, torch {ran.get('torch_threads', 'not loaded')}"
    return (
        f"{rec['load']}: {rec['date']}, commit {_commit(rec.get('commit'))}, {m['cpu_model']}, {m['cpus']} CPUs "
        f"({m['affinity']} usable), nice {m['nice']}, background {rec['background']}, load average "
        f"{rec['loadavg_before'][0]} -> {rec['loadavg_after'][0]}, {rec['wall_s']} s; threads: {pools}, "
        f"OMP_WAIT_POLICY {t['OMP_WAIT_POLICY']}" + (f"; **failed**: {rec['error']}" if rec.get("error") else "")
    )


def block(b: Bench, doc: dict | None) -> str:
    full = shown([*without(b.command, "{out"), *b.full])
    if not doc or not doc.get("runs"):
        return f"{b.title}: not run yet. `{full}`, or `python bench/all.py --only {b.name}`."
    runs = doc["runs"]
    some = next(iter(runs.values()))
    lines = [f"{b.title} — `{some['command']}` ({some['size']} size; documented size: `{full}`)", ""]
    lines += [f"- {_run_line(runs[k])}" for k in LOADS if k in runs]
    lines += [
        "",
        f"| measure | unit | ours idle | ours loaded | loaded/idle | baseline ({b.baseline}) idle | baseline loaded "
        "| loaded/idle | ours vs baseline, idle |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows(doc):
        k = r["kind"]
        lines.append(
            f"| {r['measure']} | {r['unit']} | {_num(r.get('idle'))} | {_num(r.get('loaded'))} | "
            f"{_ratio(slowdown(k, r.get('idle'), r.get('loaded')))} | {_num(r.get('idle_base'))} | "
            f"{_num(r.get('loaded_base'))} | {_ratio(slowdown(k, r.get('idle_base'), r.get('loaded_base')))} | "
            f"{_vs(k, r.get('idle'), r.get('idle_base'))} |"
        )
    return "\n".join(lines)


def index(docs: dict[str, dict | None]) -> str:
    lines = [
        f"Every benchmark, its first measure and its worst slowdown under the standard load ({BUSY} busy processes; "
        f"goal <= {GOAL_SLOWDOWN:g}x for every timing). Written by `python bench/all.py`; the tables below it give "
        "every measure.",
        "",
        "| benchmark | size | measure | ours idle | ours loaded | loaded/idle | baseline | baseline idle | "
        "baseline loaded | ours vs baseline, idle | worst loaded/idle (ours, all timings) | load average idle / "
        "loaded |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in BENCHES:
        doc = docs.get(b.name)
        rs = rows(doc) if doc else []
        if not rs:
            lines.append(f"| {b.title} | - | not run | | | | {b.baseline} | | | | | |")
            continue
        r = rs[0]
        k = r["kind"]
        worst = [s for x in rs if (s := slowdown(x["kind"], x.get("idle"), x.get("loaded"))) is not None]
        runs = doc["runs"]
        la = " / ".join(
            f"{runs[x]['loadavg_before'][0]}-{runs[x]['loadavg_after'][0]}" if x in runs else "-" for x in LOADS
        )
        size = next(iter(runs.values()))["size"]
        lines.append(
            f"| {b.title} | {size} | {r['measure']} ({r['unit']}) | {_num(r.get('idle'))} | {_num(r.get('loaded'))} | "
            f"{_ratio(slowdown(k, r.get('idle'), r.get('loaded')))} | {b.baseline} | {_num(r.get('idle_base'))} | "
            f"{_num(r.get('loaded_base'))} | {_vs(k, r.get('idle'), r.get('idle_base'))} | "
            f"{_ratio(max(worst) if worst else None)} | {la} |"
        )
    return "\n".join(lines)


def replace_block(text: str, name: str, body: str) -> str:
    start, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    new = f"{start}\n{body}\n{end}"
    i = text.find(start)
    if i < 0:
        return text.rstrip("\n") + f"\n\n{new}\n"
    j = text.find(end, i)
    if j < 0:
        raise ValueError(f"{DOC}: '{start}' has no closing '{end}'")
    return text[:i] + new + text[j + len(end) :]


def write_docs(out_dir: Path, doc_path: Path) -> None:
    docs = {b.name: _read(out_dir / b.record_file) for b in BENCHES}
    for doc in docs.values():
        if doc and doc.get("runs"):
            doc["runs"] = comparable(doc["runs"])
    for b in BENCHES:
        for rec in (docs[b.name] or {}).get("runs", {}).values():
            measures(b, rec)
    text = doc_path.read_text()
    text = replace_block(text, "index", index(docs))
    for b in BENCHES:
        text = replace_block(text, b.name, block(b, docs[b.name]))
    doc_path.write_text(text)
    print(f"rewrote the generated tables of {doc_path}")


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (~10 min on 2 cores)")
    ap.add_argument(
        "--only", help=f"comma-separated subset, run in that order, of: {','.join(b.name for b in BENCHES)}"
    )
    ap.add_argument("--loads", default=",".join(LOADS), help="idle, loaded or both")
    ap.add_argument("--out-dir", type=Path, default=ROOT / "docs" / "bench", help="where the records go")
    ap.add_argument("--doc", type=Path, default=DOC, help="the markdown whose generated tables are rewritten")
    ap.add_argument("--timeout", type=float, help="seconds per benchmark run (default: 900 quick, 4 h full)")
    ap.add_argument("--docs-only", action="store_true", help="only rewrite the tables from the records")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # stopped: the background load and the run end too
    names = [b.name for b in BENCHES]
    only = args.only.split(",") if args.only else names
    unknown = sorted(set(only) - set(names))
    if unknown:
        ap.error(f"--only: unknown benchmark(s) {unknown}; known: {names}")
    loads = [x for x in args.loads.split(",") if x]
    if not set(loads) <= set(LOADS):
        ap.error(f"--loads: expected a subset of {LOADS}, got {loads}")
    if not args.docs_only:
        size = "quick" if args.quick else "full"
        timeout = args.timeout or (900 if args.quick else 4 * 3600)
        logs = ROOT / "runs" / "bench" / f"all-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-{os.getpid()}"
        logs.mkdir(parents=True, exist_ok=True)
        print(f"logs in {logs}", flush=True)
        args.out_dir.mkdir(parents=True, exist_ok=True)
        by_name = {b.name: b for b in BENCHES}
        for b in (by_name[n] for n in dict.fromkeys(only)):  # in the order --only names them
            path = args.out_dir / b.record_file
            doc = _read(path) or {}
            doc = {"name": b.name, "title": b.title, "baseline": b.baseline, "runs": doc.get("runs", {})}
            for load in loads:
                doc["runs"] = comparable({**doc["runs"], load: run_one(b, size, load, logs, timeout)})
                path.write_text(json.dumps(doc, indent=1) + "\n")  # after each run: an interruption keeps the rest
    write_docs(args.out_dir, args.doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
