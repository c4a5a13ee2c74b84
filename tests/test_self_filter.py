"""The robot self-filter against an independent witness: pybullet's renderer, whose segmentation says which pixels
show the robot (its visual meshes, posed by pybullet's own kinematics; the filter uses the collision shapes posed by
pinocchio). Misses and false marks are counted apart, at home and at random configurations, on every camera of every
discovered platform."""

from __future__ import annotations

import dataclasses

import coal
import numpy as np
import pytest

from qdgrasp.errors import ConfigError, KinematicsError, PerceptionError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.perception.detect import GeometricDetector
from qdgrasp.perception.self_filter import RobotSelfFilter, _outline
from qdgrasp.platforms.driver import RobotState
from qdgrasp.sim.world import World

SHIPPED_OBJECTS = ("mug", "tomato_soup_can", "pudding_box", "power_drill", "bowl")


def _state(world: World) -> RobotState:
    q, dq = world.arm_state()
    return RobotState(q, dq, world.gripper_state())


def test_the_marks_match_the_rendered_robot(platform):
    """Every valid pixel that shows the robot is marked, and no pixel of an object standing near it is."""
    sf = RobotSelfFilter(platform)
    with World(platform) as world:
        world.add_object("mug", rest_pose(load_object("mug"), xy=(0.35, 0.25)))
        world.add_object("tomato_soup_can", rest_pose(load_object("tomato_soup_can"), xy=(0.45, -0.2)))
        world.step(100)  # settled
        objects = set(world.objects.values())
        for q in world.clear_configurations(4, np.random.default_rng(0)):
            world.reset_robot(q)
            for camera in platform.config.cameras:
                frame = world.render(camera)
                marked = sf.mask(frame, q, world.gripper_state())
                valid = np.isfinite(frame.depth)
                robot = (frame.segmentation == world.robot) & valid
                missed = int((robot & ~marked).sum())
                on_objects = int((marked & np.isin(frame.segmentation, list(objects))).sum())
                where = f"{platform.name} {camera} at {np.round(q, 2).tolist()}"
                assert missed <= 0.005 * max(robot.sum(), 1), f"{where}: {missed} of {robot.sum()} robot pixels missed"
                assert on_objects == 0, f"{where}: {on_objects} object pixels marked as the robot"


def test_an_empty_table_shows_no_object_once_the_robot_is_marked(platform):
    """Unmarked, the FR3's base is 'a power drill' (size fit 0.64) and 'a bowl' on an empty table, the SIH hand at
    home 'a power drill': a grasp would be planned at the robot itself. Marked, every shipped object is not found."""
    sf = RobotSelfFilter(platform)
    detector = GeometricDetector()
    with World(platform) as world:
        for camera in platform.config.cameras:
            frame = sf.apply(world.render(camera), _state(world))
            for name in SHIPPED_OBJECTS:
                with pytest.raises(PerceptionError, match="not in view"):
                    detector.detect(frame, name)


def test_the_marks_follow_decimation_and_are_checked(platform):
    sf = RobotSelfFilter(platform)
    with World(platform) as world:
        camera = next(iter(platform.config.cameras))
        frame = sf.apply(world.render(camera), _state(world))
        assert frame.robot.any(), f"{platform.name} {camera}: the robot is not in view at home"
        small = frame.decimated(2)
        assert np.array_equal(small.robot, frame.robot[::2, ::2])
        with pytest.raises(PerceptionError, match="robot mask"):
            dataclasses.replace(frame, robot=frame.robot[1:]).check()
        with pytest.raises(KinematicsError, match="finite arm configuration"):
            sf.mask(frame, np.full(platform.n_arm, np.nan))


def test_a_shape_the_filter_cannot_outline_is_named():
    with pytest.raises(ConfigError, match="Cone"):
        _outline(coal.Cone(0.1, 0.2))
    box = _outline(coal.Box(0.2, 0.4, 0.6))
    assert np.allclose(np.abs(box).max(axis=0), [0.1, 0.2, 0.3])
    ring = _outline(coal.Cylinder(0.05, 0.2))
    assert np.linalg.norm(ring[:, :2], axis=1).min() >= 0.05  # around the round, never inside it
