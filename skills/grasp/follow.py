"""Online re-adaptation: the rest of the running repertoire trajectory re-expressed in the predicted object frame.

The paper adapts a repertoire trajectory once (eq. 3) and executes it open loop. ``Follower`` adapts it again, as
often as the object moves: the waypoints still ahead of the arm are moved rigidly with the object's predicted pose
(eq. 3 again), solved by the filter's own IK warm-started from the arm's commanded configuration, and judged by the
same filter (``feasible_at``: joint jumps, collisions, limits) before the driver is asked to splice them into the
running motion (where its own limit checks apply across the splice). When the trajectory is no longer feasible at the
predicted pose, ``switch`` picks another feasible one of the ranked candidates, the nearest in joint space.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from qdgrasp.objects import load_object
from qdgrasp.skills.grasp.adapt import adapt, nearest_symmetric
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, Verdict
from qdgrasp.skills.grasp.feasible import feasible_at
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene


@dataclass(frozen=True)
class FollowConfig:
    """How the follower reacts (defaults chosen for objects up to 5 cm/s)."""

    period: float = 0.1  # s (wall) between re-adaptations
    lead: float = 0.1  # s (motion clock): a splice replaces the motion from this far ahead of the commanded state
    moved: float = 0.003  # m: re-adapt only when the predicted object moved this far from the current target ...
    turned: float = 0.035  # rad: ... or turned this far
    # an object tracked slower than this (m/s) is at rest: what the track says of it then is the estimate's noise
    # (the arm hides part of it), and the plan made on the confirmed pose stands until it is seen this far off
    rest_speed: float = 0.01
    rest_moved: float = 0.012  # m
    rest_turned: float = 0.1  # rad
    close: float = 0.5  # s the hand moves with a moving object while the fingers close on it (to their contact)
    freeze: float = 0.03  # m: TCP this close to the closing waypoint: the target is frozen, the hand closes on it
    jump: float = 0.3  # rad: a re-adapted path may start at most this far from the splice (an IK branch flip)
    settle: int = 3  # predictions in a row at which the trajectory is infeasible before the approach switches
    max_switches: int = 2  # trajectories switched to in one approach before giving up (a fresh look instead)
    max_replans: int = 3  # approaches planned again to a re-adapted first waypoint before giving up (a fresh look)


@dataclass
class FollowStats:
    """What one following approach did: re-adaptations spliced in, refused by the driver, rejected by the filter;
    trajectory switches and replans (OMPL); cycles without a trusted prediction (the track lost: open loop)."""

    splices: int = 0
    refused: int = 0
    infeasible: int = 0
    switches: int = 0
    replans: int = 0
    blind: int = 0
    frozen: bool = False
    carried: bool = False  # the hand moved with the object while the fingers closed
    trajectories: list[int] = field(default_factory=list)
    refusals: list[str] = field(default_factory=list)
    why_infeasible: list[str] = field(default_factory=list)  # the filter's first few reasons, with the prediction


class Follower:
    """Re-adapts the trajectories of one repertoire to predicted object poses, in one collision scene."""

    def __init__(self, platform, rep: Repertoire, table_height: float = 0.0):
        self.platform, self.rep = platform, rep
        self.kin = platform.kinematics()
        scene = collision_scene(platform, table_height, rep.object, rep.T_W_Osim)
        self.filt = FeasibilityFilter(platform, scene, object_body=OBJECT)
        self.symmetries = load_object(rep.object).symmetry.transforms()

    def pose(self, T_W_O: np.ndarray) -> np.ndarray:
        """The symmetric equivalent of ``T_W_O`` nearest the training pose (as ``Adapt`` chose it)."""
        return nearest_symmetric(np.asarray(T_W_O, float), self.symmetries, self.rep.T_W_Osim)

    def verdicts(self, T_W_O: np.ndarray, indices: Sequence[int], q_seed: np.ndarray) -> list[Verdict]:
        """The filter's verdicts for trajectories ``indices`` adapted to ``T_W_O`` (its symmetric equivalent nearest
        the training pose), the IK warm-started from ``q_seed``."""
        return feasible_at(self.filt, self.rep, self.pose(T_W_O), list(indices), q_seed=np.asarray(q_seed, float))[0]

    def from_closing(self, T_W_O: np.ndarray, index: int, q_seed: np.ndarray) -> Verdict:
        """The filter's verdict on trajectory ``index`` from its closing waypoint on (the close and the lift) adapted
        to ``T_W_O``, the IK warm-started from ``q_seed`` (the arm at the closing waypoint); closing index 0."""
        t = self.rep.trajectories[index]
        pose = self.pose(T_W_O)
        tcp = adapt(t.tcp_poses, self.rep.T_W_Osim, pose)[t.closing_index :]
        (v,) = self.filt.filter_batch(
            [tcp], [0], [t.synergy], q_seed=np.asarray(q_seed, float), object_poses=pose[None]
        )
        return v

    def remaining(self, verdict: Verdict, passed: int, q_from: np.ndarray, jump: float) -> np.ndarray | None:
        """The re-adapted joint path ahead of the arm: kept waypoints ``passed + 1`` up to the closing one, or None
        when it would start more than ``jump`` rad (any joint) from ``q_from`` (another IK branch: not a splice)."""
        rows = verdict.q[passed + 1 : verdict.closing + 1]
        if not len(rows) or np.abs(rows[0] - q_from).max() > jump:
            return None
        return rows

    def switch(
        self, T_W_O: np.ndarray, candidates: Sequence[int], q_now: np.ndarray, exclude: Sequence[int] = ()
    ) -> tuple[int, Verdict] | None:
        """Another trajectory for the object at ``T_W_O``, the feasible one whose first waypoint is nearest ``q_now``
        in joint space (proximity): among ``candidates`` (those the filter ranked where the object was, ambiguity
        first), else among the rest of the repertoire (the object moved where others reach); never one of
        ``exclude``; None if none is feasible."""
        skip = set(exclude)
        ranked = [k for k in candidates if k not in skip]
        skip |= set(candidates)
        rest = [k for k in range(len(self.rep)) if k not in skip]
        for tier in (ranked, rest):
            if not tier:
                continue
            vs = self.verdicts(T_W_O, tier, q_now)
            ok = [(float(np.abs(v.q[0] - q_now).max()), k, v) for k, v in zip(tier, vs, strict=True) if v.feasible]
            if ok:
                _, k, v = min(ok, key=lambda x: x[0])
                return k, v
        return None

    def tcp(self, q: np.ndarray) -> np.ndarray:
        return self.kin.fk(np.asarray(q, float))


def worth_following(cfg: FollowConfig, d: float, a: float, speed: float) -> bool:
    """Whether a prediction ``d`` m and ``a`` rad off the current target is worth re-adapting to, for an object
    tracked at ``speed`` m/s: any change beyond ``moved``/``turned`` of a moving object, only a clear one
    (``rest_moved``/``rest_turned``) of one at rest."""
    if speed < cfg.rest_speed:
        return d >= cfg.rest_moved or a >= cfg.rest_turned
    return d >= cfg.moved or a >= cfg.turned


def moved(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(m, rad): how far pose B is from pose A."""
    R = A[:3, :3].T @ B[:3, :3]
    return float(np.linalg.norm(B[:3, 3] - A[:3, 3])), float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def passed_waypoint(path: np.ndarray, rows: Sequence[int], q: np.ndarray) -> int:
    """The kept-waypoint index (``rows``, aligned with ``path``) the arm at ``q`` has reached: that of the nearest
    row of the path it runs through (-1 rows stand for the splice point: the one before counts)."""
    i = int(np.argmin(np.abs(np.asarray(path) - q).max(axis=1)))
    while i > 0 and rows[i] < 0:
        i -= 1
    return max(int(rows[i]), -1)
