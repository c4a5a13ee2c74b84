"""Closed-loop grasping: moving-object scenarios in mission files and in the world, the tracker on a moving object,
a re-adapted continuation spliced into the running reach, the reactive tree end to end, and a halt during it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import needs_platform

from qdgrasp.errors import ConfigError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.perception.track import Tracker
from qdgrasp.platforms import available, load_platform
from qdgrasp.sim.world import World, circle, conveyor, push
from qdgrasp.skills.mission import Executive, Mission, load_mission
from qdgrasp.skills.tree import replay


def _platforms_with(obj: str) -> list[str]:
    return [p for p in available() if (load_platform(p).folder / "repertoires" / f"{obj}.npz").exists()]


def _yaw(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


# -- scenarios in mission files ----------------------------------------------------------------------------------
GOOD = """platform: {platform}
world:
  kind: sim
  objects:
    - name: mug
      pose: random
      motion: {{kind: conveyor, speed: 0.03, direction: 90}}
tasks:
  - tree: grasp_dynamic
    params: {{object: mug}}
"""


@pytest.mark.parametrize(
    "old, new, line, words",
    [
        ("speed: 0.03", "speed: 0.08", 7, "less than or equal to 0.05"),
        ("kind: conveyor, speed: 0.03, direction: 90", "kind: belt, speed: 0.03", 7, "belt"),
        ("direction: 90", "direction: 90, colour: red", 7, "colour"),
        (
            "kind: conveyor, speed: 0.03, direction: 90",
            "kind: push, distance: 0.12",
            7,
            "less than or equal to 0.08",
        ),
        ("kind: conveyor, speed: 0.03, direction: 90", "kind: push, distance: 0.05, turn: 60", 7, "45"),
        (
            "kind: conveyor, speed: 0.03, direction: 90",
            "kind: push, distance: 0.05, window: [3, 1]",
            7,
            "earliest",
        ),
        ("kind: sim\n", "kind: sim-server\n", 2, "only world kind 'sim' moves objects"),
    ],
)
def test_scenario_errors_name_file_line_and_field(tmp_path, old, new, line, words):
    text = GOOD.format(platform=_platforms_with("mug")[0])
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    err = info.value
    assert err.file and err.file.endswith("bad.yaml"), str(err)
    assert err.line == line, str(err)
    assert words in str(err)


def test_the_shipped_conveyor_mission_loads():
    mission, _ = load_mission("conveyor")
    (obj,) = mission.world.objects
    assert obj.motion.kind == "conveyor" and 0 < obj.motion.speed <= 0.05


@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_a_conveyor_that_must_stay_in_reach_places_the_object_where_it_does(platform_name):
    """``reachable_for``: where the object starts and where it is that many seconds later are both poses the
    repertoire reaches; without it, the second one often is not (the check this option exists for)."""
    from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
    from qdgrasp.skills.grasp.feasible import feasible_at
    from qdgrasp.skills.grasp.repertoire import find_repertoire
    from qdgrasp.skills.grasp.scene import OBJECT, collision_scene
    from qdgrasp.skills.mission.schema import Conveyor
    from qdgrasp.skills.mission.session import MIN_FEASIBLE, reachable_pose

    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    filt = FeasibilityFilter(p, collision_scene(p, 0.0, "mug", rep.T_W_Osim), object_body=OBJECT)

    def reachable(T):
        return sum(v.feasible for v in feasible_at(filt, rep, T)[0]) >= MIN_FEASIBLE

    skew = Conveyor(kind="conveyor", speed=0.05, direction=-90, lead=1.0, reachable_for=4.0)
    (start, later) = skew.offsets()
    np.testing.assert_allclose(start, [0, 0.05], atol=1e-12)  # 1 s upstream: against the direction
    np.testing.assert_allclose(later, [0, -0.15], atol=1e-12)  # 4 s on: 3 s past the placed pose
    assert Conveyor(kind="conveyor", speed=0.05).offsets() == []
    belt = Conveyor(kind="conveyor", speed=0.05, direction=0, reachable_for=8.0)  # 40 cm away from the robot

    def shifted(T, d):
        P = T.copy()
        P[:2, 3] += d
        return P

    misses = 0
    for seed in range(6):
        T = reachable_pose(p, "mug", np.random.default_rng(seed), then=belt.offsets())
        assert all(reachable(shifted(T, d)) for d in belt.offsets())
        T = reachable_pose(p, "mug", np.random.default_rng(seed))
        misses += not all(reachable(shifted(T, d)) for d in belt.offsets())
    assert misses > 0, "every unconstrained pose stayed in reach: the test cannot tell the option works"


# -- the object moves as declared --------------------------------------------------------------------------------
@pytest.fixture
def world():
    with World(load_platform(_platforms_with("mug")[0])) as w:
        w.add_object("mug", rest_pose(load_object("mug"), xy=(0.5, 0.05), yaw=0.3), key="mug")
        w.step(120)
        yield w


def test_a_conveyor_moves_the_object_at_its_speed_along_its_direction(world):
    T0 = world.object_pose("mug")
    world.drive_object("mug", conveyor(0.04, np.radians(120)))
    world.step(480)  # 2 s
    d = world.object_pose("mug")[:3, 3] - T0[:3, 3]
    np.testing.assert_allclose(d[:2], 0.08 * np.array([np.cos(np.radians(120)), np.sin(np.radians(120))]), atol=2e-3)
    assert abs(d[2]) < 2e-3 and abs(_yaw(world.object_pose("mug")) - _yaw(T0)) < 0.01


def test_a_circle_keeps_the_orientation_and_comes_round(world):
    T0 = world.object_pose("mug")
    world.drive_object("mug", circle(0.04, 0.02, 0.0))  # centre 4 cm along +x, a quarter in pi * 0.04 / 2 / 0.02 s
    world.step(round(np.pi * 0.04 / 2 / 0.02 * 240))
    d = world.object_pose("mug")[:3, 3] - T0[:3, 3]
    np.testing.assert_allclose(d[:2], [0.04, -0.04], atol=3e-3)
    assert abs(_yaw(world.object_pose("mug")) - _yaw(T0)) < 0.01


def test_a_push_displaces_and_turns_the_object_once_within_its_moment(world):
    T0 = world.object_pose("mug")
    world.drive_object("mug", push(0.05, np.radians(30), np.radians(-90), at=0.5, duration=0.3))
    world.step(96)  # 0.4 s: not yet
    assert np.linalg.norm(world.object_pose("mug")[:3, 3] - T0[:3, 3]) < 1e-3
    world.step(240)
    T = world.object_pose("mug")
    np.testing.assert_allclose(T[:2, 3] - T0[:2, 3], [0.0, -0.05], atol=2e-3)
    assert abs(np.degrees(_yaw(T) - _yaw(T0)) - 30.0) < 1.0
    world.step(240)  # once: it stays
    np.testing.assert_allclose(world.object_pose("mug")[:3, 3], T[:3, 3], atol=1e-3)


def test_a_released_object_is_no_longer_driven(world):
    world.drive_object("mug", conveyor(0.05, 0.0))
    world.step(120)
    world.release_object("mug")
    T = world.object_pose("mug")
    world.step(240)
    assert np.linalg.norm(world.object_pose("mug")[:2, 3] - T[:2, 3]) < 5e-3  # friction stops it


# -- tracking a moving object ------------------------------------------------------------------------------------
@pytest.mark.parametrize("decimate", [1, 2])  # 2: the live track's 320x240 (TrackObject's default)
def test_the_tracker_follows_a_conveyor_and_predicts_ahead(world, decimate):
    camera = next(iter(world.platform.config.cameras))
    tracker = Tracker("mug", world.object_pose("mug"), None)
    world.drive_object("mug", conveyor(0.05, np.radians(90)))
    for _ in range(12):  # 15 frames per second of the world's clock
        world.step(16)
        st = tracker.update(world.render(camera, decimate=decimate))
        assert not st.lost
        assert np.linalg.norm(st.T_W_O[:3, 3] - world.object_pose("mug")[:3, 3]) < 0.006
    np.testing.assert_allclose(st.velocity[:3], [0.0, 0.05, 0.0], atol=0.01)
    ahead = tracker.predict(world.time + 0.5)
    world.step(120)
    assert np.linalg.norm(ahead[:3, 3] - world.object_pose("mug")[:3, 3]) < 0.008  # not there yet: 2.5 cm to go
    far = tracker.predict(world.time + 1.5, world.time)  # when the hand closes: past the coasting bound (1 s)
    world.step(360)
    assert np.linalg.norm(far[:3, 3] - world.object_pose("mug")[:3, 3]) < 0.02  # 10 cm from the last frame


def test_on_a_known_table_the_tracked_velocity_stays_in_its_plane(world):
    from qdgrasp.perception.segment import TablePlane

    camera = next(iter(world.platform.config.cameras))
    tracker = Tracker("mug", world.object_pose("mug"), TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0))
    world.drive_object("mug", conveyor(0.05, np.radians(30)))
    for _ in range(8):
        world.step(16)
        st = tracker.update(world.render(camera))
        assert not st.lost
        assert st.velocity[2] == 0.0 and st.velocity[3] == 0.0 and st.velocity[4] == 0.0  # ICP's tilt: not motion
    T = tracker.predict(world.time + 3.0, world.time)  # seconds ahead, as when the hand will close
    assert T[2, 2] > np.cos(np.radians(0.5)) * world.object_pose("mug")[2, 2]  # still upright


@pytest.mark.parametrize(("reacquire", "decimate"), [(0.0, 1), (0.08, 1), (0.08, 2)])
def test_a_push_further_than_a_frame_reaches_is_found_again_by_a_reacquiring_track(world, reacquire, decimate):
    """A 5 cm push between two frames (4 per second) leaves ICP's first gate behind: the live track (``Watch``'s
    ``reacquire``) finds the mug where it went and restarts from rest; a plain tracker loses it."""
    from qdgrasp.perception.segment import TablePlane

    camera = next(iter(world.platform.config.cameras))
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0)
    tracker = Tracker("mug", world.object_pose("mug"), table, reacquire=reacquire)
    for _ in range(3):
        world.step(60)
        assert not tracker.update(world.render(camera, decimate=decimate)).lost
    world.drive_object("mug", push(0.05, np.radians(20), np.radians(-60), at=0.0, duration=0.2))
    states = []
    for _ in range(4):
        world.step(60)  # 0.25 s: the whole push between two frames
        states.append(tracker.update(world.render(camera, decimate=decimate)))
    truth = world.object_pose("mug")
    if reacquire:
        assert not states[-1].lost and states[0].frames_low == 0  # found on the first frame after the push
        assert np.linalg.norm(states[-1].T_W_O[:3, 3] - truth[:3, 3]) < 0.006
        assert np.linalg.norm(states[0].velocity) == 0.0  # a jump, not a velocity
    else:
        assert states[-1].lost
    assert all(isinstance(st.runtime, float) and 0 < st.runtime < 5 for st in states)  # what Watch's rate sums


@pytest.mark.parametrize("decimate", [1, 2])
def test_a_mug_at_rest_reads_at_rest_and_its_noise_is_not_followed(world, decimate):
    """The follower keeps the plan on an object at rest (the live track's noise, re-adapted to, cost grasps at 0
    cm/s): the tracker's velocity for a still mug must read below ``rest_speed``, a push must not."""
    from qdgrasp.perception.segment import TablePlane
    from qdgrasp.skills.grasp.follow import FollowConfig, worth_following

    cfg = FollowConfig()
    camera = next(iter(world.platform.config.cameras))
    tracker = Tracker("mug", world.object_pose("mug"), TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0))
    for _ in range(10):  # 2 s at 5 frames per second, nothing moving but the depth noise
        world.step(48)
        st = tracker.update(world.render(camera, decimate=decimate))
    assert np.linalg.norm(st.velocity[:3]) < cfg.rest_speed
    world.drive_object("mug", push(0.05, 0.0, 0.0, at=0.0, duration=0.3))
    world.step(24)
    st = tracker.update(world.render(camera, decimate=decimate))
    assert np.linalg.norm(st.velocity[:3]) > cfg.rest_speed  # pushed: moving
    assert not worth_following(cfg, 0.006, 0.05, 0.002)  # at rest, 6 mm and 3 deg off: the estimate's noise
    assert worth_following(cfg, 0.02, 0.0, 0.002)  # at rest, 2 cm off: it was moved
    assert worth_following(cfg, 0.006, 0.0, 0.03)  # on a conveyor, 6 mm: followed


