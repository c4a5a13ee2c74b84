"""Splicing a running trajectory (``Driver.splice``): every accepted splice streams within the limits, every refused
one leaves the running motion untouched.

The streams are read independently of the checker: in simulation every arm command the pybullet world receives is
recorded with its simulated time; against a sim-server in another process, a listener on the command channel records
what the robot side receives. Accepted streams must follow the running curve up to the splice point and the
continuation after it, with finite differences within the limits (``test_motion_limits._stream_violation``);
refused ones must follow the running curve to its end. The simulated robot runs in real time, so a splice can come
too late on a loaded machine: such refusals are correct and the scenario is retried.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from test_motion_limits import _sample_all, _stream_violation

from qdgrasp.errors import DriverError
from qdgrasp.platforms.continuation import continuation
from qdgrasp.platforms.driver import SpliceRefused
from qdgrasp.platforms.trajectory import JITTER, JointTrajectory, SplicePoint, check_splice, spliced
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.sim.sim_driver import SimDriver

from robot_side import robot_side_stalled

LATE = "less than a command period"  # the refusal of a splice point that the motion reached during the call


def _period(platform) -> float:
    return 1.0 / platform.config.driver.command_rate


def _direction(platform) -> np.ndarray:
    """Per joint, towards the middle of its range from home (room to move either way)."""
    lim = platform.limits
    return np.where(platform.home < (lim.lower + lim.upper) / 2, 1.0, -1.0)


def _motion(platform, q0, scale: float = 0.15) -> JointTrajectory:
    lim = platform.limits
    return JointTrajectory.linear(q0, q0 + 0.25 * _direction(platform), lim.velocity, lim.acceleration, scale)


def _onto(platform, point: SplicePoint, shift: float = 0.12) -> JointTrajectory:
    """A continuation from ``point`` to a goal beside the motion's own (the re-adapted path)."""
    goal = platform.home + (0.25 + shift) * _direction(platform)
    return continuation(platform, point, np.linspace(point.q, goal, 20))


class _Recorder:
    """Every arm command the simulated robot receives, with the simulated time when it was given."""

    def __init__(self, world):
        self.commands: list[tuple[float, np.ndarray, np.ndarray | None]] = []
        inner = world.command_arm

        def record(q, dq=None):
            self.commands.append((world.time, np.array(q, float), None if dq is None else np.array(dq, float)))
            inner(q, dq)

        world.command_arm = record

    def stream(self, upto: int | None = None):
        cmds = self.commands[:upto]
        times = np.array([c[0] for c in cmds])
        q = np.array([c[1] for c in cmds])
        dq = np.array([np.zeros_like(c[1]) if c[2] is None else c[2] for c in cmds])
        return times, q, dq


@pytest.fixture
def sim(platform):
    """A real-time SimDriver whose arm commands are recorded; planned motions start at its held command exactly
    (no ramp), so the k-th command of a motion is its ``sample(k * TIME_STEP)``."""
    driver = SimDriver(platform, realtime=True)
    driver.connect()
    driver.recorder = _Recorder(driver.world)
    yield driver
    driver.close()


def _follows(recorder: _Recorder, pieces, platform) -> None:
    """The recorded commands are, in order, the hold at the motion's start (while a gripper motion steps the world),
    the motion's curve: ``pieces`` [(trajectory, from t)] on the motion's clock (each piece's own t = 0 at its
    start), then the hold at the last piece's end; and within the limits."""
    times, q, dq = recorder.stream()
    moving = [i for i, c in enumerate(recorder.commands) if c[2] is not None]
    assert moving, "the motion sent no command"
    t = np.maximum(times - times[moving[0]], 0.0)  # before the motion: the hold at its start
    expected = np.empty_like(q)
    for k, (traj, start) in enumerate(pieces):
        end = pieces[k + 1][1] if k + 1 < len(pieces) else np.inf
        sel = (t >= start - 1e-9) & (t < end - 1e-9)
        if sel.any():
            expected[sel] = _sample_all(traj, t[sel] - start)[0]
    np.testing.assert_allclose(q, expected, rtol=0, atol=1e-9, err_msg="a command off the expected curve")
    assert _stream_violation(platform, times, q, dq) is None, _stream_violation(platform, times, q, dq)


def _retry(attempt, tries: int = 5):
    """Run ``attempt()`` until it does not come too late (a correct refusal on a loaded machine)."""
    for i in range(tries):
        try:
            return attempt()
        except SpliceRefused as exc:
            if LATE not in str(exc) or i == tries - 1:
                raise


