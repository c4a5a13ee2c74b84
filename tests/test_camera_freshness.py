"""Camera freshness from the frames' stamps (``perception.freshness``), over the real LCM image source: a fresh camera
passes, a camera whose publisher stops and one that sends old stamps are both ``camera_lost`` (CameraLostError)
within the timeout, never a hang; the limits come from the camera's declared settings."""

from __future__ import annotations

import threading
import time

import lcm
import numpy as np
import pytest

from qdgrasp.errors import CameraLostError
from qdgrasp.perception.freshness import FreshFrames, fresh
from qdgrasp.perception.lcm_camera import LcmCamera
from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.config import Camera
from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.transports.images import channel, encode, image_url
from qdgrasp.sim.process import private_endpoints

SMALL = {"width": 32, "height": 24, "fx": 30.0, "fy": 30.0, "cx": 16.0, "cy": 12.0, "T_W_C": {"xyz": [1, 0, 1]}}


@pytest.fixture
def bus():
    """A platform with a small camera 'cam' on private LCM endpoints, and a publisher for it: ``start(age)`` sends
    frames stamped ``age`` s in the past at 50 Hz, ``stop()`` stops sending (the camera stalls)."""
    base = private_endpoints(load_platform(available()[0]))
    config = base.config.model_copy(update={"cameras": {"cam": Camera.model_validate(SMALL)}})
    platform = Platform(config, base.folder, base.lines, base.description)
    stop = threading.Event()
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (24, 32)).astype(np.float32)
    threads = []

    def publish(age: float):
        lc = lcm.LCM(image_url(platform))
        seq = 0
        while not stop.wait(0.02):
            seq += 1
            lc.publish(channel("cam"), encode(rgb, depth, time.time() - age, seq, "cam").encode())

    def start(age: float = 0.0):
        stop.clear()
        threads.append(threading.Thread(target=publish, args=(age,), daemon=True))
        threads[-1].start()

    def halt():
        stop.set()
        for t in threads:
            t.join(timeout=5)

    yield platform, start, halt
    halt()


def _camera(platform, **limits) -> FreshFrames:
    return FreshFrames(LcmCamera(platform, "cam", image_url(platform)), name="cam", **limits)


def test_a_fresh_camera_passes_and_a_stalled_one_is_lost_within_its_timeout(bus):
    platform, start, halt = bus
    camera = _camera(platform, max_age=0.5, timeout=1.0, first_timeout=10.0)
    try:
        start()
        frames = [camera.read() for _ in range(3)]
        assert all(time.time() - f.stamp < 5.0 for f in frames) and camera.stale == 0
        assert len({f.stamp for f in frames}) == 3  # three frames, not one read thrice
        halt()  # the publisher stops: what is on its way, then nothing
        with pytest.raises(CameraLostError, match="no new image"):
            for _ in range(100):
                camera.read()
    finally:
        camera.close()


def test_a_camera_sending_old_stamps_is_lost_within_its_timeout(bus):
    platform, start, _ = bus
    camera = _camera(platform, max_age=0.5, timeout=1.0, first_timeout=10.0)
    try:
        start(age=30.0)  # frames keep coming, each stamped 30 s ago (a stuck pipeline, a wrong clock)
        with pytest.raises(CameraLostError, match=r"only stale frames .* stamped (29\.9|30\.)\d* s ago"):
            camera.read()
        assert camera.stale > 0  # frames arrived and were refused, not a silent source
    finally:
        camera.close()


def test_the_limits_come_from_the_cameras_declared_rate_and_settings():
    cam = Camera.model_validate(SMALL)
    assert cam.rate == 30.0 and cam.stale_after == pytest.approx(0.2) and cam.lost_after == pytest.approx(1.0)
    slow = fresh(None, cam, "cam", rate=1.0)  # a 1 Hz camera: five periods, twice that to be lost
    assert slow.max_age == pytest.approx(5.0) and slow.timeout == pytest.approx(10.0)
    declared = fresh(None, cam.model_copy(update={"max_age": 0.3, "timeout": 2.0}), "cam")
    assert declared.max_age == 0.3 and declared.timeout == 2.0
    with pytest.raises(ValueError, match="greater than 0"):
        Camera.model_validate({**SMALL, "max_age": 0})


def test_a_missions_camera_is_judged_by_its_stamps(bus):
    """The mission path opens every camera through the freshness check: old stamps are ``camera_lost`` there too."""
    from qdgrasp.skills.mission import Mission
    from qdgrasp.skills.mission.session import open_camera

    platform, start, _ = bus
    source = {"kind": "lcm", "url": image_url(platform), "stale": 0.5}
    world = {"kind": "robot", "camera": "cam", "camera_source": source}
    mission = Mission.model_validate({"platform": platform.name, "world": world, "tasks": [{"tree": "grasp"}]})
    camera = open_camera(platform, mission, "cam", "lcm")
    try:
        assert isinstance(camera, FreshFrames) and camera.max_age == 0.5 and camera.timeout == 1.0
        start(age=5.0)
        with pytest.raises(CameraLostError, match="only stale frames"):
            camera.read()
    finally:
        camera.close()
