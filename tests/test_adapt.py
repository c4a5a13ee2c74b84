"""Adaptation (eq. 3): identity, invariance of the grasp in the object frame, composition, symmetry, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qdgrasp.objects import load_object
from qdgrasp.skills.grasp.adapt import AdaptError, adapt, check_object_pose, nearest_symmetric, object_in_world


def random_poses(rng, n):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.5, 0.5, (n, 3))
    return T


@pytest.fixture
def traj():
    return random_poses(np.random.default_rng(0), 40)


def test_identity_pose_returns_the_original(traj):
    T_W_Osim = random_poses(np.random.default_rng(1), 1)[0]
    np.testing.assert_allclose(adapt(traj, T_W_Osim, T_W_Osim), traj, atol=1e-12)


def test_grasp_in_the_object_frame_is_preserved(traj):
    rng = np.random.default_rng(2)
    T_W_Osim = random_poses(rng, 1)[0]
    poses = random_poses(rng, 50)
    out = adapt(traj, T_W_Osim, poses)
    assert out.shape == (50, 40, 4, 4)
    for T_W_O, adapted in zip(poses, out, strict=True):
        np.testing.assert_allclose(np.linalg.inv(T_W_O) @ adapted, np.linalg.inv(T_W_Osim) @ traj, atol=1e-10)


def test_composing_two_adaptations_equals_one(traj):
    rng = np.random.default_rng(3)
    A, B, C = random_poses(rng, 3)
    np.testing.assert_allclose(adapt(adapt(traj, A, B), B, C), adapt(traj, A, C), atol=1e-10)


def test_batches_of_trajectories_and_poses(traj):
    rng = np.random.default_rng(4)
    many = np.stack([traj, traj[::-1]])  # (2, 40, 4, 4)
    out = adapt(many, np.eye(4), random_poses(rng, 7))
    assert out.shape == (7, 2, 40, 4, 4)


def test_camera_chain(traj):
    rng = np.random.default_rng(5)
    T_W_C, T_C_O = random_poses(rng, 2)
    np.testing.assert_allclose(object_in_world(T_W_C, T_C_O), T_W_C @ T_C_O)


def test_symmetric_object_uses_the_equivalent_pose_nearest_the_training_one():
    can = load_object("tomato_soup_can")  # continuous about its axis, and upside-down
    S = can.symmetry.transforms(steps=12)
    T_W_Osim = random_poses(np.random.default_rng(6), 1)[0]
    for k in range(len(S)):
        seen = T_W_Osim @ S[k]  # the same physical can, described by a symmetric pose
        chosen = nearest_symmetric(seen, S, T_W_Osim)
        np.testing.assert_allclose(chosen[:3, :3], T_W_Osim[:3, :3], atol=1e-9)
        np.testing.assert_allclose(chosen[:3, 3], T_W_Osim[:3, 3], atol=1e-9)
    mug = load_object("mug")  # no symmetry: the pose is kept as it is
    seen = T_W_Osim @ S[3]
    np.testing.assert_allclose(nearest_symmetric(seen, mug.symmetry.transforms(), T_W_Osim), seen, atol=1e-12)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "orthonormal"),
        (np.eye(3), "4x4"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "orthonormal"),  # a reflection is not a rotation
    ],
)
def test_bad_object_poses_are_refused_clearly(traj, bad, match):
    with pytest.raises(AdaptError, match=match):
        adapt(traj, np.eye(4), bad)


def test_empty_trajectory_is_refused():
    with pytest.raises(AdaptError, match="empty"):
        adapt(np.zeros((0, 4, 4)), np.eye(4), np.eye(4))


def test_object_under_the_table_is_refused():
    T = np.eye(4)
    T[2, 3] = -0.1
    with pytest.raises(AdaptError, match="under the table"):
        check_object_pose(T, table_height=0.0)
    T[2, 3] = 0.001
    np.testing.assert_array_equal(check_object_pose(T), T)


def test_a_lying_can_rolled_about_its_axis_is_above_the_table():
    """Every roll of a lying can about its axis rests it the same way, though the YCB mesh's origin, 8 cm off the
    axis, goes under the table for some: the check looks at the centre of mass."""
    from qdgrasp.objects import load_object, rest_pose

    can = load_object("tomato_soup_can")
    rolled = rest_pose(can, (0.5, 0.0), 0.0, face=0) @ can.symmetry.transforms(steps=12)
    assert rolled[:, 2, 3].min() < -0.02, "some roll puts the mesh origin under the table (else this proves nothing)"
    np.testing.assert_array_equal(check_object_pose(rolled, 0.0, com_O=can.com), rolled)
    with pytest.raises(AdaptError, match="under the table"):
        check_object_pose(rolled, 0.0)  # by the origin: refused
