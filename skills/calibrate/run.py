"""Calibrate a world-fixed camera: move the arm through the views, pair each arm pose with the board's pose seen
by the camera, solve, report, and (on request) write the result into the platform's ``platform.yaml``.

``calibrate`` runs on any driver and frame source (a real arm and camera, or the simulation); ``calibrate_in_sim``
builds the simulated set-up: the board on the simulated flange, the platform's camera rendering it with its noise.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from datetime import date
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.errors import ConfigError
from qdgrasp.skills.calibrate.board import Board, BoardView, detect
from qdgrasp.skills.calibrate.handeye import CalibrationError, HandEye, solve_eye_to_hand
from qdgrasp.skills.calibrate.views import calibration_poses

PLATE_OFFSET = 0.02  # m: the board's face this far beyond the TCP, along its approach axis (clear of the fingers)
SCALE = 0.3  # fraction of the joint limits for the moves between views
SIM_MOTION_TIMEOUT = 300.0  # s per move in simulation: a loaded machine steps the physics slower than real time


def default_mount(offset: float = PLATE_OFFSET) -> np.ndarray:
    """The board's plate in the TCP frame: facing out along the TCP's z, ``offset`` beyond it."""
    T = np.eye(4)
    T[2, 3] = offset
    return T


def pose_change(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """How far pose ``B`` is from ``A``: (mm, deg)."""
    d = np.linalg.inv(A) @ B
    return 1e3 * float(np.linalg.norm(d[:3, 3])), float(
        np.degrees(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))
    )


def _plain(value):
    """``value`` with its arrays as nested lists, for JSON."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


class Report:
    """What both calibrations report: the result's change from the prior, a summary line and a JSON record (the
    result's fields, then the prior and the views). A dataclass with ``platform``, ``camera``, ``result``,
    ``skipped`` and a ``prior`` pose; ``label`` names the camera's kind, ``key`` the field the result is written to."""

    label = "camera"
    key = ""

    @property
    def prior(self) -> np.ndarray:
        return getattr(self, f"prior_{self.key}")

    @property
    def pose(self) -> np.ndarray:
        return getattr(self.result, self.key)

    def change(self) -> tuple[float, float]:
        """How far the result is from the prior: (mm, deg)."""
        return pose_change(self.prior, self.pose)

    def summary(self) -> str:
        mm, deg = self.change()
        r = self.result
        return (
            f"{self.platform} {self.label} '{self.camera}': {r.views} views ({len(self.skipped)} skipped), residual "
            f"{r.residual_mm:.2f} mm / {r.residual_deg:.3f} deg; {mm:.1f} mm / {deg:.2f} deg from the configured pose"
        )

    def to_json(self) -> dict:
        record = _plain(asdict(self))
        return {"platform": record.pop("platform"), "camera": record.pop("camera"), **record.pop("result"), **record}


@dataclass
class Calibration(Report):
    """A finished calibration: the result, the prior it started from, and every view used or skipped."""

    platform: str
    camera: str
    result: HandEye
    prior_T_W_C: np.ndarray
    used: int
    skipped: list[str] = field(default_factory=list)
    T_W_G: list[np.ndarray] = field(default_factory=list)  # the arm's TCP at each view used (forward kinematics)
    T_C_T: list[np.ndarray] = field(default_factory=list)  # the board seen at each view used
    key = "T_W_C"  # the field of the camera the result is written to


def calibrate(
    platform,
    driver,
    read_frame,
    camera: str,
    *,
    views: int = 15,
    board: Board | None = None,
    mount: np.ndarray | None = None,
    prior_T_W_C: np.ndarray | None = None,
    table_height: float = 0.0,
    seed: int = 0,
    progress=None,
    motion_timeout: float | None = None,
) -> Calibration:
    """Move ``driver``'s arm through ``views`` planned poses, read a frame (``read_frame()``) at each, solve.

    ``mount``: the board's plate on the TCP (default ``default_mount()``; only used to choose the views, the exact
    mount is solved for). ``prior_T_W_C``: where the camera roughly is (default: the configured pose)."""

    cam = camera_config(platform, camera)
    if cam.on_link:
        raise ConfigError(f"camera '{camera}' rides on link '{cam.link}': calibrate it with skills.calibrate.wrist")
    board = Board() if board is None else board
    prior = cam.T_W_C.matrix() if prior_T_W_C is None else np.asarray(prior_T_W_C, float)
    mount = default_mount() if mount is None else np.asarray(mount, float)
    targets = calibration_poses(platform, cam, board, mount, views, T_W_C=prior, table_height=table_height, seed=seed)
    arm, seen, skipped = collect_views(
        platform, driver, read_frame, board, targets, table_height, seed, progress, motion_timeout
    )
    w, h = board.size
    corners = np.array([[0, 0, 0], [w, 0, 0], [0, h, 0], [w, h, 0]], float)
    result = solve_eye_to_hand(arm, seen, corners)
    return Calibration(platform.name, camera, result, prior, len(arm), skipped, arm, seen)


