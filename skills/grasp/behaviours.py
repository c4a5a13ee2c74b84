"""The grasp skill's behaviours: thin tree leaves over perception/, skills/grasp/ and the platform driver.

Every leaf does its work in a worker thread (``update`` never blocks), reports progress as its feedback, fails with
a reason code the trees' retries act on, and stops the robot when halted. Codes:

``not_found`` · ``ambiguous_name`` · ``unknown_object`` · ``no_pose`` · ``track_lost`` · ``no_repertoire`` ·
``bad_pose`` · ``no_feasible_trajectory`` · ``no_plan`` · ``no_more_candidates`` · ``driver_fault`` · ``grasp_failed`` ·
``no_ik``
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from py_trees.common import Status

from qdgrasp.errors import CameraLostError, DriverError, NotFoundError, PerceptionError
from qdgrasp.skills.grasp.adapt import AdaptError
from qdgrasp.skills.grasp.flow import AdaptedSet, Candidates, Located, Tried, frozen
from qdgrasp.skills.grasp.repertoire import Repertoire, RepertoireError, mission_repertoire
from qdgrasp.skills.grasp.scene import mission_scene
from qdgrasp.skills.grasp.select import DEFAULT_STRATEGY
from qdgrasp.skills.tree import Failure, Leaf, Port, register

if TYPE_CHECKING:  # the leaves import what they compute with when they run: loading a tree stays light (no torch)
    from qdgrasp.perception.pose import PoseEstimate
    from qdgrasp.platforms.camera import Frame
    from qdgrasp.platforms.trajectory import JointTrajectory
    from qdgrasp.skills.context import SkillContext
    from qdgrasp.skills.grasp.execution import GraspPlan

DETECTION = "qdgrasp.perception.detect:Detection"
FRAME = "qdgrasp.platforms.camera:Frame"
GRASP_PLAN = "qdgrasp.skills.grasp.execution:GraspPlan"

HOME_TOLERANCE = 0.02  # rad: already home
MAX_BEND = 0.1  # rad: a motion may be bent this far to start where the arm is (start_from); beyond, it is refused
# s the arm holds still before a second look at an object seen hanging at the hand: falling, it drops 44 cm meanwhile
HOLD_STILL_S = 0.3


class SkillLeaf(Leaf):
    """A leaf whose ``work(progress, cancelled)`` runs in a worker and returns its outputs as a dict; an output the
    work ``keep``s is written however the work ends (a record of what was attempted)."""

    def initialise(self) -> None:
        from qdgrasp.skills.context import SkillContext

        self._kept: dict[str, Any] = {}
        if not isinstance(self.context, SkillContext):
            raise Failure("no_context", f"{self.kind()} needs a SkillContext (run it from the mission executive)")
        self.start_work(self._run)

    def _run(self, progress, cancelled: threading.Event) -> dict[str, Any]:
        try:
            return self.work(progress, cancelled) or {}
        except DriverError as exc:  # stale or faulty state wherever it is read: one code, before or during a motion
            raise Failure("driver_fault", str(exc)) from None
        except CameraLostError as exc:  # wherever a frame is read: nothing to see, nothing to retry on
            raise Failure("camera_lost", str(exc)) from None

    def work(self, progress, cancelled: threading.Event) -> dict[str, Any] | None:
        raise NotImplementedError

    def keep(self, port: str, value: Any) -> None:
        """From the work: write output ``port`` when the work ends, in success or failure (the tick thread writes)."""
        self._kept[port] = value

    def update(self) -> Status:
        status = self.work_status()
        if status != Status.RUNNING:
            for port, value in self._kept.items():
                self.write(port, value)
        if status == Status.SUCCESS:
            for port, value in self.work_result().items():
                self.write(port, value)
            self.feedback_message = self.feedback_message or "done"
        return status

    @property
    def ctx(self) -> SkillContext:
        return self.context


class MotionLeaf(SkillLeaf):
    """A leaf that moves the robot: a halt stops the motion; a driver error fails it with ``driver_fault``."""

    def cancel(self) -> None:
        from qdgrasp.skills.context import SkillContext

        if isinstance(self.context, SkillContext):
            self.ctx.driver.stop()

    def run_motion(self, traj: JointTrajectory, what: str, progress, cancelled: threading.Event) -> None:
        """Execute ``traj`` (bent to start where the arm is, when contact moved it a little), polling for a halt."""
        from qdgrasp.platforms.trajectory import TrajectoryError
        from qdgrasp.skills.grasp.execution import deviation, start_from

        progress(f"{what}: {traj.duration:.1f} s")
        q = self.ctx.driver.read_state().q
        off = deviation(traj, q)
        if off > MAX_BEND:
            raise Failure("bad_trajectory", f"{what}: the arm is {off:.3f} rad from the start of the motion")
        if off > 1e-4:
            traj = start_from(traj, q)
        try:
            motion = self.ctx.driver.execute(traj, blocking=False)
            while not motion.done:
                if cancelled.is_set():
                    motion.cancel()
                    raise Failure("halted", f"{what} cancelled")
                progress(f"{what}: {motion.progress:.0%}")
                cancelled.wait(0.05)
            motion.wait(1.0)
        except DriverError as exc:
            raise Failure("driver_fault", f"{what}: {exc}") from None
        except TrajectoryError as exc:  # the driver's safety checks refused it: the arm did not move
            raise Failure("bad_trajectory", f"{what}: {exc}") from None

    def gripper(self, synergy: str, closing: float, duration: float) -> None:
        try:
            self.ctx.driver.command_gripper(synergy, closing, duration=duration)
        except DriverError as exc:
            raise Failure("driver_fault", f"gripper: {exc}") from None


# -- perception -------------------------------------------------------------------------------------------------
@register("Detect")
class Detect(SkillLeaf):
    """Find the named object in a fresh camera frame (name resolution, segmentation, ranking of the regions)."""

    inputs: ClassVar = {"object": Port(str, required=True, doc="object name, alias or phrase ('the red mug')")}
    outputs: ClassVar = {"detection": Port(DETECTION, required=True), "frame": Port(FRAME)}

    def work(self, progress, cancelled):
        from qdgrasp.perception.names import AmbiguousNameError

        frame = self.ctx.read_frame()
        try:
            det = self.ctx.detector.detect(frame, self.read("object"))
        except AmbiguousNameError as exc:
            raise Failure("ambiguous_name", str(exc)) from None
        except NotFoundError as exc:
            raise Failure("unknown_object", str(exc)) from None
        except PerceptionError as exc:
            raise Failure("not_found", str(exc)) from None
        progress(f"{det.object}: {len(det.candidates)} candidate region(s)")
        return {"detection": det, "frame": frame}


@register("EstimatePose")
class EstimatePose(SkillLeaf):
    """Ranked 6-DoF pose hypotheses of the detected object (depth agreement against its mesh)."""

    inputs: ClassVar = {"detection": Port(DETECTION, required=True), "frame": Port(FRAME, required=True)}
    outputs: ClassVar = {"estimate": Port(Located, required=True)}

    def work(self, progress, cancelled):
        from qdgrasp.perception.locate import estimate
        from qdgrasp.perception.presence import AbsentError

        frame, det = self.read("frame"), self.read("detection")
        try:
            est = estimate(frame, det)
        except AbsentError as exc:  # the presence decision: the best region is not the object
            raise Failure("not_found", str(exc)) from None
        except PerceptionError as exc:
            raise Failure("no_pose", str(exc)) from None
        progress(f"{len(est.hypotheses)} hypotheses, best agreement {est.best.score:.2f}")
        _save_frame(self.ctx, frame, est)
        return {"estimate": Located(est, det.table)}


@register("Track")
class Track(SkillLeaf):
    """Confirm the estimate on new frames: track it, fail ``track_lost`` when the depth stops agreeing (a wrong
    estimate, a moved or removed object) so the tree re-detects. Outputs the tracked pose and the plausible
    alternatives carried along with it."""

    inputs: ClassVar = {
        "estimate": Port(Located, required=True),
        "frames": Port(int, default=5, doc="frames the track must hold"),
        "ambiguity": Port(float, default=0.06, doc="alternatives within this agreement of the best are kept"),
    }
    outputs: ClassVar = {"pose": Port(np.ndarray, required=True), "hypotheses": Port(np.ndarray)}

    def work(self, progress, cancelled):
        from qdgrasp.perception.track import Tracker

        located: Located = self.read("estimate")
        est = located.estimate
        tracker = Tracker(est.object, est.best.T_W_O, located.table)
        state = None
        for k in range(self.read("frames")):
            if cancelled.is_set():
                raise Failure("halted", "tracking cancelled")
            with self.ctx.lock:
                frame = self.ctx.camera.read()
            state = tracker.update(frame)
            progress(f"frame {k + 1}: agreement {state.score:.2f}")
            if state.lost or state.frames_low:
                raise Failure("track_lost", f"{est.object}: the pose does not hold (agreement {state.score:.2f})")
        T = state.T_W_O
        moved = T @ np.linalg.inv(est.best.T_W_O)
        close = [h.T_W_O for h in est.hypotheses if h.score >= est.best.score - self.read("ambiguity")]
        return {"pose": frozen(T), "hypotheses": frozen(np.stack([moved @ h for h in close]))}  # read-only


# -- grasp planning ----------------------------------------------------------------------------------------------
@register("SelectRepertoire")
class SelectRepertoire(SkillLeaf):
    """The platform's repertoire for the object. The name is resolved first: an ambiguous or unknown name fails
    with its own code (``ambiguous_name``, ``unknown_object``), never as a missing repertoire."""

    inputs: ClassVar = {"object": Port(str, required=True)}
    outputs: ClassVar = {"repertoire": Port(Repertoire, required=True)}

    def work(self, progress, cancelled):
        from qdgrasp.perception.names import AmbiguousNameError, resolve_name

        try:
            name = resolve_name(self.read("object"))
        except AmbiguousNameError as exc:
            raise Failure("ambiguous_name", str(exc)) from None
        except (NotFoundError, PerceptionError) as exc:
            raise Failure("unknown_object", str(exc)) from None
        try:
            rep = mission_repertoire(self.ctx, name)
        except (RepertoireError, NotFoundError, PerceptionError) as exc:
            raise Failure("no_repertoire", str(exc)) from None
        progress(f"{rep.object}: {len(rep)} trajectories")
        return {"repertoire": rep}


@register("Adapt")
class Adapt(SkillLeaf):
    """Rigidly move every repertoire trajectory to each pose hypothesis (eq. 3), after choosing the symmetric
    equivalent nearest the training pose. The repertoire is the one for the face the object rests on (from the best
    hypothesis, ``objects.faces.face_of``), written to ``face_repertoire`` for the later steps."""

    inputs: ClassVar = {
        "repertoire": Port(Repertoire, required=True),
        "pose": Port(np.ndarray, required=True),
        "hypotheses": Port(np.ndarray),
    }
    outputs: ClassVar = {
        "adapted": Port(AdaptedSet, required=True),
        "face_repertoire": Port(Repertoire, doc="the repertoire of the face the object rests on (bind it)"),
    }

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.faces import repertoire_for_pose
        from qdgrasp.skills.grasp.feasible import adapt_to_hypotheses

        poses = self.read("hypotheses")
        poses = np.asarray(self.read("pose"))[None] if poses is None else np.asarray(poses)
        rep = repertoire_for_pose(self.ctx, self.read("repertoire"), poses[0], "face_repertoire" in self.bindings)
        try:
            adapted = adapt_to_hypotheses(rep, poses, self.ctx.table_height)
        except AdaptError as exc:
            raise Failure("bad_pose", str(exc)) from None
        progress(f"{len(rep)} trajectories (face {rep.face}) x {len(adapted)} pose hypotheses")
        return {"adapted": adapted, "face_repertoire": rep}


@register("Filter")
class Filter(SkillLeaf):
    """Keep the adapted trajectories that are IK-feasible, without joint jumps and collision-free (eq. 4), ranked:
    feasible under more pose hypotheses first, then by the strategy."""

    inputs: ClassVar = {
        "repertoire": Port(Repertoire, required=True),
        "adapted": Port(AdaptedSet, required=True),
        "strategy": Port(str, default=DEFAULT_STRATEGY),
        "keep": Port(int, default=10, doc="candidates handed to planning"),
        "previous": Port(Tried, doc="Plan's record for the last candidates: trajectories tried already go last"),
    }
    outputs: ClassVar = {"candidates": Port(Candidates, required=True)}

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.feasible import NoFeasibleTrajectory, find_candidates
        from qdgrasp.skills.grasp.select import SelectionError

        rep: Repertoire = self.read("repertoire")
        try:
            cands = find_candidates(
                self.ctx.platform,
                rep,
                self.read("adapted"),
                self.ctx.driver.read_state().q,
                self.ctx.table_height,
                self.read("strategy"),
                self.read("keep"),
                self.read("previous"),
                progress,
            )
        except NoFeasibleTrajectory as exc:
            raise Failure("no_feasible_trajectory", str(exc)) from None
        except SelectionError as exc:
            raise Failure("bad_input", str(exc)) from None
        return {"candidates": cands}


@register("Plan")
class Plan(SkillLeaf):
    """Plan the next untried candidate: a collision-free approach (OMPL) to its first waypoint, then the reach and
    the lift through its waypoints, all within the joint limits. Each activation moves on to the next candidate."""

    inputs: ClassVar = {
        "repertoire": Port(Repertoire, required=True),
        "candidates": Port(Candidates, required=True),
        "previous": Port(Tried, doc="this behaviour's own 'tried' output: the candidates planned already"),
    }
    outputs: ClassVar = {
        "plan": Port(GRASP_PLAN, required=True),
        "choice": Port(int),
        "tried": Port(Tried, required=True, doc="the candidates planned so far, this one included"),
    }

    @classmethod
    def check(cls, bindings):
        read, written = bindings.get("previous"), bindings.get("tried")
        if read != written:
            found = "it is unbound" if read is None else f"it reads {read}"
            return [
                f"input 'previous' must read {written}, the key output 'tried' writes ({found}): "
                "else every attempt plans the same candidate"
            ]
        return []

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.execution import make_plan
        from qdgrasp.skills.grasp.plan import PlanningError

        rep: Repertoire = self.read("repertoire")
        cands: Candidates = self.read("candidates")
        previous: Tried | None = self.read("previous")
        cand = cands.next(previous)
        if cand is None:
            raise Failure("no_more_candidates", "every feasible trajectory was tried")
        tried = (previous if previous is not None and previous.candidates is cands else Tried(cands)).plus(cand.index)
        self.keep("tried", tried)  # a trajectory that fails to plan counts as tried too
        t = rep.trajectories[cand.index]
        checker = mission_scene(self.ctx, rep.object, cands.pose, t.synergy)
        try:
            q_now = self.ctx.driver.read_state().q
            plan = make_plan(checker, cand.verdict, t.synergy, q_now, self.ctx.scale)
        except PlanningError as exc:
            raise Failure("no_plan", f"trajectory {cand.index}: {exc}") from None
        progress(f"trajectory {cand.index} ({t.synergy}): {plan.duration:.1f} s")
        _save_plan(self.ctx, plan, cand.index)
        return {"plan": plan, "choice": cand.index}


# -- motion ------------------------------------------------------------------------------------------------------
@register("Execute")
class Execute(MotionLeaf):
    """Open the gripper to the synergy's pre-shape, approach, and reach through the waypoints to the closing one."""

    inputs: ClassVar = {"plan": Port(GRASP_PLAN, required=True)}

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.execution import deviation
        from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

        plan: GraspPlan = self.read("plan")
        with self.ctx.lock:
            self.gripper(plan.synergy, 0.0, 0.3)
            approach = plan.approach
            q = self.ctx.driver.read_state().q
            if deviation(approach, q) > MAX_BEND:  # the arm is elsewhere: plan the approach from here
                scene = plan.scene if plan.scene is not None else mission_scene(self.ctx)  # the scene Plan used
                try:
                    approach = plan_approach(scene, q, approach.q[-1], scale=self.ctx.scale)
                except PlanningError as exc:
                    raise Failure("no_plan", f"approach from the current configuration: {exc}") from None
            self.run_motion(approach, "approach", progress, cancelled)
            off = deviation(plan.reach, self.ctx.driver.read_state().q)
            if off > MAX_BEND:  # the approach ended against something: another trajectory at this pose would too
                raise Failure(
                    "blocked",
                    f"approach: the arm stopped {off:.3f} rad short of the grasp's start: something is in the way "
                    "(the object nearer than it was seen?)",
                )
            self.run_motion(plan.reach, "reach", progress, cancelled)


