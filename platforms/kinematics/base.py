"""The kinematics interface: FK, Jacobian and IK of a platform's arm at its TCP, in the world frame.

Every backend exposes the same methods and the same joint-limit guarantee: an IK result never leaves the limits,
and ``success`` means the TCP is within the position and orientation tolerances of the target.
"""

from __future__ import annotations

import abc

import numpy as np

from qdgrasp.errors import KinematicsError
from qdgrasp.platforms.kinematics.solver import IKResult, local_offsets, restart_seeds


class Kinematics(abc.ABC):
    backend: str

    def __init__(self, platform):
        self.platform = platform
        self.joint_names = platform.arm_joints
        self.n = platform.n_arm
        self.lower = platform.limits.lower.copy()
        self.upper = platform.limits.upper.copy()
        self.params = platform.config.ik.params
        self.seeds = restart_seeds(self.lower, self.upper, self.params.restarts, self.params.seed)
        self.local = local_offsets(self.n, self.params.local_restarts, self.params.seed)

    # -- per-backend evaluation -------------------------------------------------------------------------------
    @abc.abstractmethod
    def fk(self, q: np.ndarray) -> np.ndarray:
        """TCP pose in the world ``T_W_TCP``: (4,4) for one configuration, (B,4,4) for a batch."""

    @abc.abstractmethod
    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """World-aligned TCP Jacobian, rows [v; omega]: (6,n) or (B,6,n)."""

    @abc.abstractmethod
    def _ik(self, T_targets: np.ndarray, q0: np.ndarray, seeds: np.ndarray, local: np.ndarray, params=None) -> IKResult:
        """Solve a batch (B,4,4) from seeds (B,n), then the ``local`` offsets (k,n) around them, then ``seeds``
        (restart configurations), with ``params`` (default: the platform's); must respect the joint limits."""

    # -- public IK ----------------------------------------------------------------------------------------------
    def ik(self, T_target: np.ndarray, q0: np.ndarray | None = None, restarts: int | None = None) -> IKResult:
        """One target (4,4); ``q0`` warm-starts the solve (default: the home configuration); ``restarts`` caps the
        random restarts tried after it (default: all of ``ik.params.restarts``)."""
        T = self._check_targets(T_target, single=True)
        res = self._ik(T[None], self._seed(q0, 1), self._restarts(restarts), self.local)
        return IKResult(
            res.q[0],
            bool(res.success[0]),
            float(res.position_error[0]),
            float(res.orientation_error[0]),
            int(res.iterations[0]),
        )

    def ik_batch(
        self,
        T_targets: np.ndarray,
        q0: np.ndarray | None = None,
        restarts: int | None = None,
        local: bool = True,
        checked: bool = False,
        iterations: int | None = None,
        first_restart: int = 0,
    ) -> IKResult:
        """Many targets (B,4,4); ``q0`` is one seed (n,) for all or one per target (B,n); ``restarts`` as in ``ik``;
        ``local=False``: no perturbed restarts around the seed either (one descent from exactly ``q0``);
        ``checked=True``: the caller has validated targets and seeds (finite, rigid, the right shapes), which are not
        checked again (the filter's search makes thousands of small calls: the check cost more than the solve);
        ``iterations``: per attempt, instead of ``ik.params.max_iterations`` (a descent that stalls near a limit);
        ``first_restart``: the restarts are the fixed restart seeds from this one on."""
        offsets = self.local if local else self.local[:0]
        params = None if iterations is None else self.params.model_copy(update={"max_iterations": int(iterations)})
        if checked:
            q0 = np.broadcast_to(q0, (len(T_targets), self.n)).copy()
            return self._ik(T_targets, q0, self._restarts(restarts, first_restart), offsets, params)
        T = self._check_targets(T_targets, single=False)
        return self._ik(T, self._seed(q0, T.shape[0]), self._restarts(restarts, first_restart), offsets, params)

    def _restarts(self, count: int | None, first: int = 0) -> np.ndarray:
        if count is None:
            return self.seeds[first:]
        if count < 0:
            raise KinematicsError(f"{self.platform.name}: restarts must be >= 0; found {count}")
        return self.seeds[first : first + count]

    def beyond_reach(self, T_targets: np.ndarray) -> np.ndarray:
        """(B,) True where a target is certainly unreachable (a sound bound, no IK needed); backends without a
        bound return all False."""
        return np.zeros(len(T_targets), bool)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)

    # -- input checks -------------------------------------------------------------------------------------------
    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape[-1] != self.n or q.ndim > 2:
            raise KinematicsError(
                f"{self.platform.name}: expected a configuration of shape ({self.n},) or "
                f"(B, {self.n}); found shape {q.shape}"
            )
        if not np.all(np.isfinite(q)):
            raise KinematicsError(f"{self.platform.name}: configuration contains NaN or inf")
        return q

    def _seed(self, q0, B: int) -> np.ndarray:
        q0 = self.platform.home if q0 is None else self._check_q(q0)
        return np.broadcast_to(q0, (B, self.n)).copy()

    def _check_targets(self, T, single: bool) -> np.ndarray:
        T = np.asarray(T, dtype=float)
        want = (4, 4) if single else (None, 4, 4)
        if T.ndim != len(want) or T.shape[-2:] != (4, 4):
            shape = "(4, 4)" if single else "(B, 4, 4)"
            raise KinematicsError(f"{self.platform.name}: expected a target of shape {shape}; found {T.shape}")
        if not np.all(np.isfinite(T)):
            raise KinematicsError(f"{self.platform.name}: target pose contains NaN or inf")
        R = T[..., :3, :3]
        orth = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-1, -2))
        if np.any(orth > 1e-6) or np.any(np.abs(np.linalg.det(R) - 1) > 1e-6):
            raise KinematicsError(
                f"{self.platform.name}: target rotation is not orthonormal (max |R R^T - I| = {np.max(orth):.2e})"
            )
        return T


