"""The mission executive end to end in simulation: the demo, grasp missions over random reachable poses per
platform, the same mission through the real drivers, fault injection, and mission files with errors."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from conftest import needs_platform

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.perception.detect import GeometricDetector
from qdgrasp.platforms import available, load_platform
from qdgrasp.skills.mission import Executive, Mission, check_mission, load_mission
from qdgrasp.skills.tree import replay

# >= 4 of 6: set at a measured 96-98 % (bench/grasp.py, docs/benchmarks.md); the rate itself is the benchmark's.
GRASP_POSES, MIN_GRASPS = 6, 4


def _platforms_with(obj: str) -> list[str]:
    return [p for p in available() if (load_platform(p).folder / "repertoires" / f"{obj}.npz").exists()]


def _mug_platform() -> str:
    """The first platform that ships a mug repertoire (and has a camera): the missions below need no other."""
    name = next((p for p in _platforms_with("mug") if load_platform(p).config.cameras), None)
    if name is None:
        pytest.skip("no discovered platform ships a mug repertoire and has a camera")
    return name


def _mission(platform: str, obj: str = "mug", pose="random", kind: str = "sim", camera=None, **task) -> Mission:
    return Mission.model_validate(
        {
            "platform": platform,
            "world": {"kind": kind, "camera": camera, "objects": [{"name": obj, "pose": pose}]},
            "tasks": [{"tree": "grasp", "params": {"object": obj}, "timeout": 120, **task}],
        }
    )


def _run(mission: Mission, tmp_path, seed: int = 0, **kw):
    return Executive(mission, "test", seed=seed, runs=tmp_path, progress=lambda *_: None, **kw).run()


@needs_platform("fr3")  # missions/demo.yaml names it
def test_the_demo_mission_grasps_and_lifts_the_mug(tmp_path):
    mission, path = load_mission("demo")
    report = Executive(mission, path.stem, folder=path.parent, runs=tmp_path, progress=lambda *_: None).run()
    assert report.ok, report.table()
    (result,) = report.results
    assert result.held, "the tree said SUCCESS: the simulation must agree that the mug is in the hand"
    run = tmp_path / next(p.name for p in tmp_path.iterdir())
    assert (run / "frame_mug.png").stat().st_size > 10_000
    assert list(run.glob("plan_trajectory_*.png"))
    assert json.loads((run / "report.json").read_text())["ok"] is True
    timeline = replay(result.log)
    assert "VerifyGrasp" in timeline and "SUCCESS" in timeline
    assert {"Detect", "EstimatePose", "Track", "Filter", "Plan", "Execute"} <= set(result.stages)


@pytest.mark.slow
@pytest.mark.parametrize("platform", _platforms_with("mug"))
def test_grasp_missions_succeed_on_random_reachable_poses(platform, tmp_path):
    """End to end through perception, over random reachable mug poses; success counts only when the simulation
    confirms the lift."""
    mission = _mission(platform)
    results = [_run(mission, tmp_path, seed=s).results[0] for s in range(GRASP_POSES)]
    grasped = sum(r.ok and bool(r.held) for r in results)
    reasons = [r.reason for r in results if not r.ok]
    print(f"{platform}: {grasped} of {GRASP_POSES} grasps; failures: {reasons}")
    assert all(bool(r.held) for r in results if r.ok), "a reported success must be a real grasp"
    assert grasped >= MIN_GRASPS, f"{platform}: {grasped} of {GRASP_POSES} grasps; failures: {reasons}"


@pytest.mark.slow
@pytest.mark.parametrize("platform", _platforms_with("mug"))
def test_the_mission_runs_through_the_real_drivers_against_sim_server(platform, tmp_path):
    """LCM for the FR3; LCM (arm) and CAN (SIH hand) for the UR5, the camera's frames as drake image arrays rendered
    from the live scene: the robot side is another process."""
    why = []
    for seed in range(5):  # a grasp can fail for its own reasons, the robot side stall: one must carry through
        report = _run(_mission(platform, kind="sim-server"), tmp_path, seed=seed)
        if report.ok:
            break
        why += [(seed, r.reason, r.message, [f.get("message") for f in r.failures]) for r in report.results]
    assert report.ok, f"{report.table()}\n{why}"
    assert report.results[0].held is True  # the sim-server's own object poses: the mug is up in the hand


@pytest.mark.slow
def test_pick_and_place_sets_the_mug_down_upright_at_the_place(tmp_path):
    place = [0.45, -0.2, 0.0]
    mission = Mission.model_validate(
        {
            "platform": _mug_platform(),
            "world": {"kind": "sim", "objects": [{"name": "mug", "pose": "random"}]},
            "tasks": [{"tree": "pick_and_place", "params": {"object": "mug", "place": place}, "timeout": 150}],
        }
    )
    for seed in range(3):  # a grasp can fail for its own reasons (the grasp missions measure that)
        (result,) = _run(mission, tmp_path, seed=seed).results
        # after a failed attempt the second grasp can hold the mug off its planned offset (seed 0: set down 11 cm
        # away, the mug swung in the hand): the carried offset is assumed, so placement is judged on a first grasp
        if result.ok and not any(f["code"] == "grasp_failed" for f in result.failures):
            break
    assert result.ok, (result.reason, result.message)
    T = np.array(result.final_poses["mug"])
    # the grasp-time offset is assumed to hold while carrying: a mug held by its handle swings a few cm
    assert result.placement_error == pytest.approx(np.linalg.norm(T[:2, 3] - place[:2]))  # what the report shows
    assert result.placement_error < 0.08, f"set down at {T[:2, 3]}, asked {place[:2]}"
    assert T[2, 2] > 0.95, "upright"
    assert result.held is False, "released"


class MiscalibratedOnce(GeometricDetector):
    """Fault injection: the first detection sees the camera 6 cm off its calibration (a wrong pose estimate)."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def detect(self, frame, name):
        self.calls += 1
        if self.calls == 1:
            frame.T_W_C = frame.T_W_C.copy()
            frame.T_W_C[:3, 3] += [0.0, 0.06, 0.0]
        return super().detect(frame, name)


