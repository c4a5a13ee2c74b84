"""Batched, joint-limit-aware damped least squares IK (Levenberg-Marquardt with an active set and restarts).

One compiled kernel serves the single and the batched solve, so both give the same verdicts by construction.
Per target: descend from the seed; a clipped step stalls at the limits, so joints whose step would leave the box are
taken out of the step and the others re-solved; damping grows with the squared error (Sugihara), which keeps far
targets stable. A target that has not converged after ``max_iterations`` restarts from the next of a fixed list of
random seeds, up to ``restarts`` times.

Thread policy: a batch of ``PARALLEL_MIN`` targets or more runs in parallel over the cores this process may use; a
smaller one (a single solve, a few restarts) runs the same kernel compiled serially. A parallel region pays a
fork/join of every worker, which on a loaded 2-core machine costs milliseconds (a single solve went from 0.19 ms to
6.9 ms median), and OpenMP's spinning workers steal the cores the rest of the process needs; so the workers wait
passively and their count is the process's CPU affinity, set once on import (chain.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from qdgrasp.platforms.kinematics.chain import PARALLEL_MIN, Chain, fk_jac

MAX_STEP = 0.5  # rad (or m) per joint and iteration: keeps the linearisation honest far from the target


@dataclass
class IKResult:
    """IK outcome; arrays have a leading batch axis for batched solves."""

    q: np.ndarray
    success: np.ndarray | bool
    position_error: np.ndarray | float
    orientation_error: np.ndarray | float
    iterations: np.ndarray | int


def restart_seeds(lower: np.ndarray, upper: np.ndarray, count: int, seed: int) -> np.ndarray:
    """The fixed random restart configurations tried in order by every target."""
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    lo, hi = np.where(lo < hi, lo, lower), np.where(lo < hi, hi, upper)
    return rng.uniform(lo, hi, size=(count, lower.size))


def local_offsets(n: int, count: int, seed: int, scale: float = 0.3) -> np.ndarray:
    """Fixed small perturbations tried around the seed before the global restarts: along a trajectory the solution
    nearest the previous waypoint's is the one wanted, and a far restart would read as a joint jump."""
    return np.random.default_rng(seed + 1).normal(0.0, scale, size=(count, n))


def solve(
    chain: Chain,
    T_targets: np.ndarray,
    q0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    params,
    seeds: np.ndarray,
    local: np.ndarray | None = None,
) -> IKResult:
    B, n = q0.shape
    local = np.zeros((0, n)) if local is None else local
    q = np.empty((B, n))
    ok = np.empty(B, np.bool_)
    ep, er = np.empty(B), np.empty(B)
    iters = np.empty(B, np.int64)
    (_solve_batch if B >= PARALLEL_MIN else _solve_batch_serial)(
        chain.placements,
        chain.axes,
        chain.revolute,
        chain.tcp,
        chain.T_W_B,
        np.ascontiguousarray(T_targets, dtype=float),
        np.ascontiguousarray(q0, dtype=float),
        np.ascontiguousarray(seeds, dtype=float),
        np.ascontiguousarray(local, dtype=float),
        lower,
        upper,
        params.position_tolerance,
        params.orientation_tolerance,
        params.max_iterations,
        params.damping,
        params.error_damping,
        q,
        ok,
        ep,
        er,
        iters,
    )
    return IKResult(q, ok, ep, er, iters)