# -- the driver in simulation ----------------------------------------------------------------------------------------
def test_a_splice_streams_the_running_curve_then_the_continuation(platform, sim):
    q0 = sim.read_state().q
    traj = _motion(platform, q0)
    motion = sim.execute(traj, blocking=False)

    def attempt():
        point = sim.splice_point(0.3)
        cont = _onto(platform, point)
        assert sim.splice(point, cont) is motion
        return point, cont

    point, cont = _retry(attempt)
    assert motion.duration == pytest.approx(point.t + cont.duration, abs=1e-9)
    motion.wait(motion.duration + 10)
    assert motion.error is None and not motion.cancelled and not sim.moving
    _follows(sim.recorder, [(traj, 0.0), (cont, point.t)], platform)
    np.testing.assert_allclose(sim.read_state().q, cont.q[-1], atol=0.01)


@pytest.mark.parametrize("moment", ["start", "last_period", "after_end"])
def test_a_splice_at_each_moment_is_accepted_within_the_limits_or_refused_untouched(platform, sim, moment):
    """At the start (the point is now: not a command period ahead, refused), in the last command period of the motion
    (accepted if the motion is not there yet, else refused), after the end (no motion to splice into)."""
    P, q0 = _period(platform), sim.read_state().q
    traj = _motion(platform, q0)
    motion = sim.execute(traj, blocking=False)
    accepted = None
    if moment == "start":
        point = sim.splice_point(0.0)
        with pytest.raises(SpliceRefused, match=LATE):
            sim.splice(point, _onto(platform, point))
    elif moment == "last_period":
        for _ in range(5):
            try:
                point = sim.splice_point(traj.duration - 0.5 * P - sim.splice_point(0.0).t)
            except DriverError:
                continue  # the motion moved on between the two calls
            cont = JointTrajectory(
                [0.0, 0.5, 1.0], [point.q, point.q, point.q], [point.dq, np.zeros_like(point.q), 0 * point.q]
            )
            try:
                sim.splice(point, cont)
                accepted = (point, cont)
            except SpliceRefused as exc:
                assert LATE in str(exc) or "ends at" in str(exc)
            break
    else:
        motion.wait(motion.duration + 10)
        with pytest.raises(DriverError, match="no arm motion is running"):
            sim.splice_point(0.1)
        point = SplicePoint(traj.duration / 2, *traj.sample(traj.duration / 2))
        with pytest.raises(SpliceRefused, match="no arm motion is running"):
            sim.splice(point, _onto(platform, point))
    motion.wait(motion.duration + 10)
    assert motion.error is None
    pieces = [(traj, 0.0)] + ([(accepted[1], accepted[0].t)] if accepted else [])
    _follows(sim.recorder, pieces, platform)


def test_bad_continuations_are_refused_and_the_motion_goes_on_untouched(platform, sim):
    lim, names = platform.limits, platform.arm_joints
    q0 = sim.read_state().q
    traj = JointTrajectory.linear(q0, q0 + 0.25 * _direction(platform), lim.velocity, lim.acceleration, 0.08)
    motion = sim.execute(traj, blocking=False)
    point = sim.splice_point(1.0)
    good = _onto(platform, point)
    e = np.eye(platform.n_arm)[1]

    def moved(q=None, dq=None, t=None):
        return JointTrajectory(good.t if t is None else t, good.q if q is None else q, good.dq if dq is None else dq)

    fast = point.q + 0.05 * e  # 5 cm in 10 ms just after the splice: far beyond velocity and acceleration
    bad = {
        "position jump": (moved(q=good.q + 0.01 * e * (np.arange(len(good.t)) == 0)[:, None]), "position of joint"),
        "velocity jump": (moved(dq=good.dq + 0.1 * e * (np.arange(len(good.t)) == 0)[:, None]), "velocity of joint"),
        "too fast after": (
            JointTrajectory([0, 0.01, 1.0], [point.q, fast, fast], [point.dq, 0 * fast, 0 * fast]),
            rf"(velocity|acceleration) of joint '{names[1]}' is \d+\.\d+ at t=",
        ),
        "beyond a limit": (
            JointTrajectory(
                [0, 20.0], [point.q, np.where(e > 0, lim.upper[1] + 0.05, point.q)], [point.dq, 0 * point.q]
            ),
            f"position of joint '{names[1]}'",
        ),
        "polyline": (JointTrajectory(good.t, good.q), "no dq"),
    }
    for what, (cont, match) in bad.items():
        with pytest.raises(SpliceRefused, match=match):
            sim.splice(point, cont)
        assert motion.duration == traj.duration, what
    hostile = moved()
    object.__setattr__(hostile, "q", np.where(np.arange(len(good.t))[:, None] == 2, np.nan, good.q))  # past checks
    with pytest.raises(SpliceRefused, match="NaN"):
        sim.splice(point, hostile)
    nan = SplicePoint(point.t, np.where(e > 0, np.nan, point.q), point.dq)
    with pytest.raises(SpliceRefused, match="finite"):
        sim.splice(nan, good)
    elsewhere = SplicePoint(point.t, point.q + 1e-4 * e, point.dq)  # not on the running curve
    with pytest.raises(SpliceRefused, match="not on the running motion's curve"):
        sim.splice(elsewhere, moved(q=good.q + 1e-4 * e * (np.arange(len(good.t)) == 0)[:, None]))
    motion.wait(motion.duration + 10)
    assert motion.error is None and motion.duration == traj.duration
    _follows(sim.recorder, [(traj, 0.0)], platform)


