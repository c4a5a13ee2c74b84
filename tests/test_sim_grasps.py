"""Catalogue objects in the physics world: they rest stably, and scripted FR3 grasps lift what the hand can hold.

The grasp episodes here are the same rollout QD training evaluates; a miss, a table strike and an object knocked
into the air fail.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from conftest import platform_where
from scipy.spatial.transform import Rotation

from qdgrasp.objects import catalogue, load_object, rest_pose
from qdgrasp.platforms import load_platform
from qdgrasp.sim.grasp_episode import GraspEpisode
from qdgrasp.sim.world import World


@pytest.fixture(scope="module")
def arm():
    """The first platform with a Franka Hand class gripper (parallel, 80 mm or more): the grasps below are its."""
    return load_platform(platform_where("with a parallel gripper of 80 mm or more", _franka_class))


def _franka_class(p) -> bool:
    return p.config.gripper.kind == "parallel" and p.config.gripper.kind_options.max_width >= 0.08


@pytest.mark.parametrize("name", catalogue())
def test_object_rests_stably_on_the_table(arm, name):
    obj = load_object(name)
    with World(arm) as world:
        world.add_object(name, rest_pose(obj, (0.6, 0.2), yaw=0.4))
        world.step(120)
        before = world.object_pose(name)
        world.step(480)  # 2 s more
        after = world.object_pose(name)
        assert np.linalg.norm(after[:3, 3] - before[:3, 3]) < 3e-3, "the object drifts or rolls"
        angle = np.linalg.norm(Rotation.from_matrix(before[:3, :3].T @ after[:3, :3]).as_rotvec())
        assert angle < np.radians(2.0), "the object tips"
        assert abs(after[2, 3] - rest_pose(obj)[2, 3]) < 5e-3, "the object sinks into or floats above the table"


def _top_down(p_W, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = p_W
    return T


def _grasp(platform, name, T_W_O, p_O, approach=0.12, lift=0.15, synergy="close"):
    """A top-down grasp at point ``p_O`` (object frame): approach above, descend, close, lift."""
    kin = platform.kinematics()
    with World(platform) as world:
        world.add_object(name, T_W_O)
        world.step(240)
        T_W_O = world.object_pose(name)
        P = _top_down((T_W_O @ np.append(p_O, 1.0))[:3])
        A, L = P.copy(), P.copy()
        A[2, 3] += approach
        L[2, 3] += lift
        qa = kin.ik(A)
        qp = kin.ik(P, qa.q)
        ql = kin.ik(L, qp.q)
        assert qa.success and qp.success and ql.success
        return GraspEpisode(world, name).run(np.array([qa.q, qp.q, ql.q]), synergy)


def test_pudding_box_is_lifted_by_its_narrow_side(arm):
    obj = load_object("pudding_box")
    centre = obj.mesh.bounding_box_oriented.primitive.transform[:3, 3]
    T = rest_pose(obj, stance="edge")
    ep = _grasp(arm, "pudding_box", T, centre + T[:3, :3].T @ [0.0, 0.0, 0.01])
    assert ep.success, ep.reason
    assert ep.touched and ep.closing_index > 0 and ep.object_lift > 0.1


def test_soup_can_is_lifted(arm):
    obj = load_object("tomato_soup_can")
    ep = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0))
    assert ep.success, ep.reason
    assert len(ep.tcp_poses) > 20 and ep.contact_stability > 0


def test_mug_is_lifted_by_its_rim(arm):
    obj = load_object("mug")
    b = obj.bounds
    rim = np.array([b[1][0] - 0.0465, b.mean(axis=0)[1] + 0.036, b[1][2] - 0.02])  # body wall, away from the handle
    ep = _grasp(arm, "mug", rest_pose(obj), rim)
    assert ep.success, ep.reason


def test_a_miss_fails(arm):
    obj = load_object("tomato_soup_can")
    ep = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0) + np.array([0.0, 0.15, 0.0]))
    assert not ep.success and not ep.touched and ep.reason == "object not held"


def test_a_table_strike_fails(arm):
    obj = load_object("tomato_soup_can")
    ep = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0) + np.array([0.12, 0.0, -0.09]))
    assert not ep.success and ep.reason == "robot touched the table"


def test_a_start_inside_the_object_is_refused(arm):
    """A finger starting inside the can is no grasp (no motion could put it there), though the first step would
    find it touching and close: the start's contacts must be computed, not read from the state before the
    teleport (where the robot touched nothing)."""
    obj = load_object("tomato_soup_can")
    finger = np.array([0.0, 0.04, 0.02])  # the open hand's finger axis is the world's y for this top-down pose
    ep = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0) + finger, approach=0.0)
    assert not ep.success and ep.reason == "start pose in contact"


def test_episodes_are_deterministic(arm):
    obj = load_object("tomato_soup_can")
    a = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0))
    b = _grasp(arm, "tomato_soup_can", rest_pose(obj), obj.bounds.mean(axis=0))
    np.testing.assert_array_equal(a.tcp_poses, b.tcp_poses)
    assert a.energy == b.energy and a.closing_index == b.closing_index


def test_an_object_knocked_into_the_air_fails(arm):
    """Closing must begin with the object on the table: a can tossed up into the open hand is caught mid-air by
    the closing fingers, and that is no grasp."""
    name = "tomato_soup_can"
    obj = load_object(name)
    kin = arm.kinematics()
    with World(arm) as world:
        body = world.add_object(name, rest_pose(obj))
        world.step(240)
        T_W_O = world.object_pose(name)
        centre = (T_W_O @ np.append(obj.bounds.mean(axis=0), 1.0))[:3]
        P = _top_down(centre + np.array([0.0, 0.0, 0.06]))  # fingertips 6 cm above the can's centre: over its rim
        A, L = P.copy(), P.copy()
        A[2, 3] += 0.01
        L[2, 3] += 0.15
        qa = kin.ik(A)
        qp = kin.ik(P, qa.q)
        ql = kin.ik(L, qp.q)
        episode = GraspEpisode(world, name)
        world.restore(episode.start_state)
        pb.resetBaseVelocity(body, [0.0, 0.0, 1.2], [0.0, 0.0, 0.0], physicsClientId=world.client)
        tossed = world.save()
        ep = episode.run(np.array([qa.q, qp.q, ql.q]), "close", start_state=tossed)
        # caught and lifted: only the on-the-table-when-closing-began rule tells this from a grasp
        assert ep.object_lift > 0.03 and not ep.success and ep.reason == "object knocked before closing"
        calm = episode.run(np.array([qa.q, qp.q, ql.q]), "close")  # the same motion over the resting can misses it
        assert not calm.success and calm.reason != "object knocked before closing"
