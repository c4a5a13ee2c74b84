"""Arm poses for calibration: the board in the camera's view, facing it (a board on the flange before a fixed camera,
``calibration_poses``, or a wrist camera above a board on the table, ``wrist_poses``), at diverse orientations,
every pose reachable within the joint limits and free of collision with the robot itself and the table.

Poses are drawn around the camera's approximate pose (the configured ``T_W_C``: a tape-measure guess is enough),
so the views do not depend on the answer.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.platforms.config import Camera
from qdgrasp.skills.calibrate.board import Board
from qdgrasp.skills.calibrate.handeye import CalibrationError

DEPTH = (0.45, 0.8)  # m from the camera: far enough to see the whole board, near enough for its corners
TILT = np.radians(30)  # board normal off the line of sight, at most
ROLL = np.radians(70)  # board turned about its normal, at most
MARGIN_PX = 15  # the board's corners this far inside the image
ABOVE_TABLE = 0.2  # m: the board's centre above the table (the board itself is not in the planning scene)


def _look_at(normal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A rotation whose z is ``normal``, turned about it by up to ``ROLL``."""
    z = normal / np.linalg.norm(normal)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.c_[x, np.cross(z, x), z]
    return R @ Rotation.from_rotvec([0, 0, rng.uniform(-ROLL, ROLL)]).as_matrix()


def _tilted(direction: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    axis = np.cross(direction, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    return Rotation.from_rotvec(axis * rng.uniform(0, TILT)).apply(direction)


def board_in_view(camera: Camera, T_W_C: np.ndarray, T_W_plate: np.ndarray, board: Board) -> bool:
    """Whether the plate's four corners project inside the image (with a margin) and its face is towards the
    camera."""
    w, h = board.size
    corners = T_W_plate @ np.array([[sx * w / 2, sy * h / 2, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)]).T
    in_cam = np.linalg.inv(T_W_C) @ corners
    if np.any(in_cam[2] <= 0.05):
        return False
    u = camera.fx * in_cam[0] / in_cam[2] + camera.cx
    v = camera.fy * in_cam[1] / in_cam[2] + camera.cy
    inside = (u > MARGIN_PX) & (u < camera.width - MARGIN_PX) & (v > MARGIN_PX) & (v < camera.height - MARGIN_PX)
    facing = np.dot(T_W_plate[:3, 2], T_W_C[:3, 3] - T_W_plate[:3, 3]) > 0
    return bool(inside.all() and facing)


def calibration_poses(
    platform,
    camera: Camera,
    board: Board,
    T_G_plate: np.ndarray,
    count: int,
    *,
    T_W_C: np.ndarray | None = None,
    table_height: float = 0.0,
    seed: int = 0,
    attempts: int = 4000,
) -> list[np.ndarray]:
    """``count`` joint configurations, ordered for short moves between them, each showing the plate (fixed at
    ``T_G_plate`` on the TCP) to ``camera`` (approximately at ``T_W_C``, default the configured pose)."""
    rng = np.random.default_rng(seed)
    T_W_C = camera.T_W_C.matrix() if T_W_C is None else np.asarray(T_W_C, float)
    kin = platform.kinematics()
    checker = platform.collision()
    checker.add_table(table_height)
    inv_mount = np.linalg.inv(T_G_plate)
    found: list[np.ndarray] = []
    for _ in range(attempts):
        if len(found) == count:
            break
        u = rng.uniform(0.3, 0.7) * camera.width
        v = rng.uniform(0.3, 0.7) * camera.height
        ray = np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
        p = T_W_C[:3, :3] @ (ray * rng.uniform(*DEPTH)) + T_W_C[:3, 3]
        if p[2] < table_height + ABOVE_TABLE:
            continue
        to_camera = (T_W_C[:3, 3] - p) / np.linalg.norm(T_W_C[:3, 3] - p)
        T_W_plate = np.eye(4)
        T_W_plate[:3, :3] = _look_at(_tilted(to_camera, rng), rng)
        T_W_plate[:3, 3] = p
        if not board_in_view(camera, T_W_C, T_W_plate, board):
            continue
        start = found[-1] if found else platform.home
        res = kin.ik(T_W_plate @ inv_mount, q0=start, restarts=8)
        if not res.success or checker.in_collision(res.q):
            continue
        if any(np.max(np.abs(res.q - q)) < 0.15 for q in found):
            continue  # nearly the same view twice adds nothing
        found.append(res.q)
    if len(found) < count:
        raise CalibrationError(
            f"found {len(found)} of {count} reachable, collision-free poses showing the board to the camera in "
            f"{attempts} tries: is the camera's approximate T_W_C right, and the work area in front of it reachable?"
        )
    return _short_tour(found, platform.home)


def _short_tour(qs: list[np.ndarray], start: np.ndarray) -> list[np.ndarray]:
    """Greedy nearest neighbour from ``start``: shorter moves between views."""
    left, tour, q = list(qs), [], start
    while left:
        i = int(np.argmin([np.max(np.abs(c - q)) for c in left]))
        q = left.pop(i)
        tour.append(q)
    return tour


WRIST_DEPTH = (0.3, 0.55)  # m from a wrist camera to the board on the table
WRIST_TILT = np.radians(35)  # the line of sight off the board's normal, at most


def wrist_poses(
    platform,
    camera: Camera,
    board: Board,
    T_W_plate: np.ndarray,
    T_tcp_C: np.ndarray,
    count: int,
    *,
    table_height: float = 0.0,
    seed: int = 0,
    attempts: int = 4000,
) -> list[np.ndarray]:
    """``count`` joint configurations, ordered for short moves, each putting a wrist camera (approximately at
    ``T_tcp_C`` in the TCP frame) above the board's plate lying at ``T_W_plate``, looking down at it from up to
    ``WRIST_TILT`` off its normal, the whole board in the image."""
    rng = np.random.default_rng(seed)
    kin = platform.kinematics()
    checker = platform.collision()
    checker.add_table(table_height)
    inv_cam = np.linalg.inv(T_tcp_C)
    up = T_W_plate[:3, 2]
    found: list[np.ndarray] = []
    for _ in range(attempts):
        if len(found) == count:
            break
        aim = T_W_plate @ np.r_[rng.uniform(-0.03, 0.03, 2), 0.0, 1.0]
        axis = np.cross(up, rng.normal(size=3))
        direction = Rotation.from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0, WRIST_TILT)).apply(up)
        eye = aim[:3] + direction * rng.uniform(*WRIST_DEPTH)
        T_W_C = np.eye(4)
        z = (aim[:3] - eye) / np.linalg.norm(aim[:3] - eye)
        x = np.cross(z, rng.normal(size=3))  # any roll about the line of sight
        x /= np.linalg.norm(x)
        T_W_C[:3, :3] = np.c_[x, np.cross(z, x), z]
        T_W_C[:3, 3] = eye
        if not board_in_view(camera, T_W_C, T_W_plate, board):
            continue
        start = found[-1] if found else platform.home
        res = kin.ik(T_W_C @ inv_cam, q0=start, restarts=8)
        if not res.success or checker.in_collision(res.q):
            continue
        if any(np.max(np.abs(res.q - q)) < 0.15 for q in found):
            continue
        found.append(res.q)
    if len(found) < count:
        raise CalibrationError(
            f"found {len(found)} of {count} reachable, collision-free poses showing the board on the table to the "
            f"wrist camera in {attempts} tries: is the board within reach, and the camera's T_L_C roughly right?"
        )
    return _short_tour(found, platform.home)