# -- re-adaptation spliced into the running reach ----------------------------------------------------------------
@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_a_switch_takes_the_nearest_feasible_candidate_else_the_rest_of_the_repertoire(platform_name):
    from qdgrasp.skills.grasp.follow import Follower
    from qdgrasp.skills.grasp.repertoire import find_repertoire
    from qdgrasp.skills.mission.session import reachable_pose

    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    follower = Follower(p, rep)
    T = reachable_pose(p, "mug", np.random.default_rng(3))
    q = np.asarray(p.home, float)
    verdicts = follower.verdicts(T, range(len(rep)), q)
    ok = [k for k, v in enumerate(verdicts) if v.feasible]
    bad = [k for k, v in enumerate(verdicts) if not v.feasible]
    assert len(ok) >= 3 and bad
    k, v = follower.switch(T, ok, q)  # proximity among the candidates
    assert k == min(ok, key=lambda j: np.abs(verdicts[j].q[0] - q).max()) and v.feasible
    k, v = follower.switch(T, ok, q, exclude=[k])  # never one tried already
    assert k in ok and k != min(ok, key=lambda j: np.abs(verdicts[j].q[0] - q).max())
    k, v = follower.switch(T, bad, q)  # the candidates infeasible here: the rest of the repertoire
    assert k in ok and v.feasible
    assert follower.switch(T, bad, q, exclude=ok) is None


