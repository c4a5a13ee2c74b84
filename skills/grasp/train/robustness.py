"""Robustness scores: each repertoire trajectory replayed under domain randomisation, scored by its success rate.

A trial moves the object to a nearby pose (up to ``shift_m`` in x, y and ``shift_deg`` in yaw) and adapts the
trajectory to it (eq. 3), so the arm reaches the same grasp with another configuration: the effect the kinematic
filter cannot see. It then adds the perception error the trajectory is not adapted to (the object moved by up to
``noise_m`` in x, y and ``noise_deg`` in yaw), and scales the object's friction (+-30 %) and mass (+-20 %).
Uniform draws, the object settling on the table before the grasp. Trials are seeded by (seed, trajectory index),
so a score does not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from datetime import date

import numpy as np
import pybullet as pb

from qdgrasp.errors import ConfigError
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.train.evaluate import Evaluator, scene_of


@dataclass(frozen=True)
class Randomisation:
    shift_m: float = 0.05  # nearby pose the trajectory is adapted to
    shift_deg: float = 15.0
    noise_m: float = 0.01  # pose error the trajectory is not adapted to
    noise_deg: float = 5.0
    friction: float = 0.3  # relative
    mass: float = 0.2  # relative
    attempts: int = 5  # nearby poses drawn before falling back to the training pose when the arm cannot reach


def _yaw_shift(dx: float, dy: float, yaw: float, about: np.ndarray) -> np.ndarray:
    """World transform: a rotation by ``yaw`` about the vertical through ``about``, then a shift (dx, dy)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = about - T[:3, :3] @ about + [dx, dy, 0.0]
    return T


def score_trajectory(ev: Evaluator, t, trials: int, rng: np.random.Generator, rnd: Randomisation) -> int:
    """Successes of ``trials`` randomised replays of trajectory ``t`` in ``ev``'s world."""
    w, body = ev.world, ev.world.object_body(ev.obj.name)
    dyn = pb.getDynamicsInfo(body, -1, physicsClientId=w.client)
    mass0, friction0 = dyn[0], dyn[1]
    centre = ev.T_W_Osim[:3, 3]
    wins = 0
    try:
        for _ in range(trials):
            pb.changeDynamics(
                body,
                -1,
                mass=mass0 * rng.uniform(1 - rnd.mass, 1 + rnd.mass),
                lateralFriction=friction0 * rng.uniform(1 - rnd.friction, 1 + rnd.friction),
                physicsClientId=w.client,
            )
            noise = rng.uniform(-1, 1, 3) * [rnd.noise_m, rnd.noise_m, np.radians(rnd.noise_deg)]
            out = None
            for attempt in range(rnd.attempts + 1):
                if attempt < rnd.attempts:
                    d = rng.uniform(-1, 1, 3) * [rnd.shift_m, rnd.shift_m, np.radians(rnd.shift_deg)]
                else:
                    d = np.zeros(3)  # nothing nearby is reachable: the training pose, noise only
                T_new = _yaw_shift(*d, centre) @ ev.T_W_Osim
                T_true = _yaw_shift(*noise, T_new[:3, 3]) @ T_new
                tcp = adapt(t.tcp_poses, ev.T_W_Osim, T_new)
                offset = np.linalg.inv(ev.T_W_Osim) @ T_true
                out = ev.replay(tcp, t.closing_index, t.synergy, object_offset=offset)
                if out.reason != "unreachable":
                    break
            wins += bool(out.success)
    finally:
        pb.changeDynamics(body, -1, mass=mass0, lateralFriction=friction0, physicsClientId=w.client)
    return wins


_ev: Evaluator | None = None


def _init(platform: str, obj: str, scene: dict) -> None:
    from qdgrasp.skills.grasp.train.workers import worker_setup

    global _ev
    worker_setup()
    _ev = Evaluator(platform, obj, **scene)


def _score(job) -> tuple[int, int]:
    i, t, trials, seed, rnd = job
    return i, score_trajectory(_ev, t, trials, np.random.default_rng([seed, i]), rnd)


def score_repertoire(
    rep: Repertoire,
    trials: int = 10,
    workers: int = 2,
    seed: int = 0,
    rnd: Randomisation | None = None,
    progress: Callable[[str], None] | None = None,
) -> Repertoire:
    """``rep`` with every trajectory's robustness = its success rate over ``trials`` randomised replays (in
    ``workers`` processes at low priority; 0: in this one). The trial count and the randomisation go to the
    header; ``Repertoire.robustness_interval`` gives each score's interval."""
    if trials < 1:
        raise ConfigError(f"robustness trials must be >= 1; found {trials}")
    rnd = rnd or Randomisation()
    scene = scene_of(rep)
    jobs = [(i, t, trials, seed, rnd) for i, t in enumerate(rep.trajectories)]
    wins = [0] * len(jobs)
    if workers <= 0:
        _init(rep.platform, rep.object, scene)
        results = map(_score, jobs)
        pool = None
    else:
        pool = mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(rep.platform, rep.object, scene))
        results = pool.imap_unordered(_score, jobs)
    try:
        for done, (i, k) in enumerate(results, 1):
            wins[i] = k
            if progress:
                progress(f"scoring {rep.platform}/{rep.object}: {done}/{len(jobs)} trajectories x {trials} trials")
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    scored = [replace(t, robustness=w / trials) for t, w in zip(rep.trajectories, wins, strict=True)]
    meta = {
        **rep.meta,
        "robustness_trials": trials,
        "robustness_seed": seed,
        "robustness_randomisation": asdict(rnd),
        "robustness_scored": str(date.today()),
    }
    return Repertoire(rep.platform, rep.object, rep.T_W_Osim, scored, meta)
