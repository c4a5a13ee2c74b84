"""Calibrate a wrist camera (eye-in-hand): a ChArUco board lies on the table, the arm moves the camera through views
looking down at it, and ``T_L_C`` (the camera on its link) follows from the link poses and the board poses seen;
the board's pose on the table comes out as a by-product.

``calibrate_wrist`` runs on any driver and frame source; ``calibrate_wrist_in_sim`` builds the simulated set-up: the
board rendered on the simulated table, the wrist camera rendering from its link's pose at each capture with its
noise, the configured ``T_L_C`` the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from qdgrasp.errors import ConfigError
from qdgrasp.skills.calibrate.board import Board
from qdgrasp.skills.calibrate.handeye import CalibrationError, EyeInHand, solve_eye_in_hand
from qdgrasp.skills.calibrate.run import SIM_MOTION_TIMEOUT, Report, camera_config, collect_views
from qdgrasp.skills.calibrate.views import wrist_poses

BOARD_LIFT = 0.002  # m: the printed board's face above the table top


def board_on_table(platform, table_height: float = 0.0) -> np.ndarray:
    """Where the board lies by default: flat, face up, at the training scene's object position."""
    T = np.eye(4)
    T[:2, 3] = platform.config.training.object_xy
    T[2, 3] = table_height + BOARD_LIFT
    return T


def link_in_tcp(platform, link: str) -> np.ndarray:
    """``T_tcp_L``: the camera's link in the TCP frame. The link must be rigidly fixed to the TCP (after the arm's
    last joint), else the views could not be planned from the TCP alone."""
    from qdgrasp.platforms.kinematics.pinocchio_backend import shared_arm

    model, tcp_id, _ = shared_arm(platform)
    if not model.existFrame(link):
        raise ConfigError(f"platform '{platform.name}': no link '{link}' in the arm's model")
    fid = model.getFrameId(link)
    if model.frames[fid].parentJoint != model.frames[tcp_id].parentJoint:
        raise CalibrationError(f"link '{link}' moves relative to the TCP: mount the wrist camera after the last joint")
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return np.linalg.inv(data.oMf[tcp_id].homogeneous) @ data.oMf[fid].homogeneous


@dataclass
class WristCalibration(Report):
    """A finished eye-in-hand calibration: the result, the prior it started from, every view used or skipped."""

    platform: str
    camera: str
    result: EyeInHand
    prior_T_L_C: np.ndarray
    used: int
    skipped: list[str] = field(default_factory=list)
    T_W_L: list[np.ndarray] = field(default_factory=list)  # the camera's link at each view used
    T_C_T: list[np.ndarray] = field(default_factory=list)  # the board seen at each view used
    key = "T_L_C"
    label = "wrist camera"

    @property
    def note(self) -> str:
        """The by-product, for the line written into platform.yaml: where the board was found."""
        return "; board corner at [" + ", ".join(f"{v:.3f}" for v in self.result.T_W_T[:3, 3]) + "]"


def calibrate_wrist(
    platform,
    driver,
    read_frame,
    camera: str,
    *,
    views: int = 15,
    board: Board | None = None,
    T_W_plate: np.ndarray | None = None,
    prior_T_L_C: np.ndarray | None = None,
    table_height: float = 0.0,
    seed: int = 0,
    progress=None,
    motion_timeout: float | None = None,
) -> WristCalibration:
    """Move ``driver``'s arm through ``views`` poses that show the board (lying at about ``T_W_plate``, default
    ``board_on_table``) to the wrist camera (at about ``prior_T_L_C`` on its link, default the configured pose),
    read a frame at each, solve."""
    cam = camera_config(platform, camera)
    if not cam.on_link:
        raise ConfigError(f"camera '{camera}' is fixed in the world: calibrate it with skills.calibrate.run")
    board = Board() if board is None else board
    prior = cam.T_L_C.matrix() if prior_T_L_C is None else np.asarray(prior_T_L_C, float)
    plate = board_on_table(platform, table_height) if T_W_plate is None else np.asarray(T_W_plate, float)
    T_tcp_L = link_in_tcp(platform, cam.link)
    targets = wrist_poses(platform, cam, board, plate, T_tcp_L @ prior, views, table_height=table_height, seed=seed)
    tcp, seen, skipped = collect_views(
        platform, driver, read_frame, board, targets, table_height, seed, progress, motion_timeout
    )
    links = [T @ T_tcp_L for T in tcp]
    w, h = board.size
    corners = np.array([[0, 0, 0], [w, 0, 0], [0, h, 0], [w, h, 0]], float)
    result = solve_eye_in_hand(links, seen, corners)
    return WristCalibration(platform.name, camera, result, prior, len(links), skipped, links, seen)


def calibrate_wrist_in_sim(platform, camera: str, *, seed: int = 0, **kwargs) -> WristCalibration:
    """``calibrate_wrist`` in the pybullet world: the board on the table (at ``kwargs['T_W_plate']``, default
    ``board_on_table``), the wrist camera rendering from its link's pose at each capture (with its depth noise)."""
    from qdgrasp.sim.camera import SimCamera
    from qdgrasp.sim.plate import Plate
    from qdgrasp.sim.sim_driver import SimDriver
    from qdgrasp.sim.world import World

    camera_config(platform, camera)
    board: Board = kwargs.get("board") or Board()
    with World(platform, seed=seed) as world:
        kwargs.setdefault("T_W_plate", board_on_table(platform, world.table_height))
        Plate(world, board.image(), board.size, None, kwargs["T_W_plate"])
        source = SimCamera(world, camera)
        kwargs.setdefault("motion_timeout", SIM_MOTION_TIMEOUT)
        with SimDriver(platform, world) as driver:
            return calibrate_wrist(
                platform, driver, source.read, camera, seed=seed, table_height=world.table_height, **kwargs
            )