@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_the_close_moving_with_the_object_starts_where_the_hand_arrived(platform_name):
    """``Follower.from_closing``: the close and the lift re-adapted to where the object will be while the fingers
    close, solved from the arm at the closing waypoint: the same configuration for the same pose, a short move for
    the 2.5 cm a 5 cm/s conveyor takes in 0.5 s, and the lift from there."""
    from qdgrasp.skills.grasp.follow import FollowConfig, Follower
    from qdgrasp.skills.grasp.repertoire import find_repertoire
    from qdgrasp.skills.mission.session import reachable_pose

    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    follower = Follower(p, rep)
    T = reachable_pose(p, "mug", np.random.default_rng(3))
    verdicts = follower.verdicts(T, range(len(rep)), np.asarray(p.home, float))
    k, full = next((k, v) for k, v in enumerate(verdicts) if v.feasible)
    q_close = full.q[full.closing]
    same = follower.from_closing(T, k, q_close)
    assert same.feasible and same.closing == 0
    np.testing.assert_allclose(same.q[0], q_close, atol=2e-3)
    assert len(same.q) == len(full.q) - full.closing  # the lift's waypoints follow
    on = T.copy()
    on[:2, 3] += [0.025, 0.0]
    carried = follower.from_closing(on, k, q_close)
    assert carried.feasible
    step = np.abs(carried.q[0] - q_close).max()
    assert 0.0 < step <= FollowConfig().jump
    tcp = follower.tcp(carried.q[0])[:3, 3] - follower.tcp(q_close)[:3, 3]
    np.testing.assert_allclose(tcp, [0.025, 0.0, 0.0], atol=2e-3)


