"""Wrist cameras: the ``link`` / ``T_L_C`` mount in platform.yaml (errors with file and line), the simulated camera
rendering from its link's pose at capture, and eye-in-hand calibration (the solver on synthetic poses; the whole
procedure in simulation with D435 noise: error <= 5 mm and 0.5 deg against the simulator's truth)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qdgrasp.errors import ConfigError
from qdgrasp.platforms import load_platform
from qdgrasp.skills.calibrate.handeye import CalibrationError, hand_eye, solve_eye_in_hand

# a wrist camera for each TCP link the test knows how to mount one on: (link, T_L_C), beside the hand looking along
# its approach; the shipped platform files keep their own cameras
MOUNTS = {
    "panda_hand": ("panda_hand", "{xyz: [0.06, 0.0, 0.03], rpy: [0.0, 0.0, 1.5708]}"),
    "sih_palm": ("tool0", "{xyz: [0.0, -0.09, 0.03], rpy: [0.02, -0.03, 0.0]}"),
}


def _T(rotvec, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = xyz
    return T


def _error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(A) @ B
    return 1e3 * np.linalg.norm(d[:3, 3]), np.degrees(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))


def _with_camera(source, tmp_path, entry: str):
    """A copy of ``source``'s folder whose platform.yaml has one more camera, ``wrist: <entry>``."""
    folder = tmp_path / source.name
    shutil.copytree(source.folder, folder)
    path = folder / "platform.yaml"
    lines = path.read_text().splitlines(keepends=True)
    at = next(i for i, line in enumerate(lines) if line.startswith("cameras:"))
    lines.insert(at + 1, f"  wrist: {entry}\n")
    path.write_text("".join(lines))
    return folder, at + 2  # the new camera's line


def _wrist_entry(link: str, T_L_C: str) -> str:
    return f"{{width: 640, height: 480, fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0, link: {link}, T_L_C: {T_L_C}}}"


@pytest.fixture
def wrist(platform, tmp_path):
    """The platform with a wrist camera 'wrist' (D435 depth noise), from a copy of its folder."""
    mount = MOUNTS.get(platform.config.arm.tcp.link)
    if mount is None or not platform.config.cameras:
        pytest.skip(f"no wrist mount known for platform {platform.name}")
    folder, _ = _with_camera(platform, tmp_path, _wrist_entry(*mount))
    return load_platform(folder)


def test_a_wrist_camera_is_declared_by_link_and_pose_and_bad_mounts_name_file_and_line(platform, wrist, tmp_path):
    cam = wrist.config.cameras["wrist"]
    assert cam.on_link and cam.T_W_C is None and cam.depth_noise == "d435"
    with pytest.raises(ValueError, match="moves with the arm"):
        cam.pose()
    T_W_L = _T([0.1, 0.2, 0.3], [0.4, 0.0, 0.5])
    assert np.allclose(cam.pose(lambda link: T_W_L if link == cam.link else None), T_W_L @ cam.T_L_C.matrix())
    bad = {
        "no_such_link": (
            _wrist_entry("no_such_link", "{xyz: [0, 0, 0]}"),
            "expected a link of the URDF; found 'no_such_link'",
        ),
        "both": (
            _wrist_entry(cam.link, "{xyz: [0, 0, 0]}")[:-1] + ", T_W_C: {xyz: [1, 0, 1]}}",
            "either T_W_C",
        ),
        "neither": ("{width: 640, height: 480, fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0}", "found neither"),
        "no_pose": (_wrist_entry(cam.link, "null"), "needs T_L_C"),
    }
    for case, (entry, message) in bad.items():
        folder, line = _with_camera(platform, tmp_path / case, entry)
        with pytest.raises(ConfigError, match=message) as info:
            load_platform(folder)
        assert f"platform.yaml:{line}" in str(info.value), (case, str(info.value))


