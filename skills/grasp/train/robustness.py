"""Robustness scores: each repertoire trajectory replayed under domain randomisation, scored by its success rate.

A trial moves the object to another pose in the arm's reach (up to ``shift_m`` in x, y and ``shift_deg`` in yaw
around the training pose), adapts the trajectory to it (eq. 3) and executes the feasibility filter's joint path
there, as a mission does: the arm reaches the same grasp with another configuration, the effect the kinematic
filter cannot see (a grasp that holds at the training pose can slip 20 cm away from it). It then adds the
perception error the trajectory is not adapted to (the object moved by up to ``noise_m`` in x, y and ``noise_deg``
in yaw), and scales the object's friction (+-30 %) and mass (+-20 %). Uniform draws, the object settling on the
table before the grasp; a pose where the filter finds no path is drawn again (``attempts`` times, then the training
pose). Trials are seeded by (seed, trajectory index), so a score does not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from datetime import date

import numpy as np
import pybullet as pb

from qdgrasp.errors import ConfigError
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import collision_scene
from qdgrasp.skills.grasp.select import wilson
from qdgrasp.skills.grasp.train.evaluate import Evaluator, scene_of


@dataclass(frozen=True)
class Randomisation:
    shift_m: float = 0.35  # pose the trajectory is adapted to: the reach in front of the arm around the training pose
    shift_deg: float = 15.0
    noise_m: float = 0.01  # pose error the trajectory is not adapted to
    noise_deg: float = 5.0
    friction: float = 0.3  # relative
    mass: float = 0.2  # relative
    attempts: int = 8  # poses drawn before falling back to the training pose when the filter finds no path


def _yaw_shift(dx: float, dy: float, yaw: float, about: np.ndarray) -> np.ndarray:
    """World transform: a rotation by ``yaw`` about the vertical through ``about``, then a shift (dx, dy)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = about - T[:3, :3] @ about + [dx, dy, 0.0]
    return T


def score_trajectory(
    ev: Evaluator, filt: FeasibilityFilter, t, trials: int, rng: np.random.Generator, rnd: Randomisation
) -> int:
    """Successes of ``trials`` randomised executions of trajectory ``t`` in ``ev``'s world, each along the path
    ``filt`` (robot and table) finds at its drawn pose."""
    w, body = ev.world, ev.world.object_body(ev.obj.name)
    dyn = pb.getDynamicsInfo(body, -1, physicsClientId=w.client)
    mass0, friction0 = dyn[0], dyn[1]
    centre = ev.T_W_Osim[:3, 3]
    scale = np.array([rnd.shift_m, rnd.shift_m, np.radians(rnd.shift_deg)])
    draws = [  # per trial: mass, friction, noise, then the poses to try (the training pose last)
        (
            rng.uniform(1 - rnd.mass, 1 + rnd.mass),
            rng.uniform(1 - rnd.friction, 1 + rnd.friction),
            rng.uniform(-1, 1, 3) * [rnd.noise_m, rnd.noise_m, np.radians(rnd.noise_deg)],
            [_yaw_shift(*(rng.uniform(-1, 1, 3) * scale), centre) @ ev.T_W_Osim for _ in range(rnd.attempts)]
            + [ev.T_W_Osim],
        )
        for _ in range(trials)
    ]
    poses = [T for *_, tries in draws for T in tries]
    tcp = [adapt(t.tcp_poses, ev.T_W_Osim, T) for T in poses]
    verdicts = filt.filter_batch(tcp, [t.closing_index] * len(tcp), [t.synergy] * len(tcp))
    per_trial = rnd.attempts + 1
    wins = 0
    try:
        for i, (mass, friction, noise, tries) in enumerate(draws):
            mine = verdicts[i * per_trial : (i + 1) * per_trial]
            found = [(T, v) for T, v in zip(tries, mine, strict=True) if v.feasible]
            if not found:
                continue  # not even the training pose: a failure
            T_new, v = found[0]
            pb.changeDynamics(
                body, -1, mass=mass0 * mass, lateralFriction=friction0 * friction, physicsClientId=w.client
            )
            offset = np.linalg.inv(ev.T_W_Osim) @ _yaw_shift(*noise, T_new[:3, 3]) @ T_new
            wins += bool(ev.execute(v.q, v.closing, t.synergy, object_offset=offset).success)
    finally:
        pb.changeDynamics(body, -1, mass=mass0, lateralFriction=friction0, physicsClientId=w.client)
    return wins