@nb.njit(cache=True)
def rotation_log(R, out):
    """Rotation vector of a 3x3 rotation matrix, written to out (3,); accurate near 0 and near pi."""
    cos = (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0
    cos = min(1.0, max(-1.0, cos))
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    angle = np.arctan2(0.5 * np.sqrt(w0 * w0 + w1 * w1 + w2 * w2), cos)  # accurate at 0 and pi, unlike arccos
    if angle < 1e-6:
        f = 0.5 + angle * angle / 12.0
        out[0], out[1], out[2] = w0 * f, w1 * f, w2 * f
    elif angle < np.pi - 1e-2:
        f = angle / (2.0 * np.sin(angle))
        out[0], out[1], out[2] = w0 * f, w1 * f, w2 * f
    else:  # near pi w vanishes; use (R + R^T)/2 - cos I = (1 - cos) a a^T, sign from w
        one_minus = 1.0 - cos
        i = 0
        for k in range(1, 3):
            if R[k, k] > R[i, i]:
                i = k
        d = np.sqrt(max((R[i, i] - cos) * one_minus, 1e-300))
        a0 = ((R[0, i] + R[i, 0]) / 2.0 - (cos if i == 0 else 0.0)) / d
        a1 = ((R[1, i] + R[i, 1]) / 2.0 - (cos if i == 1 else 0.0)) / d
        a2 = ((R[2, i] + R[i, 2]) / 2.0 - (cos if i == 2 else 0.0)) / d
        if a0 * w0 + a1 * w1 + a2 * w2 < 0:
            a0, a1, a2 = -a0, -a1, -a2
        out[0], out[1], out[2] = a0 * angle, a1 * angle, a2 * angle


@nb.njit(cache=True)
def _pose_error(T, Tt, e, Rd, w):
    """e = [target - position; log(R_target R^T)]; Rd (3,3) and w (3,) are scratch."""
    for r in range(3):
        e[r] = Tt[r, 3] - T[r, 3]
    for r in range(3):
        for c in range(3):
            Rd[r, c] = Tt[r, 0] * T[c, 0] + Tt[r, 1] * T[c, 1] + Tt[r, 2] * T[c, 2]
    rotation_log(Rd, w)
    e[3], e[4], e[5] = w[0], w[1], w[2]


@nb.njit(cache=True)
def _dls(J, e, lam, free, dq, A, L, y):
    """dq = Jf^T (Jf Jf^T + lam I)^-1 e, with the columns of non-free joints zeroed (Cholesky of a 6x6); A, L (6,6)
    and y (6,) are scratch, allocated once per solve."""
    n = J.shape[1]
    for r in range(6):
        for c in range(r + 1):
            s = 0.0
            for k in range(n):
                if free[k]:
                    s += J[r, k] * J[c, k]
            A[r, c] = s
            A[c, r] = s
        A[r, r] += lam
    # Cholesky A = L L^T inline (LAPACK's call overhead is larger than this 6x6); only L's lower half is used
    for r in range(6):
        for c in range(r + 1):
            s = A[r, c]
            for k in range(c):
                s -= L[r, k] * L[c, k]
            L[r, c] = np.sqrt(s) if r == c else s / L[c, c]
    for r in range(6):
        s = e[r]
        for k in range(r):
            s -= L[r, k] * y[k]
        y[r] = s / L[r, r]
    for r in range(5, -1, -1):
        s = y[r]
        for k in range(r + 1, 6):
            s -= L[k, r] * y[k]
        y[r] = s / L[r, r]
    for k in range(n):
        s = 0.0
        if free[k]:
            for r in range(6):
                s += J[r, k] * y[r]
        dq[k] = s


@nb.njit(cache=True)
def _solve_one(
    placements,
    axes,
    revolute,
    tcp,
    T_W_B,
    Tt,
    q0,
    seeds,
    local,
    lower,
    upper,
    tol_p,
    tol_r,
    max_iter,
    damping,
    err_damping,
    q_out,
):
    """Returns (success, position error, orientation error, iterations); best iterate written to q_out."""
    n = q0.shape[0]
    T = np.empty((4, 4))
    J = np.empty((6, n))
    e = np.empty(6)
    dq = np.empty(n)
    q = np.empty(n)
    free = np.ones(n, np.bool_)
    A, L, y, Rd, w = np.empty((6, 6)), np.empty((6, 6)), np.empty(6), np.empty((3, 3)), np.empty(3)
    scratch = np.empty((2 * n + 7, 3))
    best = 1e300
    best_p, best_r = np.inf, np.inf
    total = 0
    n_local = local.shape[0]
    for attempt in range(1 + n_local + seeds.shape[0]):
        for k in range(n):
            if attempt == 0:
                v = q0[k]
            elif attempt <= n_local:
                v = q0[k] + local[attempt - 1, k]
            else:
                v = seeds[attempt - 1 - n_local, k]
            q[k] = min(upper[k], max(lower[k], v))
        for _ in range(max_iter):
            fk_jac(placements, axes, revolute, tcp, T_W_B, q, T, J, scratch)
            _pose_error(T, Tt, e, Rd, w)
            total += 1
            ep = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            er = np.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
            score = ep + 0.1 * er
            if score < best:
                best, best_p, best_r = score, ep, er
                q_out[:] = q
            if ep < tol_p and er < tol_r:
                return True, ep, er, total
            lam = damping + err_damping * (ep * ep + er * er)
            free[:] = True
            _dls(J, e, lam, free, dq, A, L, y)
            blocked = False
            for k in range(n):
                if q[k] + dq[k] < lower[k] or q[k] + dq[k] > upper[k]:
                    free[k] = False
                    blocked = True
            if blocked:
                _dls(J, e, lam, free, dq, A, L, y)
            m = 0.0
            for k in range(n):
                m = max(m, abs(dq[k]))
            scale = min(1.0, MAX_STEP / max(m, 1e-12))
            for k in range(n):
                q[k] = min(upper[k], max(lower[k], q[k] + scale * dq[k]))
    return False, best_p, best_r, total


def _batch(
    placements,
    axes,
    revolute,
    tcp,
    T_W_B,
    T_targets,
    q0,
    seeds,
    local,
    lower,
    upper,
    tol_p,
    tol_r,
    max_iter,
    damping,
    err_damping,
    q,
    ok,
    ep,
    er,
    iters,
):
    for b in nb.prange(T_targets.shape[0]):
        ok[b], ep[b], er[b], iters[b] = _solve_one(
            placements,
            axes,
            revolute,
            tcp,
            T_W_B,
            T_targets[b],
            q0[b],
            seeds,
            local,
            lower,
            upper,
            tol_p,
            tol_r,
            max_iter,
            damping,
            err_damping,
            q[b],
        )


_solve_batch = nb.njit(cache=True, parallel=True)(_batch)
_solve_batch_serial = nb.njit(cache=True)(_batch)
