"""A serial chain extracted from a pinocchio model, evaluated by numba-compiled kernels over whole batches.

pinocchio evaluates one configuration per Python call (~10 µs with the call overhead); IK over 10,000 targets and
a sub-millisecond single solve need the loop compiled. ``Chain`` copies the joint placements and axes of the
pinocchio model it is built from, and the tests check that both agree to 1e-12.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import pinocchio as pin

from qdgrasp import threads

threads.configure_numba()  # qdgrasp/threads.py: numba threads = the cores, passive OpenMP waits

PARALLEL_MIN = 16  # IK targets: a smaller batch runs a serially compiled kernel (solver.py's docstring says why)

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class Chain:
    """Immutable kinematic parameters of a base-to-TCP serial chain, as flat arrays for the kernels."""

    def __init__(self, model: pin.Model, tcp_frame_id: int, T_W_B: np.ndarray):
        n = model.njoints - 1
        self.n = n
        self.placements = np.empty((n, 4, 4))
        self.axes = np.empty((n, 3))
        self.revolute = np.empty(n, dtype=np.bool_)
        for i, jid in enumerate(range(1, model.njoints)):
            joint = model.joints[jid]
            kind = joint.shortname()  # JointModelRZ, JointModelRevoluteUnaligned, JointModelPX, ...
            if model.parents[jid] != jid - 1 or joint.nq != 1 or joint.nv != 1:
                raise ValueError(f"Chain needs a serial chain of 1-DoF joints; found {kind} at joint {jid}")
            axis = np.array(joint.extract().axis if kind.endswith("Unaligned") else _AXES[kind[-1]], dtype=float)
            self.axes[i] = axis / np.linalg.norm(axis)
            self.revolute[i] = kind.startswith(("JointModelR", "JointModelRevolute"))
            self.placements[i] = model.jointPlacements[jid].homogeneous
        frame = model.frames[tcp_frame_id]
        if frame.parentJoint != n:
            raise ValueError("the TCP must be attached to the last joint of the chain")
        self.tcp = frame.placement.homogeneous.copy()
        self.T_W_B = np.ascontiguousarray(T_W_B, dtype=float)

    def reach(self) -> tuple[np.ndarray, np.ndarray, float]:
        """A sound reach bound: the first joint's origin in the world, the last joint's origin in the TCP frame
        (both fixed), and the largest distance between them over all configurations (the sum of the link lengths
        between joint origins; infinite with a prismatic joint)."""
        origin = (self.T_W_B @ self.placements[0])[:3, 3]
        last = np.linalg.inv(self.tcp)[:3, 3]
        radius = float(np.linalg.norm(self.placements[1:, :3, 3], axis=1).sum()) if self.revolute.all() else np.inf
        return origin, last, radius

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World TCP poses (B,4,4) and world-aligned Jacobians (B,6,n), rows [v; omega]."""
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        T = np.empty((q.shape[0], 4, 4))
        J = np.empty((q.shape[0], 6, self.n))
        kernel = _fk_jac_batch if q.shape[0] >= 8 * PARALLEL_MIN else _fk_jac_serial  # FK is ~50x cheaper than IK
        kernel(self.placements, self.axes, self.revolute, self.tcp, self.T_W_B, q, T, J)
        return T, J


@nb.njit(cache=True, fastmath=False)
def fk_jac(placements, axes, revolute, tcp, T_W_B, q, T, J, scratch):
    """TCP pose T (4,4) and Jacobian J (6,n) of one configuration, written in place; ``scratch`` (2n+7, 3) (no
    allocation here: this runs once per IK iteration)."""
    n = q.shape[0]
    origins, zs, Rn = scratch[:n], scratch[n : 2 * n], scratch[2 * n : 2 * n + 3]
    R, p = scratch[2 * n + 3 : 2 * n + 6], scratch[2 * n + 6]
    for r in range(3):
        p[r] = T_W_B[r, 3]
        for c in range(3):
            R[r, c] = T_W_B[r, c]
    for i in range(n):
        P = placements[i]
        # (R, p) <- (R, p) * placement
        for r in range(3):
            p_r = p[r]
            for c in range(3):
                p_r += R[r, c] * P[c, 3]
            for c in range(3):
                Rn[r, c] = R[r, 0] * P[0, c] + R[r, 1] * P[1, c] + R[r, 2] * P[2, c]
            origins[i, r] = p_r
        for r in range(3):
            p[r] = origins[i, r]
            for c in range(3):
                R[r, c] = Rn[r, c]
        a0, a1, a2 = axes[i, 0], axes[i, 1], axes[i, 2]
        for r in range(3):
            zs[i, r] = R[r, 0] * a0 + R[r, 1] * a1 + R[r, 2] * a2
        if revolute[i]:
            s, c_ = np.sin(q[i]), np.cos(q[i])
            t = 1.0 - c_
            M00 = c_ + a0 * a0 * t
            M01 = a0 * a1 * t - a2 * s
            M02 = a0 * a2 * t + a1 * s
            M10 = a1 * a0 * t + a2 * s
            M11 = c_ + a1 * a1 * t
            M12 = a1 * a2 * t - a0 * s
            M20 = a2 * a0 * t - a1 * s
            M21 = a2 * a1 * t + a0 * s
            M22 = c_ + a2 * a2 * t
            for r in range(3):
                x, y, z = R[r, 0], R[r, 1], R[r, 2]
                R[r, 0] = x * M00 + y * M10 + z * M20
                R[r, 1] = x * M01 + y * M11 + z * M21
                R[r, 2] = x * M02 + y * M12 + z * M22
        else:
            for r in range(3):
                p[r] += zs[i, r] * q[i]
    for r in range(3):
        pr = p[r]
        for c in range(3):
            pr += R[r, c] * tcp[c, 3]
        T[r, 3] = pr
        for c in range(3):
            T[r, c] = R[r, 0] * tcp[0, c] + R[r, 1] * tcp[1, c] + R[r, 2] * tcp[2, c]
    T[3, 0] = 0.0
    T[3, 1] = 0.0
    T[3, 2] = 0.0
    T[3, 3] = 1.0
    for i in range(n):
        z0, z1, z2 = zs[i, 0], zs[i, 1], zs[i, 2]
        if revolute[i]:
            d0, d1, d2 = T[0, 3] - origins[i, 0], T[1, 3] - origins[i, 1], T[2, 3] - origins[i, 2]
            J[0, i] = z1 * d2 - z2 * d1
            J[1, i] = z2 * d0 - z0 * d2
            J[2, i] = z0 * d1 - z1 * d0
            J[3, i], J[4, i], J[5, i] = z0, z1, z2
        else:
            J[0, i], J[1, i], J[2, i] = z0, z1, z2
            J[3, i], J[4, i], J[5, i] = 0.0, 0.0, 0.0


def _fk_jac(placements, axes, revolute, tcp, T_W_B, q, T, J):
    for b in nb.prange(q.shape[0]):
        fk_jac(placements, axes, revolute, tcp, T_W_B, q[b], T[b], J[b], np.empty((2 * q.shape[1] + 7, 3)))


_fk_jac_batch = nb.njit(cache=True, parallel=True)(_fk_jac)
_fk_jac_serial = nb.njit(cache=True)(_fk_jac)
