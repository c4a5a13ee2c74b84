"""A RealSense camera source where none can start (pyrealsense2 absent, the optional extra, or no device plugged
in): the mission's camera refuses with a clear error naming the remedy, not an ImportError from deep inside."""

from __future__ import annotations

import pytest

from qdgrasp.errors import PerceptionError
from qdgrasp.platforms import available, load_platform
from qdgrasp.skills.mission import Mission
from qdgrasp.skills.mission.session import open_camera


@pytest.mark.parametrize("name", [n for n in available() if load_platform(n).config.cameras])
def test_a_realsense_source_that_cannot_start_says_why(name):
    platform = load_platform(name)
    camera = next(iter(platform.config.cameras))
    mission = Mission.model_validate(
        {
            "platform": name,
            "world": {"kind": "robot", "camera": camera, "camera_source": {"kind": "realsense"}},
            "tasks": [{"tree": "grasp", "params": {"object": "mug"}}],
        }
    )
    with pytest.raises(PerceptionError, match=r'pip install "qdgrasp\[realsense\]"|cannot start the RealSense'):
        open_camera(platform, mission, camera, "realsense")
