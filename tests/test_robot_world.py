"""``world: robot`` is the hardware configuration: the mission knows only endpoints. Pointed at a sim-server in
another process (the arm and hand on their wire protocols, the camera as drake image arrays), a grasp succeeds as in
simulation; a camera that dies mid-task fails the task with ``camera_lost`` and leaves the arm still."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_repertoire

from qdgrasp.errors import ConfigError, DriverError
from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.transports.images import SceneListener, scene_url
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.skills.mission import Executive, Mission, check_mission, load_mission
from qdgrasp.skills.mission.session import reachable_pose, robot_world


def _with_mug_and_camera() -> list[str]:
    return [
        n
        for n in available()
        if (load_platform(n).folder / "repertoires" / "mug.npz").exists() and load_platform(n).config.cameras
    ]


def _robot_mission(platform, camera: str) -> Mission:
    """The grasp with the sim check on, as in world: sim (its ``auto`` is off on a robot: see docs/deployment.md)."""
    return Mission.model_validate(
        {
            "platform": platform.name,
            "world": robot_world(platform, camera),
            "tasks": [{"tree": "grasp", "params": {"object": "mug", "sim_check": "on"}}],
        }
    )


def _children(pid: int) -> list[int]:
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.slow
@pytest.mark.parametrize("name", _with_mug_and_camera())
def test_a_robot_world_mission_grasps_the_mug_held_by_a_sim_server(name, tmp_path):
    why = []
    for seed in range(5):  # a grasp can fail for its own reasons, the robot side stall: one must carry through
        platform = private_endpoints(load_platform(name))
        camera = next(iter(platform.config.cameras))
        T = reachable_pose(platform, "mug", np.random.default_rng(seed))
        server = SimServerProcess(platform, objects={"mug": T}, cameras=[camera]).start()
        scene = SceneListener(scene_url(platform))
        try:
            report = Executive(_robot_mission(platform, camera), "robot", runs=tmp_path, progress=lambda *_: None).run()
            lifted = scene.pose("mug")
        finally:
            scene.close()
            server.stop()
        if report.ok:
            break
        why.append((seed, [(r.reason, r.message) for r in report.results]))
        print(f"{name}: seed {seed} failed: {why[-1]}")  # shown with -s or on a failure: what the retries were for
    assert report.ok, f"{report.table()}\n{why}"
    assert report.results[0].held is None  # a robot world has no ground truth: the tree's verification decided
    assert lifted is not None and lifted[2, 3] > T[2, 3] + 0.03, "the sim-server's mug is up in the hand"


class _KillCameraAt:
    """A monitor that kills the sim-server's camera process when the tree reaches ``node``."""

    def __init__(self, server: SimServerProcess, node: str):
        self.server, self.node, self.killed = server, node, None

    def attach(self, tree, spec) -> None:
        tree.add_post_tick_handler(self._check)

    def _check(self, tree) -> None:
        running = (type(b).__name__ == self.node and b.status.name == "RUNNING" for b in tree.root.iterate())
        if self.killed is None and any(running):
            for pid in _children(self.server.pid):
                os.kill(pid, signal.SIGKILL)
            self.killed = time.monotonic()

    def detach(self, tree) -> None:
        pass


@pytest.mark.slow
def _measured_q(driver, within_s: float = 3.0) -> np.ndarray:
    """The arm's measured configuration: a state gone stale because the robot side, another process on a busy
    machine, missed a few status periods is read again (for ``within_s``; a dead robot side still fails)."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            return driver.read_state().q
        except DriverError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def test_a_camera_that_dies_mid_task_fails_it_with_camera_lost_and_the_arm_still(tmp_path):
    name, _ = shipped_repertoire("mug")
    base = load_platform(name)
    if not base.config.cameras:
        pytest.skip(f"{name} has no camera")
    camera = next(iter(base.config.cameras))
    for attempt in range(3):  # the simulated robot, another process here, can stall before Track: then again
        platform = private_endpoints(base)
        T = reachable_pose(platform, "mug", np.random.default_rng(attempt))
        server = SimServerProcess(platform, objects={"mug": T}, cameras=[camera]).start()
        try:
            killer = _KillCameraAt(server, "Track")
            mission = _robot_mission(platform, camera)
            report = Executive(mission, "dead-camera", runs=tmp_path, progress=lambda *_: None, monitors=[killer]).run()
            (result,) = report.results
            if killer.killed is None and result.reason == "driver_fault" and attempt < 2:
                continue
            assert killer.killed is not None, f"the tree never reached Track: {report.table()}"
            assert not report.ok and result.reason == "camera_lost", report.table()
            driver = platform.driver_class()(platform)
            driver.connect()
            try:
                q0 = _measured_q(driver)
                time.sleep(0.5)
                assert np.abs(_measured_q(driver) - q0).max() < 1e-3, "the arm moved after the camera died"
            finally:
                driver.close()
            return
        finally:
            server.stop()


def test_a_robot_world_without_a_camera_source_is_refused_before_anything_connects(tmp_path):
    name, _ = shipped_repertoire("mug")
    mission = Mission.model_validate(
        {"platform": name, "world": {"kind": "robot"}, "tasks": [{"tree": "grasp", "params": {"object": "mug"}}]}
    )
    with pytest.raises(ConfigError, match=r"world\.camera_source"):
        Executive(mission, "no-camera", runs=tmp_path, progress=lambda *_: None).run()
    path = tmp_path / "robot.yaml"
    path.write_text(f"platform: {name}\nworld:\n  kind: robot\ntasks:\n  - tree: grasp\n    params: {{object: mug}}\n")
    with pytest.raises(ConfigError, match=r"robot.yaml:3: .*world.camera_source"):
        check_mission(load_mission(path)[0], path)
