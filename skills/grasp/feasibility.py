"""The feasibility filter (the paper's eq. 4): IK at every waypoint with bounded joint jumps, and no self- or
environment collision at the waypoints or along the motion between them (finger-object contact allowed from the
closing index on). Every rejection says which waypoint and which check.

``filter_batch`` solves many adapted trajectories at once (batched IK warm-started along each trajectory, few
random restarts, early rejection, then collision for the survivors along each motion in one broad-phase pass);
``filter_reference`` is the plain one-waypoint-at-a-time version (single IK solves with every restart, then one
coal query per configuration), kept for verification and as the benchmark's baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.platforms.collision import CollisionChecker
from qdgrasp.platforms.kinematics.solver import IKResult


@dataclass(frozen=True)
class FilterConfig:
    max_joint_jump: float = 0.6  # rad between consecutive waypoints, any joint
    motion_step: float = 0.05  # rad: collision checked at least this densely between waypoints
    dedup_position: float = 1e-3  # m: consecutive waypoints closer than this (and dedup_angle) are merged
    dedup_angle: float = 1e-2
    # random IK restarts: at the first waypoint, and for a later waypoint only where the warm start from the
    # previous solution (and its small perturbations) fails, to tell a joint jump from no solution at all
    ik_restarts: int = 8


@dataclass
class Verdict:
    feasible: bool
    reason: str  # "feasible", or what failed where
    check: str  # "", "ik", "joint_jump", "self_collision", "environment_collision"
    waypoint: int = -1
    q: np.ndarray | None = None  # (M', n) joint solutions of the kept waypoints when feasible
    waypoints: np.ndarray | None = None  # indices into the trajectory of the kept waypoints


def compress(T: np.ndarray, closing: int, cfg: FilterConfig) -> tuple[np.ndarray, int]:
    """Indices of the waypoints that move (repeats while closing and holding dropped; the first, the closing and
    the last waypoint always kept) and the closing index among them. Rigid adaptation leaves them unchanged."""
    return _indices(_moving(T[None], [closing], cfg)[0], closing)


def _indices(keep: np.ndarray, closing: int) -> tuple[np.ndarray, int]:
    idx = np.flatnonzero(keep)
    return idx, int(np.searchsorted(idx, closing))


def _moving(T: np.ndarray, closing, cfg: FilterConfig) -> np.ndarray:
    """(G, M) mask of the waypoints ``compress`` keeps, for a stack of trajectories of one length (G, M, 4, 4)."""
    dp = np.linalg.norm(np.diff(T[..., :3, 3], axis=-2), axis=-1)
    cos = (np.einsum("gkij,gkij->gk", T[:, :-1, :3, :3], T[:, 1:, :3, :3]) - 1) / 2
    keep = np.ones((T.shape[0], T.shape[1]), bool)
    keep[:, 1:] = (dp > cfg.dedup_position) | (np.arccos(np.clip(cos, -1, 1)) > cfg.dedup_angle)
    keep[np.arange(len(keep)), closing] = True
    keep[:, -1] = True
    return keep


def _merge(res: IKResult, where: np.ndarray, part: IKResult) -> None:
    for name in ("q", "success", "position_error", "orientation_error", "iterations"):
        getattr(res, name)[where] = getattr(part, name)


def motion_configs(q: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The configurations to check along waypoints ``q`` (M, n): the first waypoint, then for each next one the
    straight joint-space motion to it sampled at most ``step`` apart (ending on the waypoint); and for each
    configuration the index of the waypoint it leads to."""
    n_seg = np.maximum(1, np.ceil(np.abs(np.diff(q, axis=0)).max(axis=1, initial=0) / step)).astype(int)
    owner = np.concatenate([[0], np.repeat(np.arange(1, len(q)), n_seg)])
    start = np.concatenate([[0], np.cumsum(n_seg)])[:-1]
    frac = (np.arange(len(owner) - 1) - np.repeat(start, n_seg) + 1) / np.repeat(n_seg, n_seg)
    prev = q[owner[1:] - 1]
    configs = np.vstack([q[:1], prev + (q[owner[1:]] - prev) * frac[:, None]])
    return configs, owner


