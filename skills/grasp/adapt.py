"""Rigid adaptation of repertoire trajectories to a perceived object pose (the paper's eq. 3), vectorised.

``T_W_Er = T_W_C . T_C_O . inv(T_W_Osim) . T_W_Es`` for every waypoint: the grasp expressed in the object frame is
preserved. For symmetric objects the perceived pose is first replaced by its symmetry-equivalent pose nearest to the
one the repertoire was trained at, so a can seen upside-down is grasped as trained.
"""

from __future__ import annotations

import numpy as np

from qdgrasp.errors import QDGraspError


class AdaptError(QDGraspError, ValueError):
    """An object pose or a trajectory that cannot be adapted (NaN, not a rigid transform, empty)."""


def check_transforms(T: np.ndarray, what: str, tol: float = 1e-6) -> np.ndarray:
    """``T`` (...,4,4) as float, or an AdaptError naming ``what`` and the problem."""
    T = np.asarray(T, dtype=float)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise AdaptError(f"{what}: expected 4x4 transforms, found shape {T.shape}")
    if T.size == 0:
        raise AdaptError(f"{what}: empty")
    if not np.all(np.isfinite(T)):
        raise AdaptError(f"{what}: contains NaN or inf")
    R = T[..., :3, :3]
    if np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() > tol or np.abs(np.linalg.det(R) - 1).max() > tol:
        raise AdaptError(f"{what}: rotation part is not orthonormal")
    if np.abs(T[..., 3, :] - [0, 0, 0, 1]).max() > tol:
        raise AdaptError(f"{what}: last row must be [0, 0, 0, 1]")
    return T


def check_object_pose(
    T_W_O: np.ndarray, table_height: float = 0.0, tolerance: float = 0.02, com_O: np.ndarray | None = None
) -> np.ndarray:
    """Refuse an object pose whose centre of mass ``com_O`` (object frame; default its origin) lies more than
    ``tolerance`` below the table top (a perception error). The centre, not the origin: a mesh's origin can lie
    outside the object (the YCB soup can's is 8 cm off its axis), under the table for a lying can rolled about its
    axis, a pose as right as any other."""
    T = check_transforms(T_W_O, "T_W_O")
    c = np.zeros(3) if com_O is None else np.asarray(com_O, float)
    z = T[..., 2, :3] @ c + T[..., 2, 3]
    if np.any(z < table_height - tolerance):
        raise AdaptError(
            f"object pose is under the table (its centre at z = {float(np.min(z)):.3f} m, table top at "
            f"{table_height:.3f} m): re-detect the object"
        )
    return T


def object_in_world(T_W_C: np.ndarray, T_C_O: np.ndarray) -> np.ndarray:
    """``T_W_O`` from the camera extrinsic and the perceived pose (the first half of eq. 3)."""
    return check_transforms(T_W_C, "T_W_C") @ check_transforms(T_C_O, "T_C_O")


def nearest_symmetric(T_W_O: np.ndarray, symmetries: np.ndarray, T_W_Osim: np.ndarray) -> np.ndarray:
    """Among ``T_W_O . S`` for the symmetry transforms ``S = T_O_O'`` (n,4,4), the one whose rotation is closest to
    ``T_W_Osim``'s (per pose for a batch (P,4,4))."""
    T_W_O = check_transforms(T_W_O, "T_W_O")
    cand = T_W_O[..., None, :, :] @ symmetries  # (...,n,4,4)
    R_rel = np.swapaxes(cand[..., :3, :3], -1, -2) @ T_W_Osim[:3, :3]
    cos = (np.trace(R_rel, axis1=-2, axis2=-1) - 1) / 2
    best = np.argmax(cos, axis=-1)
    return np.take_along_axis(cand, best[..., None, None, None], axis=-3)[..., 0, :, :]


def adapt(tcp_poses: np.ndarray, T_W_Osim: np.ndarray, T_W_O: np.ndarray) -> np.ndarray:
    """Adapt waypoints ``tcp_poses`` (...,M,4,4) recorded at ``T_W_Osim`` to object poses ``T_W_O`` (P,4,4) or (4,4).

    Returns (P, ..., M, 4, 4) for a batch of poses, or (..., M, 4, 4) for one.
    """
    tcp_poses = check_transforms(tcp_poses, "trajectory")
    T_W_Osim = check_transforms(T_W_Osim, "T_W_Osim")
    T_W_O = check_transforms(T_W_O, "T_W_O")
    delta = T_W_O @ np.linalg.inv(T_W_Osim)  # (P,4,4) or (4,4): maps the simulated object onto the real one
    if delta.ndim == 2:
        return delta @ tcp_poses
    # one (4P x 4) @ (4 x 4K) product instead of P*K small ones: ~10x faster for a grid of poses
    P, K = delta.shape[0], int(np.prod(tcp_poses.shape[:-2]))
    cols = tcp_poses.reshape(K, 4, 4).transpose(1, 0, 2).reshape(4, 4 * K)
    out = (delta.reshape(4 * P, 4) @ cols).reshape(P, 4, K, 4).transpose(0, 2, 1, 3)
    return np.ascontiguousarray(out).reshape(P, *tcp_poses.shape)
