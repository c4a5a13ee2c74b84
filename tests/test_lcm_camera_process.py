"""The sim-server's camera process spends its CPU on what a camera would: a still scene is drawn once (twice where
the arm settles as the robot side starts) and sent again with its depth noise drawn anew; a change of the scene
beyond ``MOVED`` is drawn again."""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import platform_where

from qdgrasp.perception.lcm_camera import LcmCamera
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transports.images import image_url
from qdgrasp.sim.camera_server import MOVED, _same
from qdgrasp.sim.process import SimServerProcess, private_endpoints


def _state(q=0.0, hand=None, x=0.5):
    T = np.eye(4)
    T[0, 3] = x
    return np.full(7, q), None if hand is None else np.full(2, hand), {"mug": T}


def test_a_scene_is_the_same_picture_unless_a_joint_or_an_object_moved_beyond_the_threshold():
    drawn = _state(hand=0.01)
    assert _same(_state(q=MOVED / 2, hand=0.01, x=0.5 + MOVED / 2), drawn)
    assert not _same(_state(q=2 * MOVED, hand=0.01), drawn)  # the arm moved
    assert not _same(_state(hand=0.01 + 2 * MOVED), drawn)  # the hand moved
    assert not _same(_state(hand=None), drawn)  # the hand's state went
    assert not _same(_state(hand=0.01, x=0.5 + 2 * MOVED), drawn)  # the object moved
    q, hand, poses = _state(hand=0.01)
    assert not _same((q, hand, {**poses, "bowl": np.eye(4)}), drawn)  # an object appeared


@pytest.mark.xdist_group("live_cameras")
def test_a_still_scene_is_not_drawn_again_and_is_sent_with_fresh_depth_noise():
    def noisy_lcm_camera(p):
        arm = p.config.driver.transports.get("arm")
        return arm is not None and arm.kind == "lcm" and any(c.depth_noise != "none" for c in p.config.cameras.values())

    platform = private_endpoints(load_platform(platform_where("with a noisy camera and an LCM arm", noisy_lcm_camera)))
    name = next(n for n, c in platform.config.cameras.items() if c.depth_noise != "none")
    server = SimServerProcess(platform, cameras=[name], camera_rate=5).start()  # no object: nothing settles
    camera = LcmCamera(platform, name, image_url(platform))
    try:
        frames = [camera.read() for _ in range(6)]
    finally:
        camera.close()
        said = server.stop()
    assert all((f.rgb == frames[0].rgb).all() for f in frames[1:]), "a still scene: the same picture"
    depth = [np.nan_to_num(f.depth) for f in frames]
    assert all((d != depth[0]).mean() > 0.05 for d in depth[1:]), "each frame's depth noise is its own"
    assert sorted({f.stamp for f in frames}) == [f.stamp for f in frames], "each frame stamped when it was taken"
    m = re.search(r"(\d+) image arrays sent, (\d+) dropped as stale, (\d+) drawings", said)
    assert m, said
    sent, dropped, drawings = map(int, m.groups())
    assert sent + dropped >= 6 and drawings <= 2, said  # twice at most: the arm may settle in its first moments
