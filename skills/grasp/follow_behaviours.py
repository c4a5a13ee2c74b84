"""The reactive grasp tree's leaves (trees/grasp_dynamic.yaml): tracking in parallel with a following approach.

``WatchObject`` starts a live track from the confirmed pose; ``TrackObject`` feeds it frames until halted (it runs
beside ``Follow`` under a parallel); ``Follow`` executes the plan's approach and then the reach, re-adapting the rest
of the reach to the predicted object pose and splicing it into the running motion (skills/grasp/follow.py), switching
to another feasible trajectory when its own stops being feasible, and closes the hand moving with the object;
without a trusted prediction (the track lost, the object occluded) it goes on open loop with the last one. A halt
stops the arm (``MotionLeaf``). Code: ``target_moved_away`` (no trajectory of the repertoire is feasible at the
predicted pose: the tree takes a fresh look and plans again).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from typing import ClassVar

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.skills.grasp.behaviours import GRASP_PLAN, MAX_BEND, MotionLeaf, SkillLeaf
from qdgrasp.skills.grasp.flow import Candidates, Located, frozen
from qdgrasp.skills.grasp.follow_track import Watch
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import OBJECT, mission_scene
from qdgrasp.skills.tree import Failure, Port, register

WATCH = "qdgrasp.skills.grasp.follow_track:Watch"
MAX_LEAD = 1.0  # s: the splice lead grows with the time a re-adaptation takes (a loaded CPU), up to this


@register("WatchObject")
class WatchObject(SkillLeaf):
    """A live track of the object from its confirmed pose (the handle ``TrackObject`` feeds and ``Follow`` reads)."""

    inputs: ClassVar = {"estimate": Port(Located, required=True), "pose": Port(np.ndarray, required=True)}
    outputs: ClassVar = {"watch": Port(WATCH, required=True)}

    def work(self, progress, cancelled):
        located: Located = self.read("estimate")
        return {"watch": Watch(located.object, np.asarray(self.read("pose")), located.table)}


@register("TrackObject")
class TrackObject(SkillLeaf):
    """Track the watched object on every frame the camera gives, until halted (never succeeds on its own: it runs
    beside the motion). A lost track is recorded on the watch (``Follow`` then goes on open loop), not a failure."""

    inputs: ClassVar = {
        "watch": Port(WATCH, required=True),
        "decimate": Port(
            int, default=2, doc="every so many pixels of the camera's image (2: 320x240 of 640x480, ~3x the rate)"
        ),
    }

    def work(self, progress, cancelled):
        watch: Watch = self.read("watch")
        decimate = self.read("decimate")
        if decimate < 1:
            raise Failure("bad_input", f"decimate must be >= 1 (every so many pixels); found {decimate}")
        while not cancelled.is_set():
            with self.ctx.lock:
                frame = self.ctx.camera.read(decimate=decimate)
            state = watch.update(frame, now=self._now(frame.stamp))
            progress(f"{'lost' if state.lost else 'tracking'}: agreement {state.score:.2f}")
        raise Failure("halted", "tracking stopped")

    def _now(self, default: float) -> float:
        try:
            return self.ctx.driver.read_state().stamp
        except DriverError:
            return default


@dataclass
class _Pass:
    """How one followed motion ended: the trajectory as last spliced, the verdict and object pose it was adapted to,
    and, when the trajectory stopped fitting the object, the predicted pose to switch at."""

    traj: object
    verdict: object
    target: np.ndarray
    index: int
    switch_at: np.ndarray | None = None


@register("Follow")
class Follow(MotionLeaf):
    """Open the gripper, approach, reach to the closing waypoint and close the hand while the object moves: the
    approach's end and the rest of the reach re-adapted to the object's predicted pose (when the hand arrives) and
    spliced into the running motion, each join checked for collisions; the target frozen in the last ``freeze`` m;
    another feasible trajectory when this one stops being feasible; the hand moving with a moving object while the
    fingers close. Outputs the plan as executed (its lift re-adapted too) and the object pose the hand closed on."""

    inputs: ClassVar = {
        "plan": Port(GRASP_PLAN, required=True),
        "choice": Port(int, required=True, doc="the plan's repertoire trajectory"),
        "repertoire": Port(Repertoire, required=True),
        "candidates": Port(Candidates, required=True),
        "watch": Port(WATCH, required=True),
        "freeze": Port(float, default=0.03, doc="m: the target is frozen this close to the closing waypoint"),
        "period": Port(float, default=0.1, doc="s between re-adaptations"),
        "scale": Port(float, default=0.8, doc="fraction of the joint limits for the approach and the reach"),
        "close": Port(float, default=0.8, doc="s: the gripper's closing (CloseGripper's default)"),
    }
    outputs: ClassVar = {
        "followed": Port(GRASP_PLAN, required=True, doc="the plan as executed: reach and lift re-adapted"),
        "pose": Port(np.ndarray, required=True, doc="the object pose the hand closed on (predicted)"),
    }

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.follow import FollowConfig, Follower, FollowStats

        plan = self.read("plan")
        cfg = FollowConfig(freeze=self.read("freeze"), period=self.read("period"))
        stats = FollowStats(trajectories=[self.read("choice")])
        try:
            follower = Follower(self.ctx.platform, self.read("repertoire"), self.ctx.table_height)
            pose = follower.pose(self.read("candidates").pose)
            self._scene = mission_scene(self.ctx, follower.rep.object, pose, plan.synergy)
            self._hand = self._scene.gripper_links()  # the links that may touch the object closing on it
            self._lead, self._scale = cfg.lead, max(self.ctx.scale, min(1.0, self.read("scale")))
            self._opening = self._open_hand(plan.synergy)  # during the approach: 0.3 s sooner at the object
            out = self._follow(follower, plan, cfg, stats, progress, cancelled)
        finally:
            self._save(stats)
        progress(
            f"reached: {stats.splices} splices, {stats.switches} switches, {stats.replans} replans, "
            f"{stats.refused} refused, {stats.blind} blind"
        )
        return out

    # -- phases ----------------------------------------------------------------------------------------------------
    def _follow(self, follower, plan, cfg, stats, progress, cancelled) -> dict:
        """Approach (its end re-targeted as the object moves), then reach (its rest re-adapted); a pass per
        trajectory: a switch plans an approach to another one and starts over."""
        from qdgrasp.platforms.trajectory import JointTrajectory
        from qdgrasp.skills.grasp.execution import GraspPlan
        from qdgrasp.skills.grasp.follow import moved, worth_following

        drv, watch, limits, scale = self.ctx.driver, self.read("watch"), self.ctx.platform.limits, self._scale
        cands: Candidates = self.read("candidates")
        index, approach = self.read("choice"), self._approach(plan)
        reach_s = JointTrajectory.through(plan.reach.q, limits, scale).duration  # at the follow's pace
        target = follower.pose(cands.pose)
        while True:
            done = self._drive(follower, approach, index, None, None, target, cfg, stats, progress, cancelled, reach_s)
            index, target = done.index, done.target  # switched during the approach: another trajectory's first waypoint
            if done.switch_at is not None:
                index, approach = self._switch(follower, done.switch_at, cands, stats, cfg, plan, progress)
                target = follower.pose(done.switch_at)
                continue
            q_now, now = drv.read_state().q, self._clock()
            T_pred, trusted = watch.predict(now + reach_s, now)
            stats.blind += not trusted  # occluded (the hand above it, often): open loop on the last prediction
            if not worth_following(cfg, *moved(target, follower.pose(T_pred)), watch.speed):
                T_pred = target  # at rest where it was seen: the plan stands
            (v,) = follower.verdicts(T_pred, [index], q_now)
            if not v.feasible:
                stats.why_infeasible.append(f"{v.reason} (at the reach's start)")
                index, approach = self._switch(follower, T_pred, cands, stats, cfg, plan, progress)
                target = follower.pose(T_pred)
                continue
            rows, target = v.q[: v.closing + 1], follower.pose(T_pred)
            reach = JointTrajectory.through(np.vstack([q_now, rows]), limits, scale)
            lead_in = self._to_start(target, reach, now, cfg, stats)
            if lead_in is not None:  # planned to the re-adapted first waypoint: followed as an approach
                approach = lead_in
                continue
            self._hand_open()
            done = self._drive(
                follower, reach, index, [-1, *range(len(rows))], v, target, cfg, stats, progress, cancelled
            )
            if done.switch_at is not None:
                index, approach = self._switch(follower, done.switch_at, cands, stats, cfg, plan, progress)
                target = follower.pose(done.switch_at)
                continue
            break
        done = self._close_moving(follower, done, plan.synergy, cfg, stats, progress, cancelled)
        verdict, c = done.verdict, done.verdict.closing
        lift = JointTrajectory.through(verdict.q[c:], limits, self.ctx.scale)  # carrying: the plan's pace
        q_close = verdict.q[c]
        followed = GraspPlan(
            plan.approach, done.traj, lift, plan.synergy, plan.events, plan.scene, follower.tcp(q_close)
        )
        return {"followed": followed, "pose": frozen(done.target)}

    def _drive(
        self, follower, traj, index, marks, verdict, target, cfg, stats, progress, cancelled, after=0.0
    ) -> _Pass:
        """Execute ``traj`` re-adapting what is ahead of the arm to the object's predicted pose ``after`` s past its
        end. A reach (``marks``: the kept-waypoint index of each row of its path, -1 for the start) has its rest
        re-adapted up to the freeze; an approach (``marks`` None) has its end moved to the re-adapted first waypoint."""
        from qdgrasp.platforms.continuation import JoinCollides
        from qdgrasp.skills.grasp.follow import moved, passed_waypoint, worth_following

        drv, watch = self.ctx.driver, self.read("watch")
        reach = marks is not None
        path = traj.q[[0, -1]] if not reach else np.vstack([traj.q[0], verdict.q[: verdict.closing + 1]])
        motion, t_end = self._start(traj), traj.duration  # on the motion's clock (give or take the ramp)
        misses = 0  # consecutive cycles the trajectory was infeasible at the prediction
        while not motion.done:
            if cancelled.is_set():
                motion.cancel()
                raise Failure("halted", f"{'reach' if reach else 'approach'} cancelled")
            cancelled.wait(cfg.period)
            if motion.done or (reach and stats.frozen):
                continue
            asked, lead = self._clock(), self._lead
            try:
                point = drv.splice_point(lead)
            except DriverError:  # the motion ended (or is about to): nothing left to replace
                continue
            if reach and np.linalg.norm(follower.tcp(point.q)[:3, 3] - follower.tcp(path[-1])[:3, 3]) < cfg.freeze:
                stats.frozen = True
                continue
            now = self._clock()
            T_pred, trusted = watch.predict(now + self._lead + max(0.0, t_end - point.t) + after, now)
            if not trusted:
                stats.blind += 1
                continue
            d, a = moved(target, follower.pose(T_pred))
            if not worth_following(cfg, d, a, watch.speed):
                continue
            passed = passed_waypoint(path, marks, point.q) if reach else -1
            (v,) = follower.verdicts(T_pred, [index], point.q if reach else path[-1])
            if not v.feasible and len(stats.why_infeasible) < 8:
                xyz = ", ".join(f"{1e3 * x:.0f}" for x in T_pred[:3, 3])
                stats.why_infeasible.append(f"{v.reason} (object predicted at {xyz} mm, {d * 1e3:.0f} mm on)")
            misses = 0 if v.feasible else misses + 1
            switch_to = None
            if not v.feasible and not reach:  # the approach: onto another trajectory once the prediction holds
                stats.infeasible += 1
                found = self._early_switch(follower, T_pred, path[-1], misses, cfg, stats)
                if found is None:
                    continue
                switch_to, v = found
            elif not v.feasible:  # this trajectory no longer fits the object: stop and change
                stats.infeasible += 1
                motion.cancel()
                motion.wait(5.0)
                return _Pass(traj, verdict, target, index, switch_at=T_pred)
            # the reach goes on from the splice point (another IK branch there is no splice); the approach's end may
            # move as far as the object did (its join is checked for collisions, the driver checks its limits)
            rows = follower.remaining(v, passed, point.q, cfg.jump) if reach else v.q[:1]
            if rows is None:  # another IK branch: not a splice
                stats.infeasible += 1
                continue
            new_target = follower.pose(T_pred)
            try:
                cont = self._continuation(point, rows, asked + lead, touch=reach)
                motion = drv.splice(point, cont)
            except (DriverError, ValueError, JoinCollides) as exc:  # refused: the running motion goes on untouched
                stats.refused += 1
                stats.refusals.append(str(exc)[:200])
                continue
            finally:  # the splice point must stay ahead of the work between asking for it and splicing
                self._lead = min(MAX_LEAD, max(self._lead, 1.5 * (self._clock() - asked)))
            stats.splices += 1
            if switch_to is not None:
                index = switch_to
                stats.switches += 1
                stats.trajectories.append(index)
                progress(f"approach: switched to trajectory {index}")
            t_end, traj, path = point.t + cont.duration, cont, np.vstack([point.q, rows])
            if reach:
                marks = [-1, *range(passed + 1, passed + 1 + len(rows))]
            verdict, target = v, new_target
            what = "reach: re-adapted" if reach else "approach: re-targeted"
            progress(f"{what} ({stats.splices}), object moved {1e3 * d:.0f} mm")
        try:
            motion.wait(1.0)
        except DriverError as exc:
            raise Failure("driver_fault", f"{'reach' if reach else 'approach'}: {exc}") from None
        return _Pass(traj, verdict, target, index)

    def _close_moving(self, follower, done, synergy, cfg, stats, progress, cancelled) -> _Pass:
        """Close the hand; an object still moving is followed for ``cfg.close`` s while the fingers close (the closing
        waypoint re-adapted to where it will be then): the hand keeps the grasp's geometry, where a hand at rest has
        the object run on into a finger. The pass as closed on (the carried verdict and pose)."""
        from qdgrasp.platforms.trajectory import JointTrajectory
        from qdgrasp.skills.grasp.follow import moved, worth_following

        watch, drv = self.read("watch"), self.ctx.driver
        q_now, now = drv.read_state().q, self._clock()
        try:
            closing = drv.command_gripper(synergy, 1.0, blocking=False, duration=self.read("close"))
        except DriverError as exc:
            raise Failure("driver_fault", f"gripper: {exc}") from None
        T, trusted = watch.predict(now + cfg.close, now)
        motion = None
        if trusted and worth_following(cfg, *moved(done.target, follower.pose(T)), watch.speed):
            v = follower.from_closing(T, done.index, q_now)
            q_to = v.q[0] if v.feasible else None
            if q_to is not None and np.abs(q_to - q_now).max() <= cfg.jump:
                carry = JointTrajectory.through(np.vstack([q_now, q_to]), self.ctx.platform.limits, self._scale)
                carry = carry.stretched(max(1.0, cfg.close / carry.duration))  # the object's pace, not the limits'
                motion = self._start(carry)
                stats.carried = True
                done = _Pass(done.traj, v, follower.pose(T), done.index)
            else:
                stats.why_infeasible.append(f"the close, moving with the object: {v.reason or 'a branch jump'}")
        progress("closing" + (", moving with the object" if motion is not None else ""))
        for m in [x for x in (motion, closing) if x is not None]:
            while not m.done:
                if cancelled.is_set():
                    m.cancel()
                    raise Failure("halted", "the close cancelled")
                cancelled.wait(0.02)
            try:
                m.wait(1.0)
            except DriverError as exc:
                raise Failure("driver_fault", f"the close: {exc}") from None
        return done

    def _approach(self, plan):
        """The plan's approach, planned again from where the arm is when it is too far from its start."""
        from qdgrasp.skills.grasp.execution import deviation
        from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

        q, approach = self.ctx.driver.read_state().q, plan.approach
        if deviation(approach, q) <= MAX_BEND:
            return self._paced(approach)
        try:
            return plan_approach(plan.scene or mission_scene(self.ctx), q, approach.q[-1], scale=self._scale)
        except PlanningError as exc:
            raise Failure("no_plan", f"approach from the current configuration: {exc}") from None

    def _early_switch(self, follower, T_pred, q_end, misses, cfg, stats):
        """During the approach, (trajectory, verdict) to re-target it onto when the running trajectory has been
        infeasible at ``cfg.settle`` predictions in a row (one is a young track's guess): the nearest feasible one
        to the approach's end ``q_end`` (``Follower.switch``); None to go on as planned."""
        if misses < cfg.settle or stats.switches >= cfg.max_switches:
            return None
        cands: Candidates = self.read("candidates")
        return follower.switch(T_pred, cands.indices, q_end, exclude=stats.trajectories)

    def _to_start(self, target, reach, now, cfg, stats):
        """None when ``reach``'s first move (from the arm, ``now``, to the re-adapted first waypoint) is short and
        free of the object where it will be during that move (the reach starts with it), else an approach planned
        to the first waypoint (OMPL: a replan)."""
        from qdgrasp.platforms.continuation import JOIN_STEP

        q_now, q_first = reach.q[0], reach.q[1]
        jump = float(np.abs(q_first - q_now).max())
        hit = None
        if jump <= cfg.jump:
            ts = np.r_[np.arange(0.0, reach.t[1], JOIN_STEP), reach.t[1]]
            hit = self._hits_moving(np.array([reach.sample(float(t))[0] for t in ts]), ts, now, now)
            if hit is None:
                return None
        stats.why_infeasible.append(
            f"the reach's start: {jump:.2f} rad to its first waypoint" + ("" if hit is None else f", hits: {hit}")
        )
        if stats.replans >= cfg.max_replans:
            raise Failure("target_moved_away", f"the object kept moving away from {stats.replans} replanned approaches")
        stats.replans += 1
        return self._plan(target, q_now, q_first, "to the re-adapted first waypoint")

    def _hits_moving(self, Q, ts, at, now, touch: bool = False) -> str | None:
        """What the arm at configurations ``Q`` (each ``ts`` s after ``at``, the frames' clock) runs into, the object
        where the track predicts it at each of those moments (and the table): the hand may pass where the object
        will be once it has passed, not where it is then; None if nothing. ``touch``: the fingers may touch the
        object (the motion into the closing waypoint, where the filter allows it too)."""
        from qdgrasp.skills.grasp.plan import find_collision

        watch, hand = self.read("watch"), self._hand
        self._scene.allow_contact(OBJECT, hand, allowed=touch)
        try:
            for i in range(1, len(Q)):
                scene = self._at(watch.predict(at + float(ts[i]), now)[0])
                q = find_collision(scene, Q[i - 1 : i + 1])
                if q is not None:
                    return scene.check(q).reason
            return None
        finally:
            self._scene.allow_contact(OBJECT, hand, allowed=False)

    def _switch(self, follower, T_pred, cands, stats, cfg, plan, progress):
        """Another feasible trajectory at the predicted pose, the nearest in joint space, and an approach planned to
        it from here (OMPL): a switch and a replan; ``target_moved_away`` when there is none."""
        if stats.switches >= cfg.max_switches:
            raise Failure("target_moved_away", f"still infeasible after {stats.switches} trajectory switches")
        q_now = self.ctx.driver.read_state().q
        found = follower.switch(T_pred, cands.indices, q_now, exclude=stats.trajectories)
        if found is None:
            raise Failure("target_moved_away", "no trajectory of the repertoire is feasible at the predicted pose")
        k, v = found
        stats.switches += 1
        stats.replans += 1
        stats.trajectories.append(k)
        progress(f"switch to trajectory {k}")
        return k, self._plan(follower.pose(T_pred), q_now, v.q[0], f"approach to trajectory {k}")

    def _plan(self, target, q_from, q_to, what):
        """An approach (OMPL) from ``q_from`` with the object at ``target``, or where it is now when the arm at
        ``q_from`` is in the way of the predicted pose (the object comes to the hand: the start is free now);
        ``target_moved_away`` when the hand touches the object now (a fresh look, from home)."""
        from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

        scene = self._at(target)
        if scene.in_collision(q_from):
            now = self._clock()
            T_now, _ = self.read("watch").predict(now, now)
            scene = self._at(T_now)
            if scene.in_collision(q_from):
                raise Failure(
                    "target_moved_away", f"{what}: the hand is in the object's way: {scene.check(q_from).reason}"
                )
        try:
            return plan_approach(scene, q_from, q_to, scale=self._scale)
        except PlanningError as exc:
            raise Failure("no_plan", f"{what}: {exc}") from None

    def _at(self, T_W_O):
        """The follow's collision scene with the object at ``T_W_O``."""
        self._scene.move(OBJECT, np.asarray(T_W_O, float))
        return self._scene

    # -- driver ----------------------------------------------------------------------------------------------------
    def _start(self, traj):
        from qdgrasp.platforms.trajectory import TrajectoryError
        from qdgrasp.skills.grasp.execution import deviation, start_from

        q = self.ctx.driver.read_state().q
        off = deviation(traj, q)
        if off > MAX_BEND:
            raise Failure("bad_trajectory", f"the arm is {off:.3f} rad from the start of the motion")
        try:
            return self.ctx.driver.execute(start_from(traj, q) if off > 1e-4 else traj, blocking=False)
        except DriverError as exc:
            raise Failure("driver_fault", f"{exc}") from None
        except TrajectoryError as exc:
            raise Failure("bad_trajectory", f"{exc}") from None

    def _open_hand(self, synergy):
        """The gripper's opening to ``synergy``'s pre-shape, started (it runs beside the approach)."""
        try:
            return self.ctx.driver.command_gripper(synergy, 0.0, blocking=False, duration=0.3)
        except DriverError as exc:
            raise Failure("driver_fault", f"gripper: {exc}") from None

    def _hand_open(self) -> None:
        """Before the reach: the hand's opening has ended (long since, after an approach), or the driver's fault."""
        try:
            self._opening.wait(5.0)
        except DriverError as exc:
            raise Failure("driver_fault", f"gripper: {exc}") from None

    def _continuation(self, point, rows, at, touch: bool = False):
        """The continuation onto ``rows``, its join checked against the table and the moving object
        (``_hits_moving``; ``at``: the splice point's time on the frames' clock); ``touch``: ``rows`` end on the
        closing waypoint, and a join onto it may have the fingers on the object, as the filter allows."""
        from qdgrasp.platforms.continuation import continuation

        now, last = self._clock(), len(rows) - 1

        def collides(Q, ts, k):
            return self._hits_moving(Q, ts, at, now, touch=touch and k == last)

        return continuation(self.ctx.platform, point, rows, scale=self._scale, collides=collides)

    def _paced(self, traj):
        """The plan's approach (timed at the context's scale) run faster in time, uniformly, to the follow's scale
        (velocity x f, acceleration x f^2: the same path, every limit kept at ``scale``); as planned if the faster one
        fails the driver's check (it cannot, barring rounding: then the plan's is kept)."""
        from qdgrasp.platforms.trajectory import TrajectoryError, check_trajectory

        f = float(np.sqrt(self._scale / self.ctx.scale))
        if f <= 1.0 or traj.dq is None:
            return traj
        fast = traj.stretched(1.0 / f)
        p = self.ctx.platform
        try:
            check_trajectory(fast, p.arm_joints, p.limits, period=1.0 / float(p.config.driver.command_rate))
        except TrajectoryError:
            return traj
        return fast

    def _clock(self) -> float:
        """Now on the driver's clock (the one frame stamps share in simulation)."""
        return self.ctx.driver.read_state().stamp

    def _save(self, stats) -> None:
        path = self.ctx.save(f"follow_{time.monotonic_ns()}.json")
        if path is not None:
            watch = self.read("watch")
            path.write_text(json.dumps({**asdict(stats), "tracking": asdict(watch.stats())}, indent=1))