@register("CloseGripper")
class CloseGripper(MotionLeaf):
    """Close the plan's synergy (or the one named)."""

    inputs: ClassVar = {
        "plan": Port(GRASP_PLAN),
        "synergy": Port(str),
        "duration": Port(float, default=0.8),
    }

    def work(self, progress, cancelled):
        synergy = self.read("synergy") or (self.read("plan").synergy if self.has("plan") else None)
        if synergy is None:
            raise Failure("bad_input", "CloseGripper needs a plan or a synergy")
        with self.ctx.lock:
            self.gripper(synergy, 1.0, self.read("duration"))


@register("Lift")
class Lift(MotionLeaf):
    """The repertoire trajectory's last segment: lift the object off the table."""

    inputs: ClassVar = {"plan": Port(GRASP_PLAN, required=True)}

    def work(self, progress, cancelled):
        with self.ctx.lock:
            self.run_motion(self.read("plan").lift, "lift", progress, cancelled)


@register("VerifyGrasp")
class VerifyGrasp(MotionLeaf):
    """Is the object in the hand? The fingers stopped short of the synergy's closing target (something is between
    them), and the camera: the object seen where it would be had it moved with the hand since the fingers closed, and
    no longer seen where it rested. Vision decides when it is conclusive (a handle hooked by closed fingers, a slip
    with the fingers still blocked); the fingers decide otherwise (the hand hides the object), unless they closed
    fully and the object is seen hanging at the hand: hooked, it swung or slid. Hanging is seen twice, the arm held
    still ``HOLD_STILL_S`` between the looks: a mug flung by the fingers passed the hand in flight (1 m/s) at the
    moment of one look."""

    inputs: ClassVar = {
        "plan": Port(GRASP_PLAN, required=True),
        "pose": Port(np.ndarray, doc="the object's pose when it was grasped (enables the camera's check)"),
        "object": Port(str),
        "margin": Port(float, default=0.02, doc="share of the finger range"),
    }

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.holding import SEEN, finger_shortfall, judge_hold

        plan: GraspPlan = self.read("plan")
        state = self.ctx.driver.read_state()
        shortfall = finger_shortfall(self.ctx.platform, plan.synergy, state.gripper)
        margin = self.read("margin")
        seen = hanging = None
        if self.ctx.live_camera and self.has("pose") and self.has("object"):
            frame = self.ctx.read_frame()
            tcp = self.ctx.platform.kinematics().fk(state.q)
            seen = self._seen(plan, tcp, frame)
            if shortfall < margin and max(seen) < SEEN:  # closed fully, the camera inconclusive: hanging?
                hanging = self._hanging(frame, tcp)
                if hanging:  # and still there after a moment: not in flight past the hand
                    with self.ctx.lock:
                        self.run_motion(_still(state.q, HOLD_STILL_S), "hold still", progress, cancelled)
                    hanging = self._hanging(self.ctx.read_frame(), tcp)
        held, why = judge_hold(shortfall, margin, seen, hanging)
        if not held:
            raise Failure("grasp_failed", why)
        progress(why)

    def _seen(self, plan: GraspPlan, tcp: np.ndarray, frame) -> tuple[float, float]:
        """Depth agreement of the object moved with the hand, and left where it was."""
        from qdgrasp.perception.names import resolve_name
        from qdgrasp.perception.track import Tracker
        from qdgrasp.skills.grasp.holding import moved_with_hand

        T_was = np.asarray(self.read("pose"))
        T_moved = moved_with_hand(T_was, _grasp_tcp(self.ctx, plan), tcp)
        name = resolve_name(self.read("object"))
        return tuple(Tracker(name, T, None).update(frame).score for T in (T_moved, T_was))

    def _hanging(self, frame, tcp: np.ndarray) -> bool:
        """Whether the object is seen hanging at the hand in ``frame`` (``holding.hanging_region``, its rules). Any
        region above the table counts, not only the detector's candidates: those must fit the object resting on the
        table, which a mug hanging by its handle does not (its top 30 cm up). The frame's robot pixels are marked
        (``SkillContext.read_frame``), so the fingers make no region."""
        from qdgrasp.objects.catalogue import load_object
        from qdgrasp.perception.names import resolve_name
        from qdgrasp.perception.segment import fit_table, segment_regions
        from qdgrasp.skills.grasp.holding import hanging_region

        model = load_object(resolve_name(self.read("object")))
        try:
            table = fit_table(frame)
            regions, _ = segment_regions(frame, table)
        except PerceptionError:
            return False
        return hanging_region(regions, table, tcp, model.rgba[:3], float(np.max(model.extents)))