@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_a_re_adapted_reach_is_accepted_by_the_driver_and_ends_at_the_new_grasp(platform_name):
    from qdgrasp.platforms.continuation import continuation
    from qdgrasp.platforms.driver import SpliceRefused
    from qdgrasp.platforms.trajectory import JointTrajectory
    from qdgrasp.sim.sim_driver import SimDriver
    from qdgrasp.skills.grasp.follow import Follower
    from qdgrasp.skills.grasp.repertoire import find_repertoire
    from qdgrasp.skills.mission.session import reachable_pose

    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    T0 = reachable_pose(p, "mug", np.random.default_rng(1))
    follower = Follower(p, rep)
    ok = [k for k, v in zip(range(len(rep)), follower.verdicts(T0, range(len(rep)), p.home), strict=True) if v.feasible]
    T1 = T0.copy()
    T1[1, 3] += 0.02  # the object moved 2 cm
    k = next(k for k in ok if follower.verdicts(T1, [k], p.home)[0].feasible)
    (v0,) = follower.verdicts(T0, [k], p.home)
    (v1,) = follower.verdicts(T1, [k], v0.q[0])  # the IK warm-started from the running solution
    assert v1.feasible
    # in real time: a driver stepping the world flat out finishes the reach before the splice on an idle CPU
    with World(p) as w, SimDriver(p, world=w, realtime=True) as drv:
        w.reset_robot(v0.q[0])
        drv._hold = v0.q[0]
        reach = JointTrajectory.through(v0.q[: v0.closing + 1], p.limits, 0.1)  # slow: time to splice on a busy CPU
        motion = drv.execute(reach, blocking=False)
        lead, accepted = 0.3, None
        for _ in range(5):  # the simulation runs on while we compute: a late splice point is refused, try further on
            point = drv.splice_point(min(lead, 0.5 * reach.duration))
            rows = follower.remaining(v1, 0, point.q, 0.6)
            assert rows is not None
            try:
                accepted = drv.splice(point, continuation(p, point, rows, scale=0.3))
                break
            except SpliceRefused as exc:
                assert "ahead" in str(exc)  # refused for being late, nothing else
                lead *= 2
        assert accepted is motion
        motion.wait(60)
        q_end = drv.read_state().q
    np.testing.assert_allclose(q_end, v1.q[v1.closing], atol=0.01)  # the new closing configuration
    assert np.abs(q_end - v0.q[v0.closing]).max() > 0.01  # not the old one