def path_filter(ev: Evaluator) -> FeasibilityFilter:
    """The filter a trial's path comes from: the robot and the table of ``ev``'s world."""
    return FeasibilityFilter(ev.platform, collision_scene(ev.platform, ev.world.table_height))


_ev: Evaluator | None = None
_filt: FeasibilityFilter | None = None


def _init(platform: str, obj: str, scene: dict) -> None:
    from qdgrasp.skills.grasp.train.workers import worker_setup

    global _ev, _filt
    worker_setup()
    _ev = Evaluator(platform, obj, **scene)
    _filt = path_filter(_ev)


def _score(job) -> tuple[int, int]:
    i, t, trials, entropy, rnd = job  # entropy: [seed, index] for the first pass, + the trials before it for more
    return i, score_trajectory(_ev, _filt, t, trials, np.random.default_rng(entropy), rnd)


CONFIRM_SHARE = 0.2  # the share of a repertoire, best first, that confirmation trials go to


def score_repertoire(
    rep: Repertoire,
    trials: int = 10,
    workers: int = 2,
    seed: int = 0,
    rnd: Randomisation | None = None,
    progress: Callable[[str], None] | None = None,
    confirm: int = 0,
) -> Repertoire:
    """``rep`` with every trajectory's robustness = its success rate over ``trials`` randomised executions (in
    ``workers`` processes at low priority; 0: in this one), then ``confirm`` more for the best ``CONFIRM_SHARE`` by
    the score's lower bound: the best of many 10-trial scores is the luckiest as often as the most robust (a 9 of
    10 that succeeded 68 % of 50 times), and those are the ones `robust` executes first. ``trials`` 0: keep the
    file's scores (made this way) and add the confirmation. Trial counts per trajectory and the randomisation go to
    the header; ``Repertoire.robustness_interval`` gives each score's interval."""
    if trials < 0 or confirm < 0 or trials + confirm < 1:
        raise ConfigError(f"robustness trials must be >= 0 and some must run; found {trials} + {confirm} confirming")
    rnd = rnd or Randomisation()
    with _workers(rep, workers) as run:  # one world per worker for both passes
        if trials:
            n, wins = [trials] * len(rep), [0] * len(rep)
            for i, k in run([(i, t, trials, [seed, i], rnd) for i, t in enumerate(rep.trajectories)], progress):
                wins[i] = k
        elif rep.meta.get("robustness_execution") != "filter path":
            raise ConfigError("confirming trials only add to scores made the same way: score with --trials first")
        else:
            n = list(rep.meta.get("robustness_trials_each") or [int(rep.meta["robustness_trials"])] * len(rep))
            wins = [round(t.robustness * k) for t, k in zip(rep.trajectories, n, strict=True)]
        if confirm:
            lo, _ = wilson(np.divide(wins, n), n)
            best = np.argsort(-lo, kind="stable")[: int(np.ceil(CONFIRM_SHARE * len(rep)))]
            for i, k in run(
                [(int(i), rep.trajectories[i], confirm, [seed, int(i), n[i]], rnd) for i in best], progress
            ):
                wins[i] += k
                n[i] += confirm
    scored = [replace(t, robustness=w / k) for t, w, k in zip(rep.trajectories, wins, n, strict=True)]
    meta = {
        **rep.meta,
        "robustness_trials": min(n),
        "robustness_trials_each": n,
        "robustness_seed": seed,
        "robustness_randomisation": asdict(rnd),
        "robustness_execution": "filter path",  # earlier scores replayed a fresh IK solve at poses +-5 cm away
        "robustness_scored": str(date.today()),
    }
    return Repertoire(rep.platform, rep.object, rep.T_W_Osim, scored, meta)


@contextmanager
def _workers(rep: Repertoire, workers: int):
    """A runner of scoring jobs, yielding (trajectory index, successes) per job: in ``workers`` processes (0: this
    one), each holding its world for every call; closed on exit."""
    scene = scene_of(rep)
    pool = None
    if workers <= 0:
        _init(rep.platform, rep.object, scene)
    else:
        pool = mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(rep.platform, rep.object, scene))

    def run(jobs: list, progress):
        results = map(_score, jobs) if pool is None else pool.imap_unordered(_score, jobs)
        for done, res in enumerate(results, 1):
            if progress:
                progress(f"scoring {rep.platform}/{rep.object}: {done}/{len(jobs)} trajectories x {jobs[0][2]} trials")
            yield res

    try:
        yield run
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        elif _ev is not None:
            _ev.close()
