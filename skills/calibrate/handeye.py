"""Solve the hand-eye problems: a world-fixed camera seeing a board carried by the arm (eye-to-hand, below), and a
camera carried by the arm seeing a board on the table (eye-in-hand, ``solve_eye_in_hand``).

Eye-to-hand: for every view i, the chain world -> gripper -> board equals world -> camera -> board:
``T_W_G[i] @ T_G_T = T_W_C @ T_C_T[i]``, with ``T_W_C`` (the camera) and ``T_G_T`` (the board on the gripper)
unknown. OpenCV's ``calibrateRobotWorldHandEye`` solves the same AX = ZB form for a camera on the gripper; swapping
the roles (its "camera" is our board, its "world" our camera) makes it solve ours. A least-squares refinement over
the board's corner reprojections follows, since the closed form weighs rotation and translation arbitrarily.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from qdgrasp.errors import QDGraspError

MIN_VIEWS = 4


class CalibrationError(QDGraspError):
    """The views cannot determine the camera pose (too few, too similar, or inconsistent)."""


@dataclass(frozen=True)
class HandEye:
    """The solution and how well it explains the views (RMS over views of the predicted vs seen board pose)."""

    T_W_C: np.ndarray
    T_G_T: np.ndarray
    residual_mm: float
    residual_deg: float
    views: int


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _matrix(x: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
    T[:3, 3] = x[3:]
    return T


def _vector(T: np.ndarray) -> np.ndarray:
    return np.r_[Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]]


def residuals(T_W_C: np.ndarray, T_G_T: np.ndarray, T_W_G, T_C_T) -> tuple[np.ndarray, np.ndarray]:
    """Per view: translation (m) and rotation (rad) between the board pose predicted through the arm and the one
    the camera saw."""
    dt, dr = [], []
    inv_C = _inv(T_W_C)
    for A, B in zip(T_W_G, T_C_T, strict=True):
        E = _inv(B) @ inv_C @ A @ T_G_T
        dt.append(np.linalg.norm(E[:3, 3]))
        dr.append(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))
    return np.array(dt), np.array(dr)


def solve_eye_to_hand(T_W_G, T_C_T, points: np.ndarray | None = None) -> HandEye:
    """``T_W_G``: gripper poses (from the arm's forward kinematics), ``T_C_T``: board poses seen by the camera,
    paired. ``points`` (k,3): the board's corners in its own frame, for the reprojection-free refinement (the
    board's pose error at these points in the camera frame; default: a 0.2 m square)."""
    T_W_G = [np.asarray(T, float) for T in T_W_G]
    T_C_T = [np.asarray(T, float) for T in T_C_T]
    if len(T_W_G) != len(T_C_T):
        raise CalibrationError(f"{len(T_W_G)} arm poses but {len(T_C_T)} board poses: they must be paired")
    if len(T_W_G) < MIN_VIEWS:
        raise CalibrationError(f"{len(T_W_G)} views: at least {MIN_VIEWS} with different orientations are needed")
    rotations = np.stack([T[:3, :3] for T in T_W_G])
    spread = max(np.linalg.norm(Rotation.from_matrix(R.T @ rotations[0]).as_rotvec()) for R in rotations)
    if spread < np.radians(5):
        raise CalibrationError(
            f"the gripper turned only {np.degrees(spread):.1f} deg between views: the camera position is not "
            "determined; use views at orientations at least 10 deg apart"
        )
    board_to_cam = [_inv(B) for B in T_C_T]  # OpenCV's "world2cam": our board's view of the camera
    base_to_gripper = [_inv(A) for A in T_W_G]
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
        [T[:3, :3] for T in board_to_cam],
        [T[:3, 3:4] for T in board_to_cam],
        [T[:3, :3] for T in base_to_gripper],
        [T[:3, 3:4] for T in base_to_gripper],
    )
    T_C_W = np.eye(4)
    T_C_W[:3, :3], T_C_W[:3, 3] = R_bw, np.ravel(t_bw)
    T_T_G = np.eye(4)
    T_T_G[:3, :3], T_T_G[:3, 3] = R_gc, np.ravel(t_gc)
    X, Y = _refine(_inv(T_C_W), _inv(T_T_G), T_W_G, T_C_T, points)
    dt, dr = residuals(X, Y, T_W_G, T_C_T)
    return HandEye(X, Y, 1e3 * float(np.sqrt(np.mean(dt**2))), float(np.degrees(np.sqrt(np.mean(dr**2)))), len(T_W_G))