@pytest.mark.parametrize("platform_name", available())
def test_a_continuation_whose_join_runs_into_something_is_refused(platform_name):
    """The join (the splice point onto the path) is the one part of a continuation nobody else checked."""
    from qdgrasp.platforms.continuation import JoinCollides, continuation
    from qdgrasp.platforms.trajectory import SplicePoint
    from qdgrasp.skills.grasp.plan import find_collision

    p = load_platform(platform_name)
    q0 = np.asarray(p.home, float)
    q1, mid = q0.copy(), q0.copy()
    q1[0] += 0.8  # a swing of the base joint
    mid[0] += 0.4
    point = SplicePoint(0.0, q0, np.zeros_like(q0), np.zeros_like(q0))

    def collides(scene):
        return lambda Q, ts, k: None if (q := find_collision(scene, Q)) is None else scene.check(q).reason

    free = p.collision()
    np.testing.assert_allclose(continuation(p, point, [q1], collides=collides(free)).q[-1], q1)
    ends = []  # the path's row each join ends on (the caller may allow contact there: the closing waypoint)
    for path in ([q1], [mid, q1]):
        continuation(p, point, path, collides=lambda Q, ts, k: ends.append(k))
    assert ends == [0, 1]
    blocked = p.collision()
    T = np.eye(4)
    T[:3, 3] = p.kinematics().fk(mid)[:3, 3]  # a box where the hand passes halfway
    blocked.add_box("box", (0.12, 0.12, 0.12), T)
    with pytest.raises(JoinCollides, match="hits box"):
        continuation(p, point, [q1], collides=collides(blocked))

    # a moving object: asked with the join's times, a box that comes where the hand passes once it has passed is no
    # collision, one that comes before is
    q2, half = q0.copy(), q0.copy()
    q2[0] += 1.6
    half[0] += 0.8
    T[:3, 3] = p.kinematics().fk(half)[:3, 3]
    moving = p.collision()
    moving.add_box("box", (0.06, 0.06, 0.06), T)
    away = np.eye(4)
    away[:3, 3] = (5.0, 5.0, 5.0)
    duration = continuation(p, point, [q2]).duration

    def arriving(at):
        def check(Q, ts, k):
            for i in range(1, len(Q)):
                moving.move("box", T if ts[i] >= at else away)
                if (q := find_collision(moving, Q[i - 1 : i + 1])) is not None:
                    return moving.check(q).reason
            return None

        return check

    np.testing.assert_allclose(continuation(p, point, [q2], collides=arriving(0.9 * duration)).q[-1], q2)
    with pytest.raises(JoinCollides, match="hits box"):
        continuation(p, point, [q2], collides=arriving(0.2 * duration))


