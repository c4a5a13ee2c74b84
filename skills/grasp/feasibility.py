"""The feasibility filter (the paper's eq. 4): IK at every waypoint with bounded joint jumps, and no self- or
environment collision at the waypoints or along the motion between them (finger-object contact allowed from the
closing index on). Every rejection says which waypoint and which check.

``filter_batch`` solves many adapted trajectories at once. A fast pass follows one IK branch per trajectory
(batched IK warm-started along it, few random restarts, early rejection, then collision for the survivors along each
motion in one broad-phase pass). A trajectory it rejects, unless one of its waypoints is certainly out of reach, then
goes to the branch search (``_BranchSearch``): several diverse IK solutions at the first waypoint, each propagated
along the trajectory, alternatives at a waypoint where a branch jumps or collides (warm start, null-space motion for
a redundant arm, small perturbations), a beam of branches per waypoint and bounded backtracking. docs/planning.md
says what "infeasible" then means. ``filter_reference`` is the plain one-waypoint-at-a-time version of the fast pass
(single IK solves with every restart, then one coal query per configuration), kept as the benchmark's baseline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from qdgrasp.errors import KinematicsError
from qdgrasp.platforms.collision import CollisionChecker
from qdgrasp.platforms.kinematics.solver import IKResult


@dataclass(frozen=True)
class FilterConfig:
    max_joint_jump: float = 0.6  # rad between consecutive waypoints, any joint
    table_clearance: float = 0.01  # m: the arm (every link but the wrist's and the hand's) kept this far from the table
    motion_step: float = 0.05  # rad: collision checked at least this densely between waypoints
    dedup_position: float = 1e-3  # m: consecutive waypoints closer than this (and dedup_angle) are merged
    dedup_angle: float = 1e-2
    # random IK restarts: at the first waypoint, and for a later waypoint only where the warm start from the
    # previous solution (and its small perturbations) fails, to tell a joint jump from no solution at all
    ik_restarts: int = 8
    # branch search for what the fast pass rejects (False: the fast pass only)
    search: bool = True
    search_seeds: int = 32  # diverse IK solutions tried at the first waypoint: the seed and the first restart seeds
    beam: int = 8  # branches kept per waypoint and trajectory
    null_steps: tuple[float, ...] = (-0.5, -0.25, 0.25, 0.5)  # rad along the self-motion, for arms with n > 6
    search_probe: int = 8  # more random seeds tried where the fast pass found no IK solution, before searching
    search_iterations: int = 120  # per warm-started descent in the search (the platform's 30 can stall at a limit)
    backtrack: int = 2  # waypoints re-expanded backwards when every branch dies
    same_branch: float = 0.05  # rad (max over joints): two solutions closer than this are one branch


@dataclass
class Verdict:
    feasible: bool
    reason: str  # "feasible", or what failed where
    check: str  # "", "ik", "joint_jump", "self_collision", "environment_collision"
    waypoint: int = -1
    q: np.ndarray | None = None  # (M', n) joint solutions of the kept waypoints when feasible
    waypoints: np.ndarray | None = None  # indices into the trajectory of the kept waypoints
    closing: int = -1  # when feasible: the closing waypoint's position among the kept ones (where the hand closes)


def check_trajectories(trajectories, closing, synergies, known_synergies) -> None:
    """Refuse input the filter cannot judge, naming the trajectory and the waypoint: a pose that is not a finite
    rigid transform (a NaN waypoint would otherwise be merged away as a repeat, and the rest judged feasible), a
    closing index outside the trajectory, an unknown synergy."""
    if not len(trajectories) == len(closing) == len(synergies):
        raise KinematicsError(
            f"filter: {len(trajectories)} trajectories, {len(closing)} closing indices, {len(synergies)} synergies"
        )
    for b, T in enumerate(trajectories):
        shape = np.shape(T)
        if len(shape) != 3 or shape[1:] != (4, 4) or shape[0] == 0:
            raise KinematicsError(f"filter: trajectory {b} must be (M, 4, 4) poses with M >= 1; found {shape}")
        if not 0 <= int(closing[b]) < shape[0]:
            raise KinematicsError(f"filter: trajectory {b}: closing index {closing[b]} outside 0..{shape[0] - 1}")
        if synergies[b] not in known_synergies:
            raise KinematicsError(
                f"filter: trajectory {b}: unknown synergy '{synergies[b]}'; known {sorted(known_synergies)}"
            )
    for b, T in enumerate(trajectories):  # one compiled pass per trajectory: no copy of the whole batch
        k, code = _first_bad_pose(np.ascontiguousarray(T, dtype=float))
        if k >= 0:
            what = "contains NaN or inf" if code == 1 else "is not a rigid transform"
            raise KinematicsError(f"filter: trajectory {b}, waypoint {k}: the pose {what}")


@nb.njit(cache=True)
def _first_bad_pose(T):
    """The first waypoint of ``T`` (M, 4, 4) that is not a finite rigid transform, and why (1: NaN or inf, 2: not
    rigid: R R^T off the identity or det R off 1 by more than 1e-6, a last row other than 0 0 0 1); (-1, 0) if none."""
    for k in range(T.shape[0]):
        P = T[k]
        for i in range(4):
            for j in range(4):
                if not np.isfinite(P[i, j]):
                    return k, 1
        worst = 0.0
        for i in range(3):
            for j in range(3):
                dot = P[i, 0] * P[j, 0] + P[i, 1] * P[j, 1] + P[i, 2] * P[j, 2]
                worst = max(worst, abs(dot - (1.0 if i == j else 0.0)))
        det = (
            P[0, 0] * (P[1, 1] * P[2, 2] - P[1, 2] * P[2, 1])
            - P[0, 1] * (P[1, 0] * P[2, 2] - P[1, 2] * P[2, 0])
            + P[0, 2] * (P[1, 0] * P[2, 1] - P[1, 1] * P[2, 0])
        )
        row = max(abs(P[3, 0]), abs(P[3, 1]), abs(P[3, 2]), abs(P[3, 3] - 1.0))
        if not (worst <= 1e-6 and abs(det - 1.0) <= 1e-6 and row <= 1e-9):
            return k, 2
    return -1, 0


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
    return motion_configs_many([q], step)[0]


def motion_configs_many(qs: list[np.ndarray], step: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``motion_configs`` of many joint paths, sampled in one pass (per path, the numpy calls cost more than the
    sampling itself)."""
    if not qs:
        return []
    first = np.concatenate([[0], np.cumsum([len(q) - 1 for q in qs])])  # each path's first motion
    P = np.vstack([q[:-1] for q in qs])
    configs, edge = _edge_configs(P, np.vstack([q[1:] for q in qs]), step, from_child=False)
    cut = np.searchsorted(edge, first)
    return [
        (
            np.vstack([q[:1], configs[cut[b] : cut[b + 1]]]),
            np.concatenate([[0], edge[cut[b] : cut[b + 1]] - first[b] + 1]),
        )
        for b, q in enumerate(qs)
    ]


