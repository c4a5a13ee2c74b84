"""The feasibility filter (the paper's eq. 4): IK at every waypoint with bounded joint jumps, and no self- or
environment collision at the waypoints or along the motion between them (finger-object contact allowed from the
closing index on). Every rejection says which waypoint and which check.

``filter_batch`` solves many adapted trajectories at once (batched IK warm-started along each trajectory, early
rejection, collision only for the survivors); ``filter_reference`` is the plain one-waypoint-at-a-time version
(single IK solves + coal), kept for verification and as the benchmark's baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.platforms.collision import CollisionChecker


@dataclass(frozen=True)
class FilterConfig:
    max_joint_jump: float = 0.6  # rad between consecutive waypoints, any joint
    motion_step: float = 0.05  # rad: collision checked at least this densely between waypoints
    dedup_position: float = 1e-3  # m: consecutive waypoints closer than this (and dedup_angle) are merged
    dedup_angle: float = 1e-2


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
    dp = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    cos = (np.einsum("kij,kij->k", T[:-1, :3, :3], T[1:, :3, :3]) - 1) / 2
    moving = (dp > cfg.dedup_position) | (np.arccos(np.clip(cos, -1, 1)) > cfg.dedup_angle)
    keep = np.concatenate([[True], moving])
    keep[[closing, len(T) - 1]] = True
    idx = np.flatnonzero(keep)
    return idx, int(np.searchsorted(idx, closing))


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
    def _collisions(self, q: np.ndarray, idx: np.ndarray, closing: int, synergy: str) -> Verdict | None:
        """Check the waypoints ``q`` (trajectory indices ``idx``) and the motion between them."""
        c = self.checker
        c.set_gripper(self.preshape[synergy])
        for i in range(len(q)):
            after_close = i >= closing
            if self.object_body is not None:
                c.allow_contact(self.object_body, self.gripper_links, allowed=after_close)
            configs = [q[i]]
            if i > 0:
                n = int(np.ceil(np.abs(q[i] - q[i - 1]).max() / self.cfg.motion_step))
                configs = [q[i - 1] + (q[i] - q[i - 1]) * s for s in np.linspace(0, 1, n + 1)[1:]] if n else configs
            for qc in configs:
                if c.in_collision(qc):
                    rep = c.check(qc)
                    kind = "self_collision" if rep.self_pairs else "environment_collision"
                    where = "at" if qc is configs[-1] else "on the way to"
                    w = int(idx[i])
                    return Verdict(False, f"{kind.replace('_', ' ')} {where} waypoint {w}: {rep.reason}", kind, w)
        if self.object_body is not None:
            c.allow_contact(self.object_body, self.gripper_links, allowed=False)
        return None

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
        kept = [compress(T, c, self.cfg) for T, c in zip(trajectories, closing, strict=True)]
        lengths = np.array([len(k[0]) for k in kept])
        verdicts: list[Verdict | None] = [None] * B
        q_all = [np.empty((n, self.kin.n)) for n in lengths]
        alive = np.arange(B)
        q_prev = np.broadcast_to(self.platform.home if q_seed is None else q_seed, (B, self.kin.n)).copy()
        for i in range(int(lengths.max())):
            alive = alive[lengths[alive] > i]
            if alive.size == 0:
                break
            T = np.array([trajectories[b][kept[b][0][i]] for b in alive])
            res = self.kin.ik_batch(T, q_prev[alive])
            still = []
            for k, b in enumerate(alive):
                if not res.success[k]:
                    verdicts[b] = Verdict(
                        False,
                        f"no IK solution at waypoint {kept[b][0][i]} ({res.position_error[k] * 1e3:.1f} mm off)",
                        "ik",
                        int(kept[b][0][i]),
                    )
                    continue
                if i > 0:
                    v = self._jump(q_prev[b], res.q[k], int(kept[b][0][i]))
                    if v is not None:
                        verdicts[b] = v
                        continue
                q_all[b][i] = res.q[k]
                q_prev[b] = res.q[k]
                still.append(b)
            alive = np.array(still, dtype=int)
        for b in range(B):
            if verdicts[b] is not None:
                continue
            idx, close = kept[b]
            v = self._collisions(q_all[b], idx, close, synergies[b])
            verdicts[b] = v or Verdict(True, "feasible", "", -1, q_all[b], idx)
        return verdicts

    # -- reference ----------------------------------------------------------------------------------------------
    def filter_reference(self, T: np.ndarray, closing: int, synergy: str, q_seed=None) -> Verdict:
        """One trajectory, one waypoint at a time (single IK solves on pinocchio's model, then coal per
        configuration): the plain version the batched filter is checked against, and the benchmark's baseline."""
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
        v = self._collisions(np.array(qs), idx, close, synergy)
        return v or Verdict(True, "feasible", "", -1, np.array(qs), idx)