def _still(q: np.ndarray, seconds: float):
    """A motion that holds the arm at ``q`` for ``seconds``."""
    from qdgrasp.platforms.trajectory import JointTrajectory

    q = np.asarray(q, float)
    return JointTrajectory(np.array([0.0, seconds]), np.stack([q, q]))


@register("ReturnHome")
class ReturnHome(MotionLeaf):
    """Open the gripper and move to the home configuration (a no-op motion when already there)."""

    inputs: ClassVar = {"configuration": Port(str, default="home"), "open": Port(bool, default=True)}

    def work(self, progress, cancelled):
        from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

        p = self.ctx.platform
        goal = p.configuration(self.read("configuration"))
        with self.ctx.lock:
            if self.read("open"):
                self.gripper(p.gripper.synergy_names[0], 0.0, 0.4)
            q = self.ctx.driver.read_state().q
            if np.abs(q - goal).max() < HOME_TOLERANCE:
                progress("already there")
                return
            try:
                traj = plan_approach(mission_scene(self.ctx), q, goal, scale=self.ctx.scale)
            except PlanningError as exc:
                raise Failure("no_plan", f"return {self.read('configuration')}: {exc}") from None
            self.run_motion(traj, f"return {self.read('configuration')}", progress, cancelled)


@register("MoveObject")
class MoveObject(MotionLeaf):
    """Carry the held object to ``place`` (x, y of the object origin on the table, yaw about z, rad), lower it
    onto the table and release it: the TCP keeps the grasp's offset to the object."""

    inputs: ClassVar = {
        "plan": Port(GRASP_PLAN, required=True),
        "pose": Port(np.ndarray, required=True, doc="object pose when it was grasped"),
        "place": Port(list, required=True, doc="[x, y] or [x, y, yaw]"),
        "clearance": Port(float, default=0.1, doc="height of the carry above the placed pose, m"),
    }

    def work(self, progress, cancelled):
        from qdgrasp.platforms.trajectory import JointTrajectory
        from qdgrasp.skills.grasp.holding import place_targets
        from qdgrasp.skills.grasp.plan import PlanningError, plan_approach

        p, plan = self.ctx.platform, self.read("plan")
        kin = p.kinematics()
        try:
            above, at = place_targets(
                self.read("pose"), _grasp_tcp(self.ctx, plan), self.read("place"), self.read("clearance")
            )
        except ValueError as exc:
            raise Failure("bad_input", str(exc)) from None
        with self.ctx.lock:
            q = self.ctx.driver.read_state().q
            q_above = _ik(kin, above, q, "above the place pose")
            q_place = _ik(kin, at, q_above, "the place pose")
            checker = mission_scene(self.ctx)
            try:
                carry = plan_approach(checker, q, q_above, scale=self.ctx.scale)
            except PlanningError as exc:
                raise Failure("no_plan", f"carry: {exc}") from None
            self.run_motion(carry, "carry", progress, cancelled)
            lim = p.limits
            self.run_motion(
                JointTrajectory.linear(q_above, q_place, lim.velocity, lim.acceleration, 0.15),
                "lower",
                progress,
                cancelled,
            )
            self.gripper(plan.synergy, 0.0, 0.6)
            self.run_motion(
                JointTrajectory.linear(q_place, q_above, lim.velocity, lim.acceleration, 0.15),
                "retreat",
                progress,
                cancelled,
            )


def _ik(kin, T: np.ndarray, seed: np.ndarray, what: str) -> np.ndarray:
    res = kin.ik(T, seed)
    if not res.success:
        raise Failure("no_ik", f"no IK solution for {what}")
    return res.q


def _grasp_tcp(ctx: SkillContext, plan: GraspPlan) -> np.ndarray:
    """The TCP when the fingers closed: Plan computed it; a plan made elsewhere without it gets it from FK."""
    return plan.grasp_tcp if plan.grasp_tcp is not None else ctx.platform.kinematics().fk(plan.reach.q[-1])


def _save_frame(ctx: SkillContext, frame: Frame, est: PoseEstimate) -> None:
    path = ctx.save(f"frame_{est.object}.png")
    if path is None:
        return
    from qdgrasp.skills.grasp.plot import draw_estimate

    draw_estimate(frame, est, path)


def _save_plan(ctx: SkillContext, plan: GraspPlan, index: int) -> None:
    path = ctx.save(f"plan_trajectory_{index}.png")
    if path is None:
        return
    from qdgrasp.skills.grasp.plot import plot_plan

    plot_plan(plan, ctx.platform, path)
