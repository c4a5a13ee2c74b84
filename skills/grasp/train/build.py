"""From a trained archive to a shipped repertoire: every successful elite replayed once more in a fresh
simulation at ``O_sim`` from its recorded TCP poses (what deployment will execute), kept only if it succeeds again.
``verify_repertoire`` runs the same check on a repertoire file later (after a change to the simulation or the
platform's model, say).
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import date

import numpy as np

from qdgrasp.skills.grasp.repertoire import Repertoire, Trajectory
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.robustness import score_repertoire
from qdgrasp.skills.grasp.train.search import TrainResult


def build_repertoire(
    result: TrainResult, robustness_trials: int = 0, progress: Callable[[str], None] | None = None, workers: int = 0
) -> tuple[Repertoire, dict]:
    """The verified repertoire of a training run; with ``robustness_trials``, scored (``score_repertoire``, in
    ``workers`` processes)."""
    cfg = result.config
    fresh = Evaluator(cfg.platform, cfg.object, **cfg.scene)
    o_sim = {"object_xy": list(fresh.o_sim_xy), "object_yaw": fresh.o_sim_yaw}
    kept, dropped = [], 0
    elites = result.archive.successes()
    try:
        for i, e in enumerate(elites):
            ev = e.payload
            again = fresh.replay(ev.tcp_poses, ev.closing_index, ev.synergy)
            if not again.success:
                dropped += 1
                continue
            kept.append(
                Trajectory(
                    ev.tcp_poses, ev.synergy, ev.closing_index, e.quality, True, e.descriptor, float("nan"), e.genome
                )
            )
            if progress:
                progress(
                    f"verifying {cfg.platform}/{cfg.object}: {i + 1}/{len(elites)} replayed, "
                    f"{len(kept)} kept, {dropped} dropped"
                )
    finally:
        fresh.close()
    meta = {
        "algorithm": cfg.algorithm,
        "budget": cfg.budget,
        "evaluations": result.evaluations,
        "seed": cfg.seed,
        "cell_size": cfg.cell_size,
        "stance": "face" if cfg.face is not None else cfg.stance,
        "face": fresh.face,
        **o_sim,
        "init": cfg.init,
        "seed_from": cfg.seed_from,
        "encoding": cfg.encoding,
        "archive_shape": list(result.archive.shape),
        "archive_lower": result.archive.lower.tolist(),
        "archive_upper": result.archive.upper.tolist(),
        "created": str(date.today()),
        "verified_replays": len(elites),
        "dropped_on_replay": dropped,
        "robustness_trials": 0,
        "history": [list(map(float, h)) for h in result.history],
    }
    rep = Repertoire(cfg.platform, cfg.object, result.T_W_Osim, kept, meta)
    if robustness_trials:
        rep = score_repertoire(rep, robustness_trials, workers, cfg.seed + 1, progress=progress)
    return rep, {"kept": len(kept), "dropped": dropped}


def verify_repertoire(rep: Repertoire, progress: Callable[[str], None] | None = None) -> tuple[Repertoire, list[int]]:
    """Replay every trajectory of ``rep`` in a fresh simulation at ``O_sim``; the repertoire of those that succeed,
    and the indices of those that failed."""
    fresh = Evaluator.at_repertoire(rep)
    failed: list[int] = []
    try:
        if not np.allclose(fresh.T_W_Osim, rep.T_W_Osim, atol=1e-6):
            raise ValueError(
                f"{rep.platform}/{rep.object}: the simulation rests the object at another pose than the repertoire's "
                "T_W_Osim (was the object model changed?): retrain instead"
            )
        for i, t in enumerate(rep.trajectories):
            if not fresh.replay(t.tcp_poses, t.closing_index, t.synergy).success:
                failed.append(i)
            if progress:
                progress(f"verifying {rep.platform}/{rep.object}: {i + 1}/{len(rep)} replayed, {len(failed)} failed")
    finally:
        fresh.close()
    kept = sorted(set(range(len(rep))) - set(failed))
    return rep.subset(kept, reverified=str(date.today()), dropped_on_reverify=len(failed)), failed