# -- the reactive tree end to end --------------------------------------------------------------------------------
def _conveyor_mission(platform: str, speed: float, obj: str = "mug") -> Mission:
    return Mission.model_validate(
        {
            "platform": platform,
            "world": {
                "kind": "sim",
                "objects": [{"name": obj, "pose": "random", "motion": {"kind": "conveyor", "speed": speed}}],
            },
            "tasks": [{"tree": "grasp_dynamic", "params": {"object": obj}, "timeout": 600}],
        }
    )


@pytest.mark.slow
@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_the_reactive_tree_grasps_a_mug_on_a_conveyor(platform_name, tmp_path):
    why = []
    for seed in range(3):  # a grasp can fail for its own reasons (bench/dynamic.py measures the rate)
        report = Executive(
            _conveyor_mission(platform_name, 0.02), "conveyor", seed=seed, runs=tmp_path, progress=lambda *_: None
        ).run()
        (r,) = report.results
        if r.ok:
            break
        why.append((seed, r.reason, r.message))
    assert r.ok, why
    assert r.held, "the tree said SUCCESS: the simulation must agree that the mug is in the hand"
    assert {"TrackObject", "Follow"} <= set(r.stages)


@pytest.mark.slow
@needs_platform("fr3")
def test_a_halt_during_the_following_reach_stops_the_arm(tmp_path):
    """The tree's first arm motion is Follow's approach (the robot starts home), its second the following reach."""
    ex = Executive(_conveyor_mission("fr3", 0.02), "halt", runs=tmp_path, progress=lambda *_: None)
    ex.session = None
    box = {}
    thread = threading.Thread(target=lambda: box.setdefault("report", ex.run()), daemon=True)
    thread.start()
    deadline = time.monotonic() + 600
    seen: list = []
    while time.monotonic() < deadline and thread.is_alive():
        s = ex.session
        driver = s.context.driver if s is not None and s.context is not None else None
        if driver is not None and driver.moving and (not seen or seen[-1] is not driver._motion):
            seen.append(driver._motion)
            if len(seen) == 2:
                time.sleep(0.3)
                ex.halt()
                break
        time.sleep(0.01)
    thread.join(120)
    assert len(seen) == 2 and not thread.is_alive()
    (result,) = box["report"].results
    assert result.status == "HALTED" and result.reason == "halted"
    assert result.moving_after_stop is False
    timeline = replay(result.log)
    assert "follow" in timeline and "halted" in timeline, timeline[-2000:]
