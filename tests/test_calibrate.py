"""Hand-eye calibration: the solver on exact synthetic poses, the board detector against the simulator's truth,
and the whole procedure in simulation on every platform with a camera (error <= 5 mm and 0.5 deg)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qdgrasp.errors import ConfigError
from qdgrasp.platforms import available, load_platform
from qdgrasp.skills.calibrate.board import Board, detect
from qdgrasp.skills.calibrate.handeye import CalibrationError, solve_eye_to_hand
from qdgrasp.skills.calibrate.run import Calibration, calibrate_in_sim, write_result


def _T(rotvec, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = xyz
    return T


def _error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(A) @ B
    return 1e3 * np.linalg.norm(d[:3, 3]), np.degrees(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec()))


def _views(X, Y, n, rng, noise=(0.0, 0.0)):
    arm, seen = [], []
    for _ in range(n):
        A = _T(rng.normal(0, 0.5, 3), np.array([0.5, 0.0, 0.4]) + rng.normal(0, 0.1, 3))
        arm.append(A)
        seen.append(np.linalg.inv(X) @ A @ Y @ _T(rng.normal(0, noise[1], 3), rng.normal(0, noise[0], 3)))
    return arm, seen


def test_the_solver_recovers_the_camera_and_the_mount_from_exact_and_from_noisy_views():
    rng = np.random.default_rng(1)
    X, Y = _T([2.0, 0.3, -0.5], [1.1, 0.0, 0.6]), _T([0.1, -0.2, 3.0], [0.01, 0.02, 0.05])
    exact = solve_eye_to_hand(*_views(X, Y, 8, rng))
    assert max(_error(X, exact.T_W_C)) < 1e-3 and max(_error(Y, exact.T_G_T)) < 1e-3
    assert exact.residual_mm < 1e-3
    noisy = solve_eye_to_hand(*_views(X, Y, 15, rng, noise=(0.001, 0.003)))
    mm, deg = _error(X, noisy.T_W_C)
    assert mm < 3.0 and deg < 0.3
    assert 0.3 < noisy.residual_mm < 5.0  # the residual reports the noise it could not explain


def test_the_solver_refuses_views_that_cannot_determine_the_camera():
    rng = np.random.default_rng(2)
    X, Y = _T([2.0, 0.3, -0.5], [1.1, 0.0, 0.6]), _T([0.0, 0.0, 0.0], [0.0, 0.0, 0.05])
    arm, seen = _views(X, Y, 3, rng)
    with pytest.raises(CalibrationError, match="at least 4"):
        solve_eye_to_hand(arm, seen)
    with pytest.raises(CalibrationError, match="paired"):
        solve_eye_to_hand(*_views(X, Y, 6, rng)[:1], seen)
    translated = [_T([0.3, 0.1, 0.0], [0.5 + 0.05 * i, 0.0, 0.4]) for i in range(6)]
    with pytest.raises(CalibrationError, match="turned only"):
        solve_eye_to_hand(translated, [np.linalg.inv(X) @ A @ Y for A in translated])


def test_the_board_pose_seen_by_a_simulated_camera_matches_the_simulator(platform):
    from qdgrasp.sim.plate import Plate
    from qdgrasp.sim.world import World

    if not platform.config.cameras:
        pytest.skip(f"platform {platform.name} has no camera")
    name, cam = next(iter(platform.config.cameras.items()))
    board = Board()
    T_W_C = cam.T_W_C.matrix()
    with World(platform) as world:
        # the plate carried by the arm's base link, put 0.6 m in front of the camera facing it, turned and tilted
        T_W_plate = T_W_C @ _T([np.pi, 0.0, 0.0], [0.02, -0.03, 0.6]) @ _T([0.3, -0.2, 0.4], [0, 0, 0])
        base = platform.config.robot.base_links[0]
        Plate(world, board.image(), board.size, base, np.linalg.inv(world.link_pose(base)) @ T_W_plate)
        frame = world.render(name)
    view = detect(board, frame.rgb, frame.K)
    assert view is not None and view.corners >= 10 and view.reprojection_px < 1.0
    mm, deg = _error(np.linalg.inv(T_W_C) @ T_W_plate @ board.T_plate_board, view.T_C_T)
    assert mm < 5.0 and deg < 1.0
    assert detect(board, np.zeros_like(frame.rgb), frame.K) is None  # nothing in view: None, not a guess


def test_calibration_in_simulation_finds_the_camera_from_a_wrong_guess(platform):
    if not platform.config.cameras:
        pytest.skip(f"platform {platform.name} has no camera")
    name, cam = next(iter(platform.config.cameras.items()))
    truth = cam.T_W_C.matrix()
    guess = truth @ _T(np.radians([2.0, -2.0, 1.0]), [0.03, -0.02, 0.02])  # a tape-measure guess: 4 cm, 3 deg off
    calibration = calibrate_in_sim(platform, name, views=12, prior_T_W_C=guess, seed=3)
    mm, deg = _error(truth, calibration.result.T_W_C)
    assert mm <= 5.0 and deg <= 0.5, calibration.summary()
    assert calibration.used >= 8 and calibration.result.residual_mm < 5.0
    assert calibration.change()[0] > 20.0  # it moved away from the guess, to the truth


def test_the_result_is_written_into_the_platform_file_and_loads_back(tmp_path):
    source = next((p for p in map(load_platform, available()) if p.config.cameras), None)
    if source is None:
        pytest.skip("no platform has a camera")
    folder = tmp_path / source.name
    shutil.copytree(source.folder, folder)
    platform = load_platform(folder)
    name = next(iter(platform.config.cameras))
    X = _T([2.2, 0.1, -0.3], [0.5512, -0.5493, 0.5021])
    from qdgrasp.skills.calibrate.handeye import HandEye

    calibration = Calibration(platform.name, name, HandEye(X, np.eye(4), 0.9, 0.12, 12), X, 12)
    write_result(platform, calibration)
    write_result(load_platform(folder), calibration)  # again: the note is replaced, not repeated
    reloaded = load_platform(folder)
    assert max(_error(X, reloaded.config.cameras[name].T_W_C.matrix())) < 1e-3
    text = (folder / "platform.yaml").read_text()
    assert text.count("# hand-eye") == 1 and "residual 0.9 mm / 0.12 deg" in text
    with pytest.raises(ConfigError, match="no camera 'nope'"):
        calibrate_in_sim(platform, "nope")