def _edge_configs(P: np.ndarray, Q: np.ndarray, step: float, from_child: bool) -> tuple[np.ndarray, np.ndarray]:
    """The configurations ``motion_configs`` checks on each motion P[i] -> Q[i] (sampled at most ``step`` apart,
    ending on Q[i], P[i] excluded), in order from P[i] or, ``from_child``, from Q[i] back; and each one's motion."""
    n_seg = np.maximum(1, np.ceil(np.abs(Q - P).max(axis=1, initial=0) / step)).astype(int)
    edge = np.repeat(np.arange(len(Q)), n_seg)
    j = np.arange(len(edge)) - np.repeat(np.cumsum(n_seg) - n_seg, n_seg)  # 0 .. n_seg - 1 along each motion
    frac = ((n_seg[edge] - j) if from_child else (j + 1)) / n_seg[edge]
    return P[edge] + (Q - P)[edge] * frac[:, None], edge


class FeasibilityFilter:
    """Holds the kinematics and a collision checker with the scene (table, obstacles, the object to grasp)."""

    def __init__(
        self, platform, checker: CollisionChecker, object_body: str | None = None, cfg: FilterConfig = FilterConfig()
    ):
        self.platform, self.checker, self.cfg = platform, checker, cfg
        self.kin = platform.kinematics()
        self.object_body = object_body
        self.gripper_links = checker.gripper_links()
        if "table" in checker.bodies:
            checker.keep_clear("table", cfg.table_clearance)
        self.preshape = {s: platform.gripper.posture(s, 0.0) for s in platform.gripper.synergy_names}

    # -- shared per-trajectory collision pass -------------------------------------------------------------------
    def _collisions(
        self,
        q: np.ndarray,
        idx: np.ndarray,
        closing: int,
        synergy: str,
        exhaustive: bool = False,
        name: bool = True,
        motion: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Verdict | None:
        """Check the waypoints ``q`` (trajectory indices ``idx``) and the motion between them, in order: before the
        closing waypoint with finger-object contact forbidden, from it on with contact allowed. ``exhaustive``:
        every pair at every configuration, no broad phase (the reference). ``motion``: ``motion_configs(q)`` if
        already sampled."""
        c = self.checker
        c.set_gripper(self.preshape[synergy])
        configs, owner = motion or motion_configs(q, self.cfg.motion_step)
        if self.object_body is None:  # nothing to allow: the whole motion at once
            k = c.first_collision(configs, exhaustive)
            return self._collision_verdict(configs[k], owner, k, idx, name) if k >= 0 else None
        split = int(np.searchsorted(owner, closing))
        try:
            for lo, hi, allowed in ((0, split, False), (split, len(configs), True)):
                if lo == hi:
                    continue
                c.allow_contact(self.object_body, self.gripper_links, allowed=allowed)
                k = c.first_collision(configs[lo:hi], exhaustive)
                if k >= 0:  # named with the same contacts allowed
                    return self._collision_verdict(configs[lo + k], owner, lo + k, idx, name)
        finally:
            c.allow_contact(self.object_body, self.gripper_links, allowed=False)
        return None

    def _collision_verdict(self, qc: np.ndarray, owner: np.ndarray, k: int, idx: np.ndarray, name: bool) -> Verdict:
        """The rejection; ``name``: find the colliding pairs (every pair tested: ~1 ms with an object mesh)."""
        w = int(idx[owner[k]])
        if not name:
            return Verdict(False, f"collision at or before waypoint {w}", "collision", w)
        rep = self.checker.check(qc)
        kind = "self_collision" if rep.self_pairs else "environment_collision"
        at_waypoint = k + 1 == len(owner) or owner[k + 1] != owner[k]
        where = "at" if at_waypoint else "on the way to"
        return Verdict(False, f"{kind.replace('_', ' ')} {where} waypoint {w}: {rep.reason}", kind, w)

    def _ik_along(self, T: np.ndarray, q_prev: np.ndarray, first: bool):
        """Batched IK of one waypoint per trajectory, warm-started at the previous waypoint's solution (at the first
        waypoint, targets certainly beyond reach are not solved: failed, with an infinite error)."""
        if first:
            res = IKResult(q_prev.copy(), np.zeros(len(T), bool), *np.full((2, len(T)), np.inf), np.zeros(len(T), int))
            near = np.flatnonzero(~self.kin.beyond_reach(T))
            if near.size:
                _merge(res, near, self.kin.ik_batch(T[near], q_prev[near], restarts=self.cfg.ik_restarts, checked=True))
            return res
        res = self.kin.ik_batch(T, q_prev, restarts=0, checked=True)
        failed = np.flatnonzero(~res.success)
        if failed.size:
            _merge(
                res, failed, self.kin.ik_batch(T[failed], q_prev[failed], restarts=self.cfg.ik_restarts, checked=True)
            )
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
        self,
        trajectories: list[np.ndarray],
        closing: list[int],
        synergies: list[str],
        q_seed: np.ndarray | None = None,
        object_poses: np.ndarray | None = None,
    ) -> list[Verdict]:
        """Verdicts for many adapted trajectories (each (M,4,4) world-frame TCP poses). ``object_poses`` (B,4,4):
        the pose of the scene's object (``object_body``) for each trajectory, so trajectories adapted to several
        object poses share the IK batches (the collision checks run pose by pose, the object moved to each)."""
        check_trajectories(trajectories, closing, synergies, self.preshape)
        B = len(trajectories)
        if B == 0:
            return []
        scenes = self._scenes(object_poses, B)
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
        q0 = self.kin._check_q(self.platform.home if q_seed is None else q_seed)  # IK below trusts its input
        if q0.shape != (self.kin.n,):
            raise KinematicsError(f"filter: q_seed must have shape ({self.kin.n},); found {q0.shape}")
        q_prev = np.broadcast_to(q0, (B, self.kin.n)).copy()
        beyond = np.zeros(B, bool)  # a waypoint certainly out of reach: no search can help
        no_ik = np.full(B, -1)  # the kept waypoint where the fast pass found no IK solution
        for i in range(int(lengths.max())):
            alive = alive[lengths[alive] > i]
            if alive.size == 0:
                break
            T = waypoints[alive, i]
            res = self._ik_along(T, q_prev[alive], first=i == 0)
            jump = np.abs(res.q - q_prev[alive]) if i > 0 else np.zeros_like(res.q)
            ok = res.success & (jump.max(axis=1) <= self.cfg.max_joint_jump)
            failed = np.flatnonzero(~res.success)
            if i > 0 and failed.size:  # past the first waypoint, the same sound bound
                res.position_error[failed[self.kin.beyond_reach(T[failed])]] = np.inf
            for k in np.flatnonzero(~ok):
                b, w = alive[k], int(kept[alive[k]][0][i])
                if not res.success[k]:
                    beyond[b] = not np.isfinite(res.position_error[k])
                    no_ik[b] = i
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
        search = _BranchSearch(self, waypoints, lengths, [kept[b][1] for b in range(B)], synergies, q0)
        for pose, rows in scenes:
            if pose is not None:
                self.checker.move(self.object_body, pose)
            todo = [b for b in rows if verdicts[b] is None]
            motions = motion_configs_many([q_all[b] for b in todo], self.cfg.motion_step)
            for b, motion in zip(todo, motions, strict=True):
                idx, close = kept[b]
                v = self._collisions(q_all[b], idx, close, synergies[b], motion=motion)
                verdicts[b] = v or Verdict(True, "feasible", "", -1, q_all[b], idx, close)
            if self.cfg.search:
                rejected = [b for b in rows if not verdicts[b].feasible and not beyond[b]]
                self._search(verdicts, rejected, no_ik, waypoints, kept, search)
        return verdicts

    def _scenes(self, object_poses, B: int) -> list[tuple[np.ndarray | None, list[int]]]:
        """The trajectories grouped by the object pose they are checked under (one group, no move, without poses)."""
        if object_poses is None:
            return [(None, list(range(B)))]
        P = np.asarray(object_poses, dtype=float)
        if self.object_body is None:
            raise KinematicsError("filter: object_poses given, but the filter's scene has no object_body")
        if P.shape != (B, 4, 4):
            raise KinematicsError(f"filter: object_poses must have shape ({B}, 4, 4); found {P.shape}")
        unique, which = np.unique(P.reshape(B, 16), axis=0, return_inverse=True)
        which = which.ravel()
        return [(unique[u].reshape(4, 4), [int(b) for b in np.flatnonzero(which == u)]) for u in range(len(unique))]

    def _search(self, verdicts, rows, no_ik, waypoints, kept, search: _BranchSearch) -> None:
        """Replace the verdicts of ``rows`` by feasible ones where the branch search finds a path: first over IK
        branches and jumps alone, each complete path then checked for collision as the fast pass checks; where every
        path found collides, again with the collision check on every motion pruning the branches. Where the fast
        pass found no IK solution at a waypoint, ``search_probe`` more random seeds are tried there first: if none
        solves it, no branch can pass it and the search is skipped."""
        search.edges.clear()  # the motions judged are this scene's
        probe = [b for b in rows if no_ik[b] >= 0]
        if probe and self.cfg.search_probe:
            start = self.cfg.ik_restarts
            seeds = self.kin.seeds[start : start + self.cfg.search_probe]
            solvable = np.zeros(len(probe), bool)
            if len(seeds):  # one descent per seed in turn, stopping at the first that converges
                solvable = self.kin.ik_batch(
                    waypoints[probe, no_ik[probe]],
                    seeds[0],
                    restarts=len(seeds) - 1,
                    first_restart=start + 1,
                    local=False,
                    checked=True,
                    iterations=self.cfg.search_iterations,
                ).success
            hopeless = {b for b, ok in zip(probe, solvable, strict=True) if not ok}
            for b in hopeless:
                verdicts[b] = self._noted(verdicts[b], f"nor from {len(seeds)} more random seeds")
            rows = [b for b in rows if b not in hopeless]
        retry = []
        for b, (paths, note) in zip(rows, search.run(rows, collide=False), strict=True):
            if not self._accept(verdicts, b, paths, kept, search):
                (retry if paths else []).append(b)
                verdicts[b] = self._noted(verdicts[b], note)
        for b, (paths, note) in zip(retry, search.run(retry, collide=True), strict=True):
            if not self._accept(verdicts, b, paths, kept, search):
                verdicts[b] = self._noted(verdicts[b], note or "branch search: every path found collides")

    def _accept(self, verdicts, b, paths, kept, search: _BranchSearch) -> bool:
        idx, close = kept[b]
        for q in paths:
            if search.path_free(b, q):  # the one check, on the path found
                verdicts[b] = Verdict(True, "feasible (branch search)", "", -1, q, idx, close)
                return True
        return False

    @staticmethod
    def _noted(v: Verdict, note: str) -> Verdict:
        return v if not note or note in v.reason else Verdict(False, f"{v.reason}; {note}", v.check, v.waypoint)

    # -- reference ----------------------------------------------------------------------------------------------
    def filter_reference(self, T: np.ndarray, closing: int, synergy: str, q_seed=None) -> Verdict:
        """One trajectory, one waypoint at a time (single IK solves with every restart, then every collision pair
        tested at every configuration): the plain version the batched filter is checked against, and the
        benchmark's baseline."""
        check_trajectories([T], [closing], [synergy], self.preshape)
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
        return v or Verdict(True, "feasible", "", -1, np.array(qs), idx, close)