def collect_views(
    platform, driver, read_frame, board: Board, targets, table_height: float, seed: int, progress, motion_timeout=None
):
    """Move through ``targets`` (joint configurations) on collision-free paths; at each, read a frame and look for
    the board. Returns the TCP poses (forward kinematics of the measured joints), the board poses seen, and why
    views were skipped; too few views seen is a CalibrationError. ``motion_timeout``: s per move (default: the
    driver's, the motion's duration and a margin)."""
    from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

    kin = platform.kinematics()
    checker = platform.collision()
    checker.add_table(table_height)
    arm, seen, skipped = [], [], []
    for i, goal in enumerate(targets):
        q = driver.read_state().q
        try:
            traj = plan_approach(checker, q, goal, scale=SCALE, seed=seed + i)
            driver.execute(traj, blocking=True, timeout=motion_timeout)
        except PlanningError as e:
            skipped.append(f"view {i + 1}: no collision-free motion ({e})")
            continue
        state = driver.read_state()
        frame = read_frame()
        view: BoardView | None = detect(board, frame.rgb, frame.K)
        if view is None:
            skipped.append(f"view {i + 1}: board not detected (occluded or too oblique)")
        else:
            arm.append(kin.fk(state.q))
            seen.append(view.T_C_T)
        if progress:
            progress(f"view {i + 1}/{len(targets)}: " + ("board seen" if view else "board not seen"))
    if len(arm) < len(targets) // 2:
        raise CalibrationError(f"only {len(arm)} of {len(targets)} views saw the board: {'; '.join(skipped)}")
    return arm, seen, skipped


def calibrate_in_sim(platform, camera: str, *, seed: int = 0, **kwargs) -> Calibration:
    """``calibrate`` in the pybullet world: the board on the simulated TCP, clear of the hand (``PLATE_OFFSET``
    beyond its farthest link along the TCP's z, unless ``mount`` is given), the platform's camera (and its depth
    noise) rendering it from its configured pose, which is the truth the result can be compared with."""
    from qdgrasp.sim.camera import SimCamera
    from qdgrasp.sim.plate import Plate, extent_along_z
    from qdgrasp.sim.sim_driver import SimDriver
    from qdgrasp.sim.world import World

    camera_config(platform, camera)
    board: Board = kwargs.get("board") or Board()
    tcp = platform.config.arm.tcp
    with World(platform, seed=seed) as world:
        if kwargs.get("mount") is None:
            hand = platform.collision().gripper_links()
            kwargs["mount"] = default_mount(extent_along_z(world, hand, world.tcp_pose()) + PLATE_OFFSET)
        mount = kwargs["mount"]
        plate = Plate(world, board.image(), board.size, tcp.link, tcp.offset.matrix() @ mount)
        source = SimCamera(world, camera)

        def read_frame():
            plate.follow()
            return source.read()

        kwargs.setdefault("motion_timeout", SIM_MOTION_TIMEOUT)
        with SimDriver(platform, world) as driver:
            return calibrate(platform, driver, read_frame, camera, seed=seed, **kwargs)


def camera_config(platform, name: str):
    cams = platform.config.cameras
    if name not in cams:
        raise ConfigError(f"platform '{platform.name}' has no camera '{name}'; cameras: {sorted(cams) or 'none'}")
    return cams[name]


def write_result(platform, calibration) -> Path:
    """Write a calibration's pose into the platform's ``platform.yaml``: a world-fixed camera's ``T_W_C``, a wrist
    camera's ``T_L_C`` (``wrist.WristCalibration``), with the residual, the date (and the board found) noted."""
    r = calibration.result
    note = f"hand-eye {date.today().isoformat()}: {r.views} views, residual {r.residual_mm:.1f} mm"
    note += f" / {r.residual_deg:.2f} deg" + getattr(calibration, "note", "")
    return write_pose(platform, calibration.camera, calibration.key, calibration.pose, note)


def write_pose(platform, camera: str, key: str, T: np.ndarray, note: str) -> Path:
    """Replace ``cameras.<camera>.<key>`` (a one-line flow mapping, as the template writes it) by ``T`` and put
    ``note`` in a comment on that line (replacing an earlier one)."""
    path = platform.folder / "platform.yaml"
    line = platform.lines.line(["cameras", camera, key])
    lines = path.read_text().splitlines(keepends=True)
    xyz = ", ".join(f"{v:.4f}" for v in T[:3, 3])
    quat = ", ".join(f"{v:.6f}" for v in Rotation.from_matrix(T[:3, :3]).as_quat())
    new = f"{key}: {{xyz: [{xyz}], quat: [{quat}]}}"
    pattern = re.compile(key + r":\s*\{[^{}]*\}")
    if line is None or not pattern.search(lines[line - 1]):
        raise ConfigError(
            f"{path}: cameras.{camera}.{key} is not a one-line {{xyz: ..., quat: ...}} mapping; "
            f"replace it by hand with: {new}"
        )
    text = pattern.sub(lambda _: new, lines[line - 1].rstrip("\n"), count=1)
    text = re.sub(r"\s*# hand-eye .*$", "", text)
    lines[line - 1] = f"{text}  # {note}\n"
    path.write_text("".join(lines))
    return path


def save(calibration: Calibration, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "calibration.json"
    out.write_text(json.dumps(calibration.to_json(), indent=1))
    return out