class FeasibilityFilter:
    """Holds the kinematics and a collision checker with the scene (table, obstacles, the object to grasp)."""

    def __init__(
        self, platform, checker: CollisionChecker, object_body: str | None = None, cfg: FilterConfig = FilterConfig()
    ):
        self.platform, self.checker, self.cfg = platform, checker, cfg
        self.kin = platform.kinematics()
        self.object_body = object_body
        self.gripper_links = checker.gripper_links()
        self.preshape = {s: platform.gripper.posture(s, 0.0) for s in platform.gripper.synergy_names}

    # -- shared per-trajectory collision pass -------------------------------------------------------------------
    def _collisions(
        self, q: np.ndarray, idx: np.ndarray, closing: int, synergy: str, exhaustive: bool = False
    ) -> Verdict | None:
        """Check the waypoints ``q`` (trajectory indices ``idx``) and the motion between them, in order: before the
        closing waypoint with finger-object contact forbidden, from it on with contact allowed. ``exhaustive``:
        every pair at every configuration, no broad phase (the reference)."""
        c = self.checker
        c.set_gripper(self.preshape[synergy])
        configs, owner = motion_configs(q, self.cfg.motion_step)
        if self.object_body is None:  # nothing to allow: the whole motion at once
            k = c.first_collision(configs, exhaustive)
            return self._collision_verdict(configs[k], owner, k, idx) if k >= 0 else None
        split = int(np.searchsorted(owner, closing))
        try:
            for lo, hi, allowed in ((0, split, False), (split, len(configs), True)):
                if lo == hi:
                    continue
                c.allow_contact(self.object_body, self.gripper_links, allowed=allowed)
                k = c.first_collision(configs[lo:hi], exhaustive)
                if k >= 0:  # named with the same contacts allowed
                    return self._collision_verdict(configs[lo + k], owner, lo + k, idx)
        finally:
            c.allow_contact(self.object_body, self.gripper_links, allowed=False)
        return None

    def _collision_verdict(self, qc: np.ndarray, owner: np.ndarray, k: int, idx: np.ndarray) -> Verdict:
        rep = self.checker.check(qc)
        kind = "self_collision" if rep.self_pairs else "environment_collision"
        at_waypoint = k + 1 == len(owner) or owner[k + 1] != owner[k]
        w = int(idx[owner[k]])
        where = "at" if at_waypoint else "on the way to"
        return Verdict(False, f"{kind.replace('_', ' ')} {where} waypoint {w}: {rep.reason}", kind, w)

    def _ik_along(self, T: np.ndarray, q_prev: np.ndarray, first: bool):
        """Batched IK of one waypoint per trajectory, warm-started at the previous waypoint's solution (at the first
        waypoint, targets certainly beyond reach are not solved: failed, with an infinite error)."""
        if first:
            res = IKResult(q_prev.copy(), np.zeros(len(T), bool), *np.full((2, len(T)), np.inf), np.zeros(len(T), int))
            near = np.flatnonzero(~self.kin.beyond_reach(T))
            if near.size:
                _merge(res, near, self.kin.ik_batch(T[near], q_prev[near], restarts=self.cfg.ik_restarts))
            return res
        res = self.kin.ik_batch(T, q_prev, restarts=0)
        failed = np.flatnonzero(~res.success)
        if failed.size:
            _merge(res, failed, self.kin.ik_batch(T[failed], q_prev[failed], restarts=self.cfg.ik_restarts))
        return res

    def _jump(self, q_prev, q, i) -> Verdict | None:
        jump = np.abs(q - q_prev)
        j = int(np.argmax(jump))
        if jump[j] > self.cfg.max_joint_jump:
            name = self.platform.arm_joints[j]
            return Verdict(False, f"joint jump of {jump[j]:.2f} rad on {name} at waypoint {i}", "joint_jump", i)
        return None

    # -- batched ------------------------------------------------------------------------------------------------
    def filter_batch(
        self, trajectories: list[np.ndarray], closing: list[int], synergies: list[str], q_seed: np.ndarray | None = None
    ) -> list[Verdict]:
        """Verdicts for many adapted trajectories (each (M,4,4) world-frame TCP poses)."""
        B = len(trajectories)
        if B == 0:
            return []
        by_length: dict[int, list[int]] = {}
        for b, T in enumerate(trajectories):
            by_length.setdefault(len(T), []).append(b)
        groups = []  # trajectories of one length: their rows, stacked poses and kept-waypoint masks
        for rows in by_length.values():
            stack = np.stack([trajectories[b] for b in rows])
            groups.append((np.array(rows), stack, _moving(stack, [closing[b] for b in rows], self.cfg)))
        kept: list = [None] * B
        lengths = np.zeros(B, int)
        for rows, _, keep in groups:
            lengths[rows] = keep.sum(axis=1)
            for b, row in zip(rows, keep, strict=True):
                kept[b] = _indices(row, closing[b])
        waypoints = np.zeros((B, int(lengths.max()), 4, 4))  # the kept waypoints, padded
        for rows, stack, keep in groups:
            g, m = np.nonzero(keep)
            waypoints[rows[g], (np.cumsum(keep, axis=1) - 1)[g, m]] = stack[g, m]
        verdicts: list[Verdict | None] = [None] * B
        q_all = [np.empty((n, self.kin.n)) for n in lengths]
        alive = np.arange(B)
        q_prev = np.broadcast_to(self.platform.home if q_seed is None else q_seed, (B, self.kin.n)).copy()
        for i in range(int(lengths.max())):
            alive = alive[lengths[alive] > i]
            if alive.size == 0:
                break
            T = waypoints[alive, i]
            res = self._ik_along(T, q_prev[alive], first=i == 0)
            jump = np.abs(res.q - q_prev[alive]) if i > 0 else np.zeros_like(res.q)
            ok = res.success & (jump.max(axis=1) <= self.cfg.max_joint_jump)
            for k in np.flatnonzero(~ok):
                b, w = alive[k], int(kept[alive[k]][0][i])
                if not res.success[k]:
                    off = (
                        f"{res.position_error[k] * 1e3:.1f} mm off"
                        if np.isfinite(res.position_error[k])
                        else "beyond reach"
                    )
                    verdicts[b] = Verdict(False, f"no IK solution at waypoint {w} ({off})", "ik", w)
                else:
                    verdicts[b] = self._jump(q_prev[b], res.q[k], w)
            for k in np.flatnonzero(ok):
                q_all[alive[k]][i] = res.q[k]
            q_prev[alive[ok]] = res.q[ok]
            alive = alive[ok]
        for b in range(B):
            if verdicts[b] is not None:
                continue
            idx, close = kept[b]
            v = self._collisions(q_all[b], idx, close, synergies[b])
            verdicts[b] = v or Verdict(True, "feasible", "", -1, q_all[b], idx)
        return verdicts

    # -- reference ----------------------------------------------------------------------------------------------
    def filter_reference(self, T: np.ndarray, closing: int, synergy: str, q_seed=None) -> Verdict:
        """One trajectory, one waypoint at a time (single IK solves with every restart, then every collision pair
        tested at every configuration): the plain version the batched filter is checked against, and the
        benchmark's baseline."""
        idx, close = compress(T, closing, self.cfg)
        q = self.platform.home if q_seed is None else q_seed
        qs = []
        for i, w in enumerate(idx):
            r = self.kin.ik(T[w], q)
            if not r.success:
                return Verdict(False, f"no IK solution at waypoint {w}", "ik", int(w))
            if i > 0:
                v = self._jump(q, r.q, int(w))
                if v is not None:
                    return v
            q = r.q
            qs.append(q)
        v = self._collisions(np.array(qs), idx, close, synergy, exhaustive=True)
        return v or Verdict(True, "feasible", "", -1, np.array(qs), idx)