def test_a_splice_racing_stop_either_wins_and_the_arm_holds(platform, sim):
    for trial in range(3):
        sim.recorder.commands.clear()
        q0 = sim.read_state().q
        motion = sim.execute(_motion(platform, q0), blocking=False)  # after a stop: ramped from the hold
        point = sim.splice_point(0.25 + 0.05 * trial)
        cont = _onto(platform, point)
        start, out = threading.Barrier(2), {}

        def splice(start=start, out=out, point=point, cont=cont):
            start.wait()
            try:
                out["motion"] = sim.splice(point, cont)
            except SpliceRefused as exc:
                out["refused"] = str(exc)

        thread = threading.Thread(target=splice)
        thread.start()
        start.wait()
        sim.stop()
        thread.join(10)
        assert not thread.is_alive()
        assert motion.done and motion.cancelled and not sim.moving, out
        assert "motion" in out or any(w in out["refused"] for w in ("stopped", "no arm motion", LATE)), out
        held = sim.read_state().q
        stop = next(i for i, c in enumerate(sim.recorder.commands) if c[2] is None)  # the first hold: the stop's
        assert all(np.array_equal(c[1], held) for c in sim.recorder.commands[stop:])  # hold where the arm is
        times, q, dq = sim.recorder.stream(stop)  # the hold itself: a step of the tracking error (docs/safety.md)
        assert _stream_violation(platform, times, q, dq) is None
        time.sleep(0.1)
        np.testing.assert_allclose(sim.read_state().q, held, atol=1e-9)  # nothing steps: the arm stays