def test_a_wrong_pose_estimate_is_caught_by_tracking_and_the_retry_re_detects(tmp_path):
    detector = MiscalibratedOnce()
    report = _run(_mission(_mug_platform()), tmp_path, seed=1, detector=detector)
    (result,) = report.results
    assert detector.calls >= 2
    assert [f["code"] for f in result.failures][:1] == ["track_lost"]
    assert result.ok and result.held, report.table()


@needs_platform("fr3")  # its top camera
def test_an_unreachable_object_fails_with_no_feasible_trajectory_and_no_motion(tmp_path):
    # in view of the top camera, 0.97 m from the base: beyond every trajectory of the repertoire
    report = _run(_mission("fr3", pose=[0.86, 0.45, 0.3], camera="top"), tmp_path)
    (result,) = report.results
    assert result.status == "FAILURE"
    assert result.reason == "no_feasible_trajectory"
    assert "no feasible trajectory" in result.message
    assert result.moved < 1e-3, f"the arm moved {result.moved:.4f} rad"


def _during_execute(executive: Executive, action) -> threading.Thread:
    """Run the executive in a thread; call ``action(executive)`` once the arm is executing a trajectory."""
    box = {}
    thread = threading.Thread(target=lambda: box.setdefault("report", executive.run()), daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and thread.is_alive():
        s = executive.session
        if s is not None and getattr(s.context, "driver", None) is not None and s.context.driver.moving:
            time.sleep(0.3)
            action(executive)
            break
        time.sleep(0.01)
    thread.join(120)
    assert not thread.is_alive()
    thread.report = box["report"]
    return thread


def test_a_halt_mid_motion_cancels_the_motion(tmp_path):
    mission = _mission(_mug_platform())
    ex = Executive(mission, "halt", runs=tmp_path, progress=lambda *_: None)
    ex.session = None
    report = _during_execute(ex, lambda e: e.halt()).report
    (result,) = report.results
    assert result.status == "HALTED" and result.reason == "halted"
    assert result.moving_after_stop is False
    assert "halted" in replay(result.log)


@pytest.mark.slow
def test_the_robot_side_dying_mid_motion_stops_safely_with_the_reason(tmp_path):
    ex = Executive(_mission(_mug_platform(), kind="sim-server"), "dies", runs=tmp_path, progress=lambda *_: None)
    ex.session = None
    report = _during_execute(ex, lambda e: e.session.server.kill()).report
    (result,) = report.results
    assert result.status == "FAILURE"
    assert result.reason == "driver_fault"
    assert "status lost" in result.message


# -- mission files with errors -----------------------------------------------------------------------------------
GOOD = """platform: PLATFORM
world:
  kind: sim
  objects:
    - {name: mug, pose: random}
tasks:
  - tree: grasp
    params: {object: mug}
    timeout: 60
"""


@pytest.mark.parametrize(
    "old, new, line, words",
    [
        ("platform: PLATFORM", "platform: nonesuch", 1, "unknown platform 'nonesuch'"),
        ("kind: sim", "kind: simulation", 3, "kind"),
        ("pose: random", "pose: [0.5, 0.1]", 5, "x, y, yaw"),
        ("pose: random", "pose: somewhere", 5, "pose"),
        ("pose: random", "pose: random, face: -1", 5, "greater than or equal to 0"),
        ("tree: grasp", "tree: grab", 7, "grab"),
        ("params: {object: mug}", "params: {object: mug, attempts: many}", 7, "attempts"),
        ("params: {object: mug}", "params: {}", 7, "object"),
        ("timeout: 60", "timeout: -1", 9, "greater than 0"),
        ("timeout: 60", "timeout: 60\n    on_failure: retry", 10, "on_failure"),
        ("timeout: 60", "timeout: 60\n    colour: red", 10, "unknown field"),
        ("  - tree: grasp\n    params: {object: mug}\n    timeout: 60\n", "  []\n", 6, "tasks"),
        ("world:", "world: [", 4, "invalid YAML"),
    ],
)
def test_mission_files_with_errors_name_file_and_line(tmp_path, old, new, line, words):
    assert old in GOOD
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD.replace(old, new).replace("PLATFORM", _mug_platform()))
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    err = info.value
    assert err.file and err.file.endswith("bad.yaml"), str(err)
    assert err.line == line, str(err)
    assert words in str(err)


@pytest.mark.parametrize(
    "obj, face, words",
    [("mug", 9, "'mug' has 7 stable faces"), ("power_drill", 1, "it has none for 'power_drill'")],
)
def test_a_face_the_object_lacks_or_no_repertoire_covers_is_named_at_its_line(tmp_path, obj, face, words):
    path = tmp_path / "face.yaml"
    text = GOOD.replace("{name: mug, pose: random}", f"{{name: {obj}, pose: random, face: {face}}}")
    path.write_text(text.replace("PLATFORM", "ur5_sih"))  # it ships no power drill repertoire at all
    with pytest.raises(ConfigError) as info:
        check_mission(load_mission(path)[0], path)
    assert info.value.line == 5 and "face" in str(info.value) and words in str(info.value), str(info.value)


def test_an_unknown_mission_name_lists_the_built_in_ones():
    with pytest.raises(NotFoundError, match="demo"):
        load_mission("no_such_mission")