def _refine(X0, Y0, T_W_G, T_C_T, points):
    """Least squares on the board's points in the camera frame: predicted through the arm vs seen."""
    if points is None:
        points = np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0.2, 0.2, 0]], float)
    P = np.c_[points, np.ones(len(points))].T

    def error(x):
        X, Y = _matrix(x[:6]), _matrix(x[6:])
        inv_X = _inv(X)
        return np.concatenate([((inv_X @ A @ Y - B) @ P)[:3].ravel() for A, B in zip(T_W_G, T_C_T, strict=True)])

    sol = least_squares(error, np.r_[_vector(X0), _vector(Y0)], loss="soft_l1", f_scale=0.005)
    return _matrix(sol.x[:6]), _matrix(sol.x[6:])


@dataclass(frozen=True)
class EyeInHand:
    """A wrist camera's solution: the camera on its link ``T_L_C``, the board on the table ``T_W_T`` (a by-product),
    and the residual (RMS over views of the predicted vs seen board pose)."""

    T_L_C: np.ndarray
    T_W_T: np.ndarray
    residual_mm: float
    residual_deg: float
    views: int


HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


def _check_views(T_W_L, T_C_T) -> tuple[list[np.ndarray], list[np.ndarray]]:
    A = [np.asarray(T, float) for T in T_W_L]
    B = [np.asarray(T, float) for T in T_C_T]
    if len(A) != len(B):
        raise CalibrationError(f"{len(A)} arm poses but {len(B)} board poses: they must be paired")
    if len(A) < MIN_VIEWS:
        raise CalibrationError(f"{len(A)} views: at least {MIN_VIEWS} with different orientations are needed")
    spread = max(np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ A[0][:3, :3]).as_rotvec()) for T in A)
    if spread < np.radians(5):
        raise CalibrationError(
            f"the arm turned only {np.degrees(spread):.1f} deg between views: the camera pose is not determined; "
            "use views at orientations at least 10 deg apart"
        )
    return A, B


def hand_eye(T_W_L, T_C_T, method: str = "park") -> np.ndarray:
    """OpenCV's ``calibrateHandEye`` (AX = XB) alone: ``T_L_C`` from paired link poses and board poses."""
    A, B = _check_views(T_W_L, T_C_T)
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in A],
        [T[:3, 3:4] for T in A],
        [T[:3, :3] for T in B],
        [T[:3, 3:4] for T in B],
        method=HAND_EYE_METHODS[method],
    )
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, np.ravel(t)
    return X


def eye_in_hand_residuals(T_L_C, T_W_T, T_W_L, T_C_T) -> tuple[np.ndarray, np.ndarray]:
    """Per view: translation (m) and rotation (rad) between the board pose predicted through the arm and the one
    the camera saw."""
    dt, dr = [], []
    for A, B in zip(T_W_L, T_C_T, strict=True):
        E = _inv(B) @ _inv(T_L_C) @ _inv(A) @ T_W_T
        dt.append(np.linalg.norm(E[:3, 3]))
        dr.append(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))
    return np.array(dt), np.array(dr)


def solve_eye_in_hand(T_W_L, T_C_T, points: np.ndarray | None = None, method: str = "park") -> EyeInHand:
    """The wrist camera: for every view i, ``T_W_L[i] @ T_L_C @ T_C_T[i] = T_W_T`` with the camera on its link
    ``T_L_C`` and the board on the table ``T_W_T`` unknown. OpenCV's ``calibrateHandEye`` (``method``) gives the
    start, the board follows as the mean of its per-view estimates, and a least-squares refinement over the board's
    points in the camera frame (``points``, as ``solve_eye_to_hand``) weighs every view's evidence alike."""
    A, B = _check_views(T_W_L, T_C_T)
    X0 = hand_eye(A, B, method)
    Z0 = _mean_pose([T @ X0 @ S for T, S in zip(A, B, strict=True)])
    if points is None:
        points = np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0.2, 0.2, 0]], float)
    P = np.c_[points, np.ones(len(points))].T

    def error(x):
        inv_X, Z = _inv(_matrix(x[:6])), _matrix(x[6:])
        return np.concatenate([((inv_X @ _inv(T) @ Z - S) @ P)[:3].ravel() for T, S in zip(A, B, strict=True)])

    sol = least_squares(error, np.r_[_vector(X0), _vector(Z0)], loss="soft_l1", f_scale=0.005)
    X, Z = _matrix(sol.x[:6]), _matrix(sol.x[6:])
    dt, dr = eye_in_hand_residuals(X, Z, A, B)
    return EyeInHand(X, Z, 1e3 * float(np.sqrt(np.mean(dt**2))), float(np.degrees(np.sqrt(np.mean(dr**2)))), len(A))


def _mean_pose(Ts: list[np.ndarray]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(np.stack([M[:3, :3] for M in Ts])).mean().as_matrix()
    T[:3, 3] = np.mean([M[:3, 3] for M in Ts], axis=0)
    return T