def test_two_splices_racing_leave_one_curve(platform, sim):
    """Two threads splice at 0.3 s and 0.4 s: the one at 0.4 s first, then both are accepted (0.3 s is still on the
    curve) and 0.3 s wins; the one at 0.3 s first, then the other point is no longer on the curve."""
    q0 = sim.read_state().q
    traj = _motion(platform, q0)
    motion = sim.execute(traj, blocking=False)

    def attempt():
        points = [sim.splice_point(lead) for lead in (0.3, 0.4)]
        conts = [_onto(platform, p, shift) for p, shift in zip(points, (0.12, -0.1), strict=True)]
        start, out = threading.Barrier(2), {}

        def splice(i):
            start.wait()
            try:
                sim.splice(points[i], conts[i])
                out[i] = "accepted"
            except SpliceRefused as exc:
                out[i] = str(exc)

        threads = [threading.Thread(target=splice, args=(i,)) for i in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(10)
        if all(LATE in v for v in out.values()):
            raise SpliceRefused(out[0])
        return points, conts, out

    points, conts, out = _retry(attempt)
    accepted = [i for i in (0, 1) if out[i] == "accepted"]
    assert accepted, out
    if len(accepted) == 1 and accepted == [0]:
        assert "not on the running motion's curve" in out[1] or LATE in out[1], out
    winner = 0 if 0 in accepted else 1
    motion.wait(motion.duration + 10)
    assert motion.error is None
    _follows(sim.recorder, [(traj, 0.0), (conts[winner], points[winner].t)], platform)


def test_a_splice_while_the_gripper_moves(platform, sim):
    q0 = sim.read_state().q
    traj = _motion(platform, q0)
    hand = sim.command_gripper(platform.gripper.synergy_names[0], 1.0, blocking=False, duration=1.0)
    motion = sim.execute(traj, blocking=False)

    def attempt():
        point = sim.splice_point(0.3)
        cont = _onto(platform, point)
        sim.splice(point, cont)
        return point, cont

    point, cont = _retry(attempt)
    hand.wait(10)
    motion.wait(motion.duration + 10)
    assert hand.error is None and not hand.cancelled and motion.error is None
    _follows(sim.recorder, [(traj, 0.0), (cont, point.t)], platform)


# -- across processes: the real driver against a sim-server -----------------------------------------------------------
def _listen(arm):
    """Every arm command on the channel: (send stamp s, q, dq), from a subscriber of our own."""
    from qdgrasp.platforms.transports.lcm_bus import LcmBus
    from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_command
    from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_command

    out = []
    bus = LcmBus(arm.url)
    if arm.protocol == "drake_panda":
        bus.subscribe(
            arm.command_channel,
            lcmt_panda_command,
            lambda m: out.append((m.utime * 1e-6, np.array(m.joint_position), np.array(m.joint_velocity))),
        )
    else:
        bus.subscribe(
            arm.command_channel,
            lcmt_joint_command,
            lambda m: out.append((m.utime * 1e-6, np.array(m.position), np.array(m.velocity))),
        )
    bus.start()
    return bus, out


def _on_curve(received, pieces, wall_t0: float) -> float:
    """Worst distance (rad) of a received command from the expected curve near its send time (the stamp is taken
    just after the sample: within 60 ms of it even on a loaded machine; the curve is searched every 20 us)."""
    worst = 0.0
    offsets = np.arange(-0.06, 0.005, 2e-5)
    for stamp, q, _ in received:
        tau = np.clip(stamp - wall_t0 + offsets, 0.0, None)
        exp = np.empty((len(tau), len(q)))
        for k, (traj, start) in enumerate(pieces):
            end = pieces[k + 1][1] if k + 1 < len(pieces) else np.inf
            sel = (tau >= start) & (tau < end)
            if sel.any():
                exp[sel] = _sample_all(traj, tau[sel] - start)[0]
        worst = max(worst, float(np.min(np.max(np.abs(exp - q), axis=1))))
    return worst


def test_a_splice_on_the_transport_driver_reaches_the_robot_side_within_the_limits(platform):
    endpoints = private_endpoints(platform)
    arm = endpoints.config.driver.transports["arm"]
    if arm.kind != "lcm":
        pytest.skip("arm transport is not LCM")
    server = SimServerProcess(endpoints).start()
    try:
        with endpoints.driver_class()(endpoints) as driver:
            for attempt in range(3):
                bus, received = _listen(arm)
                try:
                    q = driver.read_state().q
                    traj = _motion(platform, q)
                    hand = None
                    if "hand" in endpoints.config.driver.transports:
                        hand = driver.command_gripper(platform.gripper.synergy_names[0], 1.0, blocking=False)
                    motion = driver.execute(traj, blocking=False)
                    _, streamed, now = driver._running()  # the curve being streamed (ramped from the hold)
                    wall_t0 = time.time() - now
                    point = driver.splice_point(0.4)
                    cont = _onto(platform, point)
                    driver.splice(point, cont)
                    motion.wait(motion.duration + 10)
                    if hand is not None:
                        hand.wait(10)
                except DriverError as exc:
                    if attempt == 2 or not (robot_side_stalled(exc) or LATE in str(exc)):
                        raise
                    time.sleep(0.5)  # the simulated robot, another process on this machine, stalled
                    continue
                finally:
                    time.sleep(0.05)
                    bus.close()
                break
            np.testing.assert_allclose(driver.read_state().q, cont.q[-1], atol=0.02)
        out = server.stop()
        assert "command_faults" not in out  # the robot side's own check on every command
        assert len(received) > 50
        np.testing.assert_array_equal(received[-1][1], cont.q[-1])  # it ended holding the continuation's end
        pieces = [(streamed, 0.0), (cont, point.t)]
        assert _on_curve(received, pieces, wall_t0) < 1e-4  # what it received is the spliced curve ...
        assert _on_curve(received, [(streamed, 0.0)], wall_t0) > 0.01  # ... not the one it replaced
        for _, q, dq in received:
            assert np.all(np.abs(dq) <= platform.limits.velocity * (1 + 1e-9))
            assert np.all(q >= platform.limits.lower - 1e-6) and np.all(q <= platform.limits.upper + 1e-6)
    finally:
        server.kill()


# -- property: what a splice streams stays within the limits ---------------------------------------------------------
def _running(platform, rng) -> JointTrajectory:
    lim, n = platform.limits, platform.n_arm
    lo, hi = lim.lower + 0.1, lim.upper - 0.1
    q0 = rng.uniform(lo, hi)
    if rng.random() < 0.5:
        return JointTrajectory.linear(q0, np.clip(q0 + rng.normal(0, 0.4, n), lo, hi), lim.velocity,
                                      lim.acceleration, rng.uniform(0.2, 1.0))  # fmt: skip
    path = np.clip(q0 + np.cumsum(rng.normal(0, 0.05, (rng.integers(2, 30), n)), axis=0), lo, hi)
    return JointTrajectory.through(path, lim, scale=rng.uniform(0.3, 1.0))


def _candidate(platform, point: SplicePoint, rng) -> tuple[JointTrajectory, bool]:
    """A continuation from ``point`` and whether it is built by ``continuation`` (which must always be accepted)."""
    lim, n = platform.limits, platform.n_arm
    kind = rng.integers(0, 3)
    path = np.clip(point.q + np.cumsum(rng.normal(0, 0.05, (rng.integers(1, 25), n)), axis=0), lim.lower, lim.upper)
    if kind == 0:
        return continuation(platform, point, path, scale=rng.uniform(0.3, 1.0)), True
    if kind == 1:  # random Hermite from the point: steps, lying derivatives, speeds around the limits
        m = rng.integers(2, 8)
        t = np.concatenate([[0.0], np.cumsum(10.0 ** rng.uniform(-2.5, 0, m - 1))])
        q = np.vstack([point.q, point.q + np.cumsum(rng.normal(0, 10.0 ** rng.uniform(-4, -1.5), (m - 1, n)), 0)])
        dq = np.vstack([point.dq, rng.normal(0, 1, (m - 1, n)) * lim.velocity * 10.0 ** rng.uniform(-2, 0)])
        dq[-1] *= rng.integers(0, 2)
        return JointTrajectory(t, q, dq), False
    good = continuation(platform, point, path)  # one waypoint after the splice moved: just past a limit or not
    q = good.q.copy()
    i = rng.integers(1, min(4, len(q)))
    q[i] += rng.normal(0, 10.0 ** rng.uniform(-5, -2), n)
    return JointTrajectory(good.t, q, good.dq), False


def _splice_stream(traj, at, cont, period, rng):
    """Commands as the driver streams them after the splice, computed from the two curves (not ``spliced``):
    ``traj`` before ``at``, ``cont`` after, zero velocity and the end hold from its end; random phase and jitter."""
    phase = rng.uniform(0, period)
    k = np.arange(int(max(at - 0.1, 0.0) / period) - 1, int(np.ceil((at + cont.duration) / period)) + 4)
    times = phase + k * period + rng.uniform(0, JITTER * period, len(k)) * rng.integers(0, 2)
    times = times[times >= 0]
    q, dq = np.empty((len(times), traj.n)), np.empty((len(times), traj.n))
    before = times < at
    if before.any():
        q[before], dq[before] = _sample_all(traj, times[before])
    q[~before], dq[~before] = _sample_all(cont, times[~before] - at)
    dq[times >= at + cont.duration] = 0.0
    return times, q, dq


def test_no_accepted_splice_streams_commands_beyond_a_limit(platform):
    """Random running trajectories spliced at random moments (the very start, the last period, anywhere) onto random
    continuations; each accepted one is streamed and its finite differences checked by the test's own computation.
    Continuations built by ``continuation`` are always accepted."""
    rng = np.random.default_rng(18)
    P, names, lim = _period(platform), platform.arm_joints, platform.limits
    accepted = refused = built = 0
    deadline = time.monotonic() + 60  # bounded even on a starved machine
    for trial in range(600):
        if time.monotonic() > deadline:
            break
        traj = _running(platform, rng)
        at = traj.duration * rng.choice([rng.uniform(0, 1), 1e-3, 1 - 1e-4 * rng.random()])
        at = float(np.clip(at, 1e-6, traj.duration - 1e-6))
        point = SplicePoint(at, *traj.sample(at), traj.acceleration(at))
        try:
            cont, by_builder = _candidate(platform, point, rng)
        except Exception as exc:  # the builder may find no way within the limits; it says so
            assert "no continuation within the limits" in str(exc), exc
            continue
        try:
            check_splice(spliced(traj, at, cont), at, names, lim, P)
        except ValueError as exc:
            assert not by_builder, f"trial {trial}: a built continuation was refused: {exc}"
            refused += 1
            continue
        accepted += 1
        built += by_builder
        violation = _stream_violation(platform, *_splice_stream(traj, at, cont, P, rng))
        assert violation is None, f"trial {trial}: accepted, but streamed {violation}"
    print(f"{platform.name}: {accepted} accepted ({built} built), {refused} refused")
    assert accepted >= 100 and refused >= 50 and built >= 50, (accepted, refused, built)