@dataclass
class _Layer:
    """The branches kept at one kept waypoint, for all the searched trajectories: configurations, the trajectory
    each belongs to, and its parent (an index into the previous layer; -1 at the first waypoint)."""

    q: np.ndarray
    owner: np.ndarray
    parent: np.ndarray

    def extend(self, other: _Layer) -> np.ndarray:
        """Append ``other``'s nodes; returns their indices here."""
        start = len(self.owner)
        self.q, self.owner = np.vstack([self.q, other.q]), np.concatenate([self.owner, other.owner])
        self.parent = np.concatenate([self.parent, other.parent])
        return np.arange(start, len(self.owner))


class _BranchSearch:
    """Look for a joint path through the kept waypoints of trajectories the fast pass rejected.

    A beam over IK branches, waypoint by waypoint, for all the trajectories at once: at the first waypoint the
    solutions from ``search_seeds`` diverse seeds; at each next waypoint, from every branch, the warm-started
    solution and, where that one fails (no solution, a joint jump, a collision at the waypoint or on the way to it),
    alternatives continuing from the same branch: the seeds moved along the arm's self-motion (the Jacobian's null
    space, redundant arms) and the solver's small perturbations. A child is kept only if it is within the jump bound
    of its parent (and, with ``collide``, if the motion to it is collision-free by the filter's own motion check);
    children closer than ``same_branch`` merge, at most ``beam`` per waypoint. When every branch of a trajectory
    dies at a waypoint, the waypoints before it are re-expanded with every alternative (not only where the warm start
    failed), one more step back each time, up to ``backtrack`` waypoints back.
    """

    def __init__(self, filt: FeasibilityFilter, waypoints, lengths, closing, synergies, q_seed):
        self.f, self.cfg, self.kin = filt, filt.cfg, filt.kin
        self.waypoints, self.lengths, self.closing, self.synergies = waypoints, lengths, closing, synergies
        self.q_seed = q_seed
        self.collide = False
        self.edges: dict[tuple, bool] = {}  # motion -> collision-free, in the current scene (``_key``)
        self.first: dict[int, np.ndarray] = {}  # row -> its IK solutions at the first kept waypoint (``_first``)

    def run(self, rows: list[int], collide: bool) -> list[tuple[list[np.ndarray], str]]:
        """Per row: the joint paths (m, n) found (one per surviving branch at the last waypoint; [] if none) and, if
        none, what the search reached. ``collide``: motions are checked for collision as branches grow."""
        if not rows:
            return []
        self.collide = collide
        cfg = self.cfg
        rows = np.asarray(rows)
        q, item = self._first(rows)
        grown = (q, item, np.full(len(q), -1), np.full(len(q), collide))
        layers = [self._pick(None, 0, grown)]
        reached = np.full(int(rows.max()) + 1, -1)
        reached[np.unique(layers[0].owner)] = 0
        for k in range(1, int(self.lengths[rows].max())):
            prev = layers[-1]
            parents = np.flatnonzero(self.lengths[prev.owner] > k)
            if parents.size == 0:
                break
            layer = self._pick(prev, k, self._grow(prev, parents, k, force=False))
            dead = np.setdiff1d(prev.owner[parents], layer.owner)
            for d in range(1, cfg.backtrack + 1):
                if dead.size == 0 or k - d < 1:
                    break
                dead = self._backtrack(layers, layer, dead, k, k - d)
            layers.append(layer)
            reached[np.unique(layer.owner)] = k
        out = []
        for b in rows:
            last = int(self.lengths[b]) - 1
            ends = np.flatnonzero(layers[last].owner == b) if last < len(layers) else []
            if len(ends) == 0:
                why = "collision-free " if collide else ""
                w = reached[b] + 1
                out.append(([], f"branch search: no {why}IK branch passes kept waypoint {w} of {self.lengths[b]}"))
                continue
            paths = []
            for end in ends:
                path, j = [], end
                for t in range(last, -1, -1):
                    path.append(layers[t].q[j])
                    j = layers[t].parent[j]
                paths.append(np.array(path[::-1]))
            out.append((paths, ""))
        return out

    def _first(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The IK solutions at the first kept waypoint of each row from the diverse starts, and their rows;
        solved once per row (the search with collision pruning starts from the same ones)."""
        cfg, kin = self.cfg, self.kin
        new = [b for b in rows if b not in self.first]
        if new:
            starts = np.vstack([self.q_seed[None], kin.seeds[: max(0, cfg.search_seeds - 1)], self._wrapped_seeds()])
            item = np.repeat(new, len(starts))
            res = kin.ik_batch(
                self.waypoints[item, 0], np.tile(starts, (len(new), 1)), restarts=0, local=False, checked=True
            )
            Q, ok = res.q.reshape(len(new), len(starts), -1), res.success.reshape(len(new), -1)
            for j, b in enumerate(new):
                self.first[b] = Q[j, ok[j]]
        q = [self.first[b] for b in rows]
        return np.vstack(q), np.repeat(rows, [len(x) for x in q])

    def _wrapped_seeds(self) -> np.ndarray:
        """For joints whose range exceeds 2 pi (the UR5's), the restart seeds (drawn within +-pi) never reach the
        branches 2 pi away, which a path may need to stay clear of a limit: ``search_seeds`` more seeds drawn over
        the whole range of every joint."""
        kin = self.kin
        if not np.any(kin.upper - kin.lower > 2 * np.pi + 1e-9):
            return np.empty((0, kin.n))
        rng = np.random.default_rng(kin.params.seed + 2)
        return rng.uniform(kin.lower, kin.upper, (self.cfg.search_seeds, kin.n))

    def _backtrack(self, layers, layer_k, dead, k, j) -> np.ndarray:
        """Re-expand kept waypoint j of the trajectories ``dead`` (no branch reaches k) with every alternative from
        waypoint j-1, drop what is already there (dead ends), propagate the new branches to k and add them to the
        layers; returns the trajectories still dead."""
        prev = layers[j - 1]
        parents = np.flatnonzero(np.isin(prev.owner, dead))
        old = np.isin(layers[j].owner, dead)
        fresh = self._pick(
            prev, j, self._grow(prev, parents, j, force=True), blocked=(layers[j].q[old], layers[j].owner[old])
        )
        frontier = layers[j].extend(fresh)
        for t in range(j + 1, k + 1):
            if frontier.size == 0:
                break
            grown = self._pick(layers[t - 1], t, self._grow(layers[t - 1], frontier, t, force=False))
            frontier = (layer_k if t == k else layers[t]).extend(grown)
        return np.setdiff1d(dead, layer_k.owner)

    def _grow(self, prev: _Layer, parents: np.ndarray, k: int, force: bool):
        """Candidate children at kept waypoint k of the nodes ``parents`` of ``prev``: (q, owner, parent, pending) of
        the valid ones, the warm-started ones first; ``pending``: the motion to it is not yet checked for collision
        (with ``collide``, the warm-started children are checked here, since a collision calls for alternatives)."""
        cfg, kin = self.cfg, self.kin
        P, owner = prev.q[parents], prev.owner[parents]
        T = self.waypoints[owner, k]
        res = kin.ik_batch(T, P, restarts=0, local=False, checked=True, iterations=cfg.search_iterations)
        good = res.success & (np.abs(res.q - P).max(axis=1) <= cfg.max_joint_jump)
        idx = np.flatnonzero(good)
        if self.collide:
            good[idx[~self._free(P[idx], res.q[idx], owner[idx], k)]] = False
            idx = np.flatnonzero(good)
        rows, Qs = [idx], [res.q[idx]]
        alt = np.arange(len(P)) if force else np.flatnonzero(~good)
        if alt.size:
            offsets = self._offsets(P[alt])  # (len(alt), A, n)
            par = np.repeat(alt, offsets.shape[1])
            seeds = np.clip((P[alt, None] + offsets).reshape(-1, kin.n), kin.lower, kin.upper)
            r2 = kin.ik_batch(T[par], seeds, restarts=0, local=False, checked=True)
            j = np.flatnonzero(r2.success & (np.abs(r2.q - P[par]).max(axis=1) <= cfg.max_joint_jump))
            rows.append(par[j])
            Qs.append(r2.q[j])
        r = np.concatenate(rows)
        pending = np.zeros(len(r), bool)
        pending[len(idx) :] = self.collide  # alternatives: checked only if chosen (``_pick``)
        return np.vstack(Qs), owner[r], parents[r], pending

    def _offsets(self, P):
        """Seeds around each parent: along its self-motion (null space of the Jacobian, n > 6) and the solver's
        small perturbations."""
        kin = self.kin
        parts = [np.broadcast_to(kin.local, (len(P), *kin.local.shape))]
        if kin.n > 6 and self.cfg.null_steps and len(P):
            v = np.linalg.svd(kin.jacobian(P))[2][:, -1]  # (N, n): the direction J does not see
            parts.insert(0, np.asarray(self.cfg.null_steps)[None, :, None] * v[:, None, :])
        return np.concatenate(parts, axis=1)

    def _free(self, P, Q, owner, k) -> np.ndarray:
        """Whether each motion P[i] -> Q[i] (or the configuration Q[i] alone, P None) to kept waypoint k (one for
        all, or one each) is collision-free, checked as the filter checks it (``motion_configs``; contact with the
        object allowed from the closing waypoint on). Each verdict is remembered for the scene (``edges``)."""
        k = np.broadcast_to(k, len(Q))
        keys = [self._key(None if P is None else P[i], Q[i], owner[i], k[i]) for i in range(len(Q))]
        out = np.array([self.edges.get(key, True) for key in keys], bool)
        todo = np.array([i for i, key in enumerate(keys) if key not in self.edges], int)
        if todo.size == 0:
            return out
        f, c = self.f, self.f.checker
        if P is None:
            configs, edge = Q[todo], np.arange(len(todo))
        else:  # from Q back towards P: a collision at the child itself (the common case) is found first
            configs, edge = _edge_configs(P[todo], Q[todo], f.cfg.motion_step, from_child=True)
        start = np.searchsorted(edge, np.arange(len(todo)))
        stop = np.searchsorted(edge, np.arange(len(todo)), side="right")
        groups: dict[tuple[str, bool], list[int]] = {}
        for t, i in enumerate(todo):
            groups.setdefault(keys[i][:2], []).append(t)
        try:
            for (synergy, allowed), members in groups.items():
                c.set_gripper(f.preshape[synergy])
                if f.object_body is not None:
                    c.allow_contact(f.object_body, f.gripper_links, allowed=allowed)
                if P is None:  # one configuration each: one call
                    free = ~c.in_collision_batch(configs[members])
                else:
                    free = [c.first_collision(configs[start[t] : stop[t]]) < 0 for t in members]
                for t, ok in zip(members, free, strict=True):
                    out[todo[t]] = self.edges[keys[todo[t]]] = ok
        finally:
            if f.object_body is not None:
                c.allow_contact(f.object_body, f.gripper_links, allowed=False)
        return out

    def path_free(self, b: int, q: np.ndarray) -> bool:
        """Whether the joint path q (m, n) through trajectory b's kept waypoints is collision-free: the filter's
        check (``FeasibilityFilter._collisions``, the same configurations) with the motions already judged in this
        scene taken as judged, the others checked in order, stopping at the first collision."""
        keys = [self._key(None if i == 0 else q[i - 1], q[i], b, i) for i in range(len(q))]
        if any(self.edges.get(key) is False for key in keys):
            return False
        todo = np.array([i for i, key in enumerate(keys) if key not in self.edges], int)
        if todo.size == 0:
            return True
        f, c = self.f, self.f.checker
        first = todo[:1] if todo[0] == 0 else todo[:0]  # the first waypoint: its configuration alone
        rest = todo[len(first) :]
        configs, edge = _edge_configs(q[rest - 1], q[rest], f.cfg.motion_step, from_child=False)
        configs, edge = np.vstack([q[first], configs]), np.concatenate([first, rest[edge]])
        c.set_gripper(f.preshape[self.synergies[b]])
        allowed = np.array([keys[i][1] for i in edge], bool)
        split = int(np.searchsorted(allowed, True))  # contact allowed from the closing waypoint on
        try:
            for lo, hi, allow in ((0, split, False), (split, len(edge), True)):
                if lo == hi:
                    continue
                if f.object_body is not None:
                    c.allow_contact(f.object_body, f.gripper_links, allowed=allow)
                hit = c.first_collision(configs[lo:hi])
                for i in np.unique(edge[lo : lo + hit if hit >= 0 else hi]):
                    self.edges[keys[i]] = True
                if hit >= 0:
                    self.edges[keys[edge[lo + hit]]] = False  # the edges after it stay unjudged
                    return False
        finally:
            if f.object_body is not None:
                c.allow_contact(f.object_body, f.gripper_links, allowed=False)
        return True

    def _key(self, p: np.ndarray | None, q: np.ndarray, b: int, k: int) -> tuple:
        """What a motion's collision verdict depends on in one scene: the gripper's pre-shape, whether contact with
        the object is allowed, the two configurations."""
        allowed = self.f.object_body is not None and bool(k >= self.closing[b])
        return (self.synergies[b], allowed, b"" if p is None else p.tobytes(), q.tobytes())

    def _pick(self, prev: _Layer | None, k: int, grown, blocked=None) -> _Layer:
        """``_select`` over the candidates ``grown`` (``_grow``'s output), checking the pending motions for
        collision lazily: only those chosen, dropping the colliding ones and choosing again until every chosen one
        is free (most alternatives merge with another branch or fall outside the beam: never checked)."""
        Q, owner, parent, pending = grown
        alive = np.ones(len(Q), bool)
        while True:
            live = np.flatnonzero(alive)
            chosen = live[self._select(Q[live], owner[live], blocked)]
            check = chosen[pending[chosen]]
            if check.size == 0:
                return _Layer(Q[chosen], owner[chosen], np.asarray(parent)[chosen].astype(int))
            P = None if prev is None else prev.q[parent[check]]
            free = self._free(P, Q[check], owner[check], k)
            pending[check] = False
            alive[check[~free]] = False

    def _select(self, Q, owner, blocked=None) -> np.ndarray:
        """The indices of at most ``beam`` candidates per trajectory, in order, none within ``same_branch`` of an
        earlier candidate of the same trajectory or of a ``blocked`` (q, owner) node."""
        n_blocked = 0 if blocked is None else len(blocked[1])
        if n_blocked:
            Q, owner = np.vstack([blocked[0], Q]), np.concatenate([blocked[1], owner])
        Q, owner = np.ascontiguousarray(Q, dtype=float), np.asarray(owner, np.int64)
        return np.flatnonzero(_beam(Q, owner, n_blocked, self.cfg.beam, self.cfg.same_branch)) - n_blocked


@nb.njit(cache=True)
def _beam(Q, owner, blocked, beam, tol):
    """``_BranchSearch._select``'s mask: per owner, in order, a candidate within ``tol`` (max over joints) of any
    earlier one of its owner (kept or not, blocked ones included: the first ``blocked`` rows) is a duplicate; of
    the others, not blocked, the first ``beam`` are kept."""
    N, n = Q.shape
    order = np.argsort(owner, kind="mergesort")  # stable: each owner's candidates in their order
    keep = np.zeros(N, np.bool_)
    lo = 0
    while lo < N:
        hi = lo
        while hi < N and owner[order[hi]] == owner[order[lo]]:
            hi += 1
        kept = 0
        for a in range(lo, hi):
            i = order[a]
            dup = False
            for c in range(lo, a):
                j = order[c]
                near = True
                for d in range(n):
                    if not abs(Q[i, d] - Q[j, d]) <= tol:
                        near = False
                        break
                if near:
                    dup = True
                    break
            if not dup and i >= blocked:
                if kept < beam:
                    keep[i] = True
                kept += 1
        lo = hi
    return keep
