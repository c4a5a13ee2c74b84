"""The pybullet world: determinism, save/restore, and cameras whose depth lands on the true surfaces."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from conftest import platform_where

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.camera import backproject
from qdgrasp.platforms.depth_noise import NOISE_K
from qdgrasp.sim.world import TIME_STEP, World

BOX_HALF = np.array([0.04, 0.06, 0.05])
BOX_CENTER = np.array([0.55, 0.05, 0.05])


def _add_box(world: World) -> int:
    shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=BOX_HALF.tolist(), physicsClientId=world.client)
    return pb.createMultiBody(0, shape, -1, BOX_CENTER.tolist(), physicsClientId=world.client)


def _box_surface_distance(points: np.ndarray) -> np.ndarray:
    d = np.abs(points - BOX_CENTER) - BOX_HALF  # signed distance to an axis-aligned box, then |.|
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    inside = np.minimum(d.max(axis=1), 0.0)
    return np.abs(outside + inside)


def _with_camera() -> str:
    return platform_where("has a camera", lambda p: bool(p.config.cameras))


@pytest.fixture
def world():
    with World(load_platform(_with_camera()), seed=3) as w:
        yield w


def test_depth_backprojects_onto_the_true_surfaces(platform):
    with World(platform, seed=1) as world:
        box = _add_box(world)
        for cam_name, cam in platform.config.cameras.items():
            exact = world.render(cam_name, noise="none")
            mask = exact.segmentation == box
            assert mask.sum() > 200, f"{cam_name} should see the box"
            pts = backproject(exact, mask)
            err = _box_surface_distance(pts)
            assert np.percentile(err, 99) < 1.5e-3, f"{cam_name}: {np.percentile(err, 99)}"
            table = backproject(exact, exact.segmentation == world.table)
            assert np.abs(table[:, 2] - world.table_height).max() < 2e-3

            noisy = world.render(cam_name)
            mask = noisy.segmentation == box
            pts = backproject(noisy, mask)
            z = np.linalg.norm(pts - cam.T_W_C.matrix()[:3, 3], axis=1)
            bound = 4 * NOISE_K[cam.depth_noise] * z**2 + 0.0019 * z + 1.5e-3  # 4 sigma + bias + quantisation
            inside = _box_surface_distance(pts) <= bound
            assert inside.mean() > 0.99
            seen = np.isfinite(exact.depth)
            assert np.isnan(noisy.depth[seen]).mean() < 0.3  # dropouts: grazing table pixels, random 0.2%
            assert np.isnan(noisy.depth[mask]).mean() < 0.1


def test_frames_and_physics_are_reproducible_for_a_seed():
    platform = load_platform(_with_camera())
    out = []
    for _ in range(2):
        with World(platform, seed=7) as w:
            _add_box(w)
            frame = w.render(next(iter(platform.config.cameras)))
            w.command_arm(platform.home + 0.2)
            w.step(240)
            out.append((frame.depth, w.arm_state()[0]))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_save_restore_and_time(world):
    platform = world.platform
    state = world.save()
    t = world.time
    world.command_arm(platform.home + 0.3)
    world.step(240)
    assert world.time == pytest.approx(t + 240 * TIME_STEP)
    moved = world.arm_state()[0]
    assert np.abs(moved - platform.home).max() > 0.1
    world.restore(state)
    np.testing.assert_allclose(world.arm_state()[0], platform.home, atol=1e-9)


def test_unknown_camera_is_named(world):
    with pytest.raises(NotFoundError, match=next(iter(world.platform.config.cameras))):
        world.render("periscope")


def test_a_sim_server_world_allows_its_robot_side_half_a_second(platform):
    """Its robot side shares this machine's CPU; a robot world keeps the platform's status timeouts unless the
    mission says otherwise, and no mission may go beyond the platform bound (1 s)."""
    from pydantic import ValidationError

    from qdgrasp.sim.process import SHARED_HOST_STATUS_TIMEOUT
    from qdgrasp.skills.mission.schema import World as MissionWorld
    from qdgrasp.skills.mission.session import mission_endpoints

    def timeouts(**world):
        p = mission_endpoints(platform, MissionWorld.model_validate(world))
        return {n: t.status_timeout for n, t in p.config.driver.transports.items()}

    own = {n: t.status_timeout for n, t in platform.config.driver.transports.items()}
    assert timeouts(kind="robot") == own
    assert set(timeouts(kind="sim-server").values()) == {SHARED_HOST_STATUS_TIMEOUT}
    assert set(timeouts(kind="sim-server", status_timeout=0.2).values()) == {0.2}
    assert set(timeouts(kind="robot", status_timeout=0.3).values()) == {0.3}
    with pytest.raises(ValidationError, match="status_timeout"):
        MissionWorld.model_validate({"kind": "robot", "status_timeout": 1.5})