class IterativeKinematics(Kinematics):
    """A backend evaluated one configuration at a time whose IK is an external solver stepped from seeds.

    Subclasses give ``_fk_one``, ``_jac_one``, ``_set`` (put the solver at q), ``_aim`` (take a target) and
    ``_step`` (one solver step, returning the new q); the loop, the restarts and the verification are shared.
    """

    steps_per_attempt: int | None = None  # default: params.max_iterations

    def fk(self, q):
        q = self._check_q(q)
        return np.array([self._fk_one(x) for x in q]) if q.ndim == 2 else self._fk_one(q)

    def jacobian(self, q):
        q = self._check_q(q)
        return np.array([self._jac_one(x) for x in q]) if q.ndim == 2 else self._jac_one(q)

    def _ik(self, T_targets, q0, seeds, local, params=None) -> IKResult:
        B = T_targets.shape[0]
        q = np.empty((B, self.n))
        ok = np.zeros(B, bool)
        ep, er, it = np.full(B, np.inf), np.full(B, np.inf), np.zeros(B, int)
        p = params or self.params
        for b in range(B):
            self._aim(T_targets[b])
            starts = [q0[b], *(q0[b] + d for d in local), *seeds]
            for start in starts:
                self._set(np.clip(start, self.lower, self.upper))
                for _ in range(self.steps_per_attempt or p.max_iterations):
                    qb = np.clip(self._step(), self.lower, self.upper)
                    it[b] += 1
                    pe, re = pose_errors(self._fk_one(qb), T_targets[b])
                    if pe + 0.1 * re < ep[b] + 0.1 * er[b]:
                        q[b], ep[b], er[b] = qb, pe, re
                    if pe < p.position_tolerance and re < p.orientation_tolerance:
                        ok[b] = True
                        break
                if ok[b]:
                    break
        return IKResult(q, ok, ep, er, it)


def pose_errors(T: np.ndarray, T_target: np.ndarray) -> tuple[float, float]:
    """Position (m) and rotation angle (rad) between two poses."""
    R = T_target[:3, :3] @ T[:3, :3].T
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    return float(np.linalg.norm(T_target[:3, 3] - T[:3, 3])), float(angle)