def test_the_simulated_wrist_camera_renders_from_its_link_at_capture_and_back_projects_onto_the_table(wrist):
    from qdgrasp.platforms.camera import backproject
    from qdgrasp.sim.world import World

    cam = wrist.config.cameras["wrist"]
    with World(wrist) as world:
        poses = []
        for dq in (0.0, 0.35):
            q = wrist.home.copy()
            q[0] += dq  # the arm turned about its base: the camera with it
            world.reset_robot(q)
            frame = world.render("wrist", noise="none")
            assert np.allclose(frame.T_W_C, world.link_pose(cam.link) @ cam.T_L_C.matrix())
            seg = frame.segmentation == world.table
            points = backproject(frame, seg)
            assert len(points) > 1000 and np.percentile(np.abs(points[:, 2] - world.table_height), 95) < 0.003
            poses.append(frame.T_W_C)
    assert np.linalg.norm(poses[0][:3, 3] - poses[1][:3, 3]) > 0.05  # the frame's pose is the pose at capture


def _views(X, Z, n, rng, noise=(0.0, 0.0)):
    links, seen = [], []
    for _ in range(n):
        A = _T(rng.normal(0, 0.5, 3), np.array([0.5, 0.0, 0.5]) + rng.normal(0, 0.1, 3))
        links.append(A)
        seen.append(
            np.linalg.inv(X) @ np.linalg.inv(A) @ Z @ _T(rng.normal(0, noise[1], 3), rng.normal(0, noise[0], 3))
        )
    return links, seen


def test_the_eye_in_hand_solver_recovers_the_camera_and_the_board_from_exact_and_noisy_views():
    rng = np.random.default_rng(4)
    X, Z = _T([0.1, -0.2, 1.5], [0.06, 0.0, 0.03]), _T([0.0, 0.0, 0.4], [0.55, 0.05, 0.002])
    exact = solve_eye_in_hand(*_views(X, Z, 8, rng))
    assert max(_error(X, exact.T_L_C)) < 1e-3 and max(_error(Z, exact.T_W_T)) < 1e-3 and exact.residual_mm < 1e-3
    assert max(_error(X, hand_eye(*_views(X, Z, 8, rng), method="tsai"))) < 1e-3
    noisy = solve_eye_in_hand(*_views(X, Z, 15, rng, noise=(0.001, 0.003)))
    mm, deg = _error(X, noisy.T_L_C)
    assert mm < 3.0 and deg < 0.3 and 0.3 < noisy.residual_mm < 5.0
    links, seen = _views(X, Z, 3, rng)
    with pytest.raises(CalibrationError, match="at least 4"):
        solve_eye_in_hand(links, seen)


def test_eye_in_hand_calibration_in_simulation_finds_the_wrist_camera_and_writes_it(wrist):
    from qdgrasp.skills.calibrate.run import write_result
    from qdgrasp.skills.calibrate.wrist import board_on_table, calibrate_wrist_in_sim

    truth = wrist.config.cameras["wrist"].T_L_C.matrix()
    guess = truth @ _T(np.radians([2.0, -2.0, 1.0]), [0.01, -0.015, 0.01])  # a ruler's guess: 2 cm, 3 deg off
    calibration = calibrate_wrist_in_sim(wrist, "wrist", views=10, prior_T_L_C=guess, seed=2)
    mm, deg = _error(truth, calibration.result.T_L_C)
    assert mm <= 5.0 and deg <= 0.5, calibration.summary()
    assert calibration.used >= 7 and calibration.change()[0] > 10.0  # it moved away from the guess, to the truth
    from qdgrasp.skills.calibrate.board import Board

    board_mm, _ = _error(board_on_table(wrist) @ Board().T_plate_board, calibration.result.T_W_T)
    assert board_mm <= 5.0  # the board's pose on the table, the by-product
    write_result(wrist, calibration)
    reloaded = load_platform(wrist.folder)
    mm, deg = _error(calibration.result.T_L_C, reloaded.config.cameras["wrist"].T_L_C.matrix())
    assert mm < 0.1 and deg < 0.01  # written to 0.1 mm
    assert "board corner at [" in (wrist.folder / "platform.yaml").read_text()
    with pytest.raises(ConfigError, match="fixed in the world"):
        calibrate_wrist_in_sim(wrist, next(iter(load_platform(wrist.name).config.cameras)), views=4)
