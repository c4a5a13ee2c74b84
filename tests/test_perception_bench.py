"""The benchmark's second scene generator (Open3D ray casting, skills/bench/raycast.py): stable poses rest on the
table, the target is seen in its frames and not in its absent-target frames, and its depth is what the camera sees."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

pytest.importorskip("open3d", exc_type=ImportError)  # absent, or without its system libraries

from qdgrasp.platforms.camera import backproject
from qdgrasp.skills.bench.raycast import RaycastMaker, stable_poses


@pytest.fixture(scope="module")
def maker():
    return RaycastMaker(seed=3, objects=["mug", "pudding_box"])


def test_every_stable_pose_rests_on_the_table():
    from qdgrasp.objects import load_object

    T, p = stable_poses("mug")
    assert len(T) >= 3 and np.all(np.diff(p) <= 1e-9), "the mug rests in several poses, likeliest first"
    for Ti in T:
        v = load_object("mug").mesh.vertices @ Ti[:3, :3].T + Ti[:3, 3]
        assert abs(v[:, 2].min()) < 1e-6


def test_scenes_show_the_target_where_it_is(maker):
    for i in range(2):
        s = maker.make(i, distractors=2)
        seen = s.frame.segmentation == s.target_body
        assert seen.sum() >= 100
        pts = backproject(s.frame, seen)
        surface = cKDTree(s.bodies["target"].mesh.sample(20000, seed=0))
        d = surface.query(pts)[0]
        assert np.median(d) < 0.003, "depth of the target's pixels is not on the target's surface"


@pytest.mark.parametrize("how", ["removed", "out_of_view", "hidden"])
def test_absent_frames_do_not_show_the_target(maker, how):
    s = maker.make(0, distractors=1)
    frame = maker.absent(s, how)
    assert frame is None or not np.any(frame.segmentation == s.target_body)
