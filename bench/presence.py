"""Calibrate perception's presence decision: the logistic model (perception/presence.py) and the threshold below
which the named object is reported not in view.

Each scene gives one present-target query (the target asked for) and up to three or four absent-target ones: another
catalogue object asked for (not on the table: the target and the distractors stand where it would be), the same
camera after the target is taken away, the camera turned so that the target is out of view, and with the ray-cast
generator a board hiding the target. The project's generator puts half of its objects on a random stable face. The
model is fitted on the scenes of one seed (the project's generator's; with ``--train-raycast``, the ray-cast
generator's too; class-balanced, L2-regularised logistic regression on every region perception considered, the
region it would pick scored by the model itself); the threshold is chosen there too (the fewest lost detections
with at most ``--max-false`` of the absent queries passing, then the widest margin). It is measured on held-out
scenes: another seed of each generator. Rates come with Clopper-Pearson 95 % intervals.

    nice -n 10 python bench/presence.py --scenes 120 --held-out 120 --raycast 60 --workers 2 \\
        --records docs/bench/perception/presence_records.json
    python bench/presence.py --from-records docs/bench/perception/presence_records.json   # refit, no scenes
        (add --train-raycast 1 when the records hold ray-cast training scenes)

``--threads N`` instead times N pose estimates with torch at one thread (perception's setting,
perception/threads.py) and at torch's default (one per core), alternating on the same scenes, under the current
load.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from scipy.stats import beta

from qdgrasp.errors import PerceptionError
from qdgrasp.objects import catalogue
from qdgrasp.perception.detect import GeometricDetector
from qdgrasp.perception.locate import estimate
from qdgrasp.perception.presence import presence_score, vector
from qdgrasp.platforms import first_platform, load_platform

KINDS = ("present", "other_object", "removed", "out_of_view", "hidden")
CHUNK = 10  # scenes per job: the workers share the jobs of every split
# the model's inputs (presence.vector); not the visible share: being partly hidden (a robot link in front) is no
# evidence of absence, and the project's scenes, where the model is fitted, rarely hide their target
INPUTS = ("log_agreement", "log_fitness", "log_shape_fit", "chroma", "log10_pixels", "sin_elevation", "part_missing")


def query(detector: GeometricDetector, frame, name: str, truth: np.ndarray | None) -> dict:
    """Every region perception considered for ``name`` (its features; for a present target, the share of the region
    on the target's true pixels), or why there was none; and the CPU seconds of the estimate."""
    t = time.process_time()
    try:
        est = estimate(frame, detector.detect(frame, name), presence=False)
    except PerceptionError as exc:
        return {"considered": [], "why": str(exc)[:120], "cpu_s": time.process_time() - t}
    considered = []
    for f, segment in est.stats["considered"]:
        on = None if truth is None else float((segment.mask & truth).sum() / max(segment.pixels, 1))
        considered.append({**f, "on_target": on, "rgb": [round(float(c), 4) for c in segment.colour]})
    return {"considered": considered, "cpu_s": time.process_time() - t, "seconds": est.runtime}


def _maker(generator: str, seed: int):
    if generator == "raycast":
        from qdgrasp.skills.bench.raycast import RaycastMaker

        return RaycastMaker(seed=seed)
    from qdgrasp.skills.bench.scenes import SceneMaker

    p = load_platform(first_platform("has a camera", lambda p: bool(p.config.cameras)))
    return SceneMaker(p, next(iter(p.config.cameras)), seed=seed, stances="any")


def job(generator: str, seed: int, chunk: int, deadline: float) -> list[dict]:
    """The queries of scenes ``chunk * CHUNK ...`` of ``generator`` (its scenes drawn from seed ``seed`` and chunk)."""
    from qdgrasp.perception.threads import torch  # noqa: F401  (one thread per process)

    maker = _maker(generator, seed * 1000 + chunk)
    detector, rng, out = GeometricDetector(), np.random.default_rng(seed * 1000 + chunk), []
    kinds = KINDS if generator == "raycast" else KINDS[:4]
    try:
        for i in range(chunk * CHUNK, (chunk + 1) * CHUNK):
            if time.time() > deadline:
                break
            s = maker.make(i)
            other = str(rng.choice([o for o in catalogue() if o not in {s.target, *s.distractors}]))
            truth = s.frame.segmentation == s.target_body
            frames = {"present": (s.frame, s.target, truth), "other_object": (s.frame, other, None)}
            for kind in [k for k in kinds[3:]] + ["removed"]:  # "removed" last: it takes the target away
                frames[kind] = (maker.absent(s, kind), s.target, None)
            for kind in kinds:
                frame, name, t = frames[kind]
                if frame is not None:
                    rec = {"generator": generator, "seed": seed, "chunk": chunk, "scene": i, "kind": kind}
                    rec.update(object=name, mount=s.mount, **query(detector, frame, name, t))
                    out.append(rec)
    finally:
        maker.close()
    return out


def collect(splits: dict[str, tuple[str, int, int]], workers: int, budget: float, save) -> dict[str, list[dict]]:
    """Records per split ({split: (generator, seed, scenes)}), the jobs of all splits interleaved over ``workers``
    processes; ``save(records)`` after each job (a run cut short keeps what it made)."""
    deadline = time.time() + budget
    jobs = [(name, c) for name, (_, _, n) in splits.items() for c in range(int(np.ceil(n / CHUNK)))]
    jobs.sort(key=lambda j: j[1])  # the first chunks of every split first
    out = {name: [] for name in splits}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = {pool.submit(job, splits[n][0], splits[n][1], c, deadline): n for n, c in jobs}
        for fut in as_completed(futures):
            out[futures[fut]] += fut.result()
            save(out)
    return out


def picked(rec: dict, model: dict) -> float:
    """The presence score of the query: that of the region the model would pick (0 where there was none)."""
    return max((presence_score(f, model) for f in rec["considered"]), default=0.0)


def fit_logistic(recs: list[dict], inputs=INPUTS, l2: float = 1e-2, iterations: int = 50) -> dict:
    """Class-balanced L2 logistic regression (Newton's method) on every region considered: a present query's
    regions on the target (>= half of the region on its true pixels) against every absent query's regions."""
    X, y = [], []
    for r in recs:
        for f in r["considered"]:
            if r["kind"] == "present" and not (f["on_target"] or 0) >= 0.5:
                continue  # a distractor's region in a present scene: neither label is sure
            x = vector(f)
            X.append([x[k] for k in inputs])
            y.append(r["kind"] == "present")
    X, y = np.asarray(X), np.asarray(y, float)
    mu, sd = X.mean(axis=0), X.std(axis=0) + 1e-9
    Z = np.hstack([(X - mu) / sd, np.ones((len(X), 1))])
    w = np.where(y > 0, 0.5 / max(y.sum(), 1), 0.5 / max((1 - y).sum(), 1)) * len(y)
    theta = np.zeros(Z.shape[1])
    reg = l2 * np.r_[np.ones(len(inputs)), 0.0] * len(y)
    for _ in range(iterations):
        p = 1 / (1 + np.exp(-np.clip(Z @ theta, -50, 50)))
        grad = Z.T @ (w * (p - y)) + reg * theta
        H = (Z * (w * p * (1 - p))[:, None]).T @ Z + np.diag(reg + 1e-9)
        step = np.linalg.solve(H, grad)
        theta -= step
        if np.abs(step).max() < 1e-8:
            break
    coef = theta[:-1] / sd
    return {"weights": {k: float(c) for k, c in zip(inputs, coef, strict=True)}, "bias": float(theta[-1] - coef @ mu)}


def choose_threshold(recs: list[dict], model: dict, max_false: float = 0.01) -> float:
    """The threshold that loses the fewest present targets while at most ``max_false`` of the absent queries pass
    (then the widest gap): a false detection sends the arm to another object, a lost one only fails the task
    ``not_found``. Where no threshold keeps false detections that low, the one with the fewest."""
    present = np.array([picked(r, model) for r in recs if r["kind"] == "present"])
    absent = np.array([picked(r, model) for r in recs if r["kind"] != "present"])
    best = None
    for lo, hi in itertools.pairwise(np.unique(np.concatenate([present, absent, [0.0, 1.0]]))):
        t = 0.5 * (lo + hi)
        false, lost = (absent >= t).mean(), (present < t).mean()
        key = (max(false - max_false, 0.0), lost, -(hi - lo))
        if best is None or key < best[0]:
            best = (key, float(t))
    return best[1]


def interval(k: int, n: int) -> list[float]:
    """Clopper-Pearson 95 % interval of a rate k / n."""
    if n == 0:
        return [0.0, 1.0]
    lo = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    return [round(lo, 4), round(hi, 4)]


def rates(recs: list[dict], model: dict, t: float) -> dict:
    present = [r for r in recs if r["kind"] == "present"]
    absent = [r for r in recs if r["kind"] != "present"]
    false = [r for r in absent if picked(r, model) >= t]
    lost = [r for r in present if picked(r, model) < t]
    by_kind = {
        k: {"false": sum(r["kind"] == k for r in false), "of": sum(r["kind"] == k for r in absent)} for k in KINDS
    }
    cpu = [r["cpu_s"] for r in recs if r["kind"] == "present" and r["considered"]]
    return {
        "scenes": len({(r["generator"], r["chunk"], r["scene"]) for r in recs}),
        "false_detections": len(false),
        "absent_queries": len(absent),
        "false_rate": round(len(false) / max(len(absent), 1), 4),
        "false_rate_95": interval(len(false), len(absent)),
        "lost_detections": len(lost),
        "present_queries": len(present),
        "lost_rate": round(len(lost) / max(len(present), 1), 4),
        "lost_rate_95": interval(len(lost), len(present)),
        "absent_by_kind": {k: v for k, v in by_kind.items() if v["of"]},
        "false": [f"{r['generator']} {r['kind']}: {r['object']} ({r['mount']})" for r in false],
        "lost": [f"{r['generator']} {r['object']} ({r['mount']}) {r.get('why', '')}" for r in lost],
        "present_cpu_median_s": round(float(np.median(cpu)), 3) if cpu else None,
    }


def threads_bench(n: int, seed: int) -> dict:
    """Seconds per estimate with 1 thread and with torch's default, paired on the same frames."""
    from qdgrasp.perception.threads import torch

    default = os.cpu_count() or 1
    maker = _maker("pybullet", seed)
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
    ap.add_argument("--scenes", type=int, default=120, help="training scenes (the project's generator)")
    ap.add_argument("--held-out", type=int, default=120, help="held-out scenes of the project's generator")
    ap.add_argument("--raycast", type=int, default=60, help="held-out scenes of the ray-cast generator (0: none)")
    ap.add_argument("--train-raycast", type=int, default=0, help="training scenes of the ray-cast generator too")
    ap.add_argument("--train-seed", type=int, default=202)
    ap.add_argument("--test-seed", type=int, default=101)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-false", type=float, default=0.01, help="share of absent queries the threshold may pass")
    ap.add_argument("--budget", type=float, default=3600.0, help="seconds for making and querying the scenes")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "perception" / "presence.json")
    ap.add_argument("--records", type=Path, help="also write every query's features here (JSON)")
    ap.add_argument("--from-records", type=Path, help="fit and measure on the features saved by --records")
    ap.add_argument("--threads", type=int, default=0, help="time this many estimates at 1 vs default threads")
    ap.add_argument("--inputs", default=",".join(INPUTS), help="the model's inputs (presence.vector's keys)")
    args = ap.parse_args()
    if args.threads:
        print(json.dumps(threads_bench(args.threads, args.test_seed), indent=2))
        return
    start = time.monotonic()
    if args.from_records:
        recs = json.loads(args.from_records.read_text())
    else:
        splits = {
            "train": ("pybullet", args.train_seed, args.scenes),
            "held_out": ("pybullet", args.test_seed, args.held_out),
        }
        if args.raycast:
            splits["held_out_raycast"] = ("raycast", args.test_seed, args.raycast)
        if args.train_raycast:
            splits["train_raycast"] = ("raycast", args.train_seed, args.train_raycast)
        save = (lambda r: args.records.write_text(json.dumps(r))) if args.records else (lambda r: None)
        recs = collect(splits, args.workers, args.budget, save)
    train = [r for k, v in recs.items() if k.startswith("train") and (k == "train" or args.train_raycast) for r in v]
    model = fit_logistic(train, tuple(args.inputs.split(",")))
    t = choose_threshold(train, model, args.max_false)
    held = [r for k, v in recs.items() if k.startswith("held_out") for r in v]
    result = {
        **model,
        "threshold": round(t, 4),
        "score": "1 / (1 + exp(-(bias + weights . vector(features)))) of the region it picks (perception/presence.py)",
        "command": "nice -n 10 python bench/presence.py"
        + (
            f" --from-records {args.from_records}"
            if args.from_records
            else f" --scenes {args.scenes} --held-out {args.held_out} --raycast {args.raycast} --workers {args.workers}"
        )
        + (f" --train-raycast {args.train_raycast}" if args.train_raycast else "")
        + f" --train-seed {args.train_seed} --test-seed {args.test_seed} --max-false {args.max_false}",
        **{k: rates(v, model, t) for k, v in recs.items()},
        "held_out_all": rates(held, model, t),
        "seconds": round(time.monotonic() - start, 1),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
