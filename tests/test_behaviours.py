"""Each grasp behaviour on its own: a simulated robot (SimDriver), fixed recorded camera frames, one leaf ticked
until it ends, its outputs read back from the blackboard; and the plain functions the leaves are thin over.

Per platform with a mug repertoire; the world is built once per platform and the tests run in file order
(perceive, then adapt, filter, plan, then move), each resetting the robot and the mug where it moves them.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from scipy.spatial.transform import Rotation

from qdgrasp.objects import load_object, rest_pose
from qdgrasp.platforms import available, load_platform
from qdgrasp.sim.camera import SimCamera
from qdgrasp.sim.sim_driver import SimDriver
from qdgrasp.sim.world import World
from qdgrasp.skills.context import SkillContext
from qdgrasp.skills.grasp import behaviours as b
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.execution import GraspPlan
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
from qdgrasp.skills.grasp.feasible import adapt_set, feasible_at
from qdgrasp.skills.grasp.flow import AdaptedSet, Candidate, Candidates, Located, Tried
from qdgrasp.skills.grasp.holding import SEEN, judge_hold, moved_with_hand, place_pose, place_targets
from qdgrasp.skills.grasp.repertoire import find_repertoire
from qdgrasp.skills.grasp.scene import collision_scene
from qdgrasp.skills.tree import TreeValidationError, load_tree

NEAR = 0.04  # m: a pose of the mug (8 cm across), not of something else; perception's accuracy is measured elsewhere
LIMIT_S = 300.0  # a bound on one behaviour's run, so that a hung worker fails the test instead of the suite


def _platforms_with(obj: str) -> list[str]:
    return [p for p in available() if (load_platform(p).folder / "repertoires" / f"{obj}.npz").exists()]


class FixedFrames:
    """A camera that shows recorded frames: ``show`` picks which; each read returns a fresh copy of it."""

    def __init__(self, frames: dict):
        self.frames, self.showing, self.reads = frames, next(iter(frames)), 0

    def show(self, name: str) -> None:
        self.showing = name

    def read(self):
        self.reads += 1
        f = self.frames[self.showing]
        return dataclasses.replace(f, T_W_C=f.T_W_C.copy())

    def close(self) -> None:
        pass


@dataclasses.dataclass
class Bench:
    platform: object
    world: World
    driver: SimDriver
    camera: FixedFrames
    ctx: SkillContext
    T_W_O: np.ndarray  # where the mug rests (simulation truth)
    rep: object


@pytest.fixture(scope="module", params=_platforms_with("mug"))
def bench(request):
    p = load_platform(request.param)
    rep = find_repertoire(p, "mug")
    camera = next(iter(p.config.cameras))
    with World(p, seed=0) as world:
        empty = SimCamera(world, camera).read()
        world.add_object("mug", rest_pose(load_object("mug"), xy=tuple(rep.T_W_Osim[:2, 3]), yaw=0.3), key="mug")
        world.step(120)
        frames = FixedFrames({"mug": SimCamera(world, camera).read(), "empty": empty})
        with SimDriver(p, world=world) as driver:
            ctx = SkillContext(p, driver, frames, world=world)
            yield Bench(p, world, driver, frames, ctx, world.object_pose("mug"), rep)


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def run(cls, ctx, inputs: dict | None = None, outputs=()) -> tuple[Status, dict, b.SkillLeaf]:
    """Tick one behaviour (inputs bound to literal values, outputs to keys of their name) until it finishes."""
    bindings = {**(inputs or {}), **{port: "{/out/" + port + "}" for port in outputs}}
    leaf = cls(cls.__name__, bindings, ctx)
    leaf.setup()
    deadline = time.monotonic() + LIMIT_S
    leaf.tick_once()
    while leaf.status == Status.RUNNING and time.monotonic() < deadline:
        time.sleep(0.01)
        leaf.tick_once()
    assert leaf.status != Status.RUNNING, f"{cls.__name__} still running after {LIMIT_S} s"
    bb = py_trees.blackboard.Blackboard
    written = {port: bb.get(f"/out/{port}") for port in outputs if bb.exists(f"/out/{port}")}
    return leaf.status, written, leaf


def failure_code(leaf) -> str:
    return py_trees.blackboard.Blackboard.get("/failure")["code"]


def home(bench: Bench) -> None:
    p = bench.platform
    bench.world.reset_robot(p.home, p.gripper.posture(p.gripper.default_synergy, 0.0))
    bench.driver.connect()  # holds the configuration it was reset to
    bench.world.set_object_pose("mug", bench.T_W_O)
    bench.world.step(60)


def perceived(bench: Bench):
    """Detect -> EstimatePose -> Track on the fixed frame with the mug: (Located, pose, hypotheses)."""
    bench.camera.show("mug")
    _, det, _ = run(b.Detect, bench.ctx, {"object": "mug"}, ("detection", "frame"))
    _, est, _ = run(b.EstimatePose, bench.ctx, det, ("estimate",))
    _, track, _ = run(b.Track, bench.ctx, est, ("pose", "hypotheses"))
    return est["estimate"], track["pose"], track["hypotheses"]


# -- perception ---------------------------------------------------------------------------------------------------
def test_detect_finds_the_mug_in_the_frame_and_outputs_that_frame(bench):
    bench.camera.show("mug")
    status, out, _ = run(b.Detect, bench.ctx, {"object": "the mug"}, ("detection", "frame"))
    assert status == Status.SUCCESS
    assert out["detection"].object == "mug"
    assert np.isfinite(out["frame"].depth).any()
    centroid = out["detection"].best.centroid
    assert np.linalg.norm(centroid[:2] - bench.T_W_O[:2, 3]) < 0.05, "the best region is where the mug stands"


def test_detect_fails_not_found_on_an_empty_table_and_unknown_object_on_a_bad_name(bench):
    bench.camera.show("empty")
    status, _, leaf = run(b.Detect, bench.ctx, {"object": "mug"}, ("detection", "frame"))
    assert status == Status.FAILURE and failure_code(leaf) == "not_found"
    status, _, leaf = run(b.Detect, bench.ctx, {"object": "teapot of dreams"}, ("detection", "frame"))
    assert status == Status.FAILURE and failure_code(leaf) == "unknown_object"


def test_detect_takes_no_link_of_the_robot_for_an_object(bench):
    """Unmarked, an empty table's frame shows the FR3's base as 'a power drill' (size fit 0.64) and 'a bowl', the
    SIH hand at home as 'a power drill': Detect reads frames with the robot's pixels marked from the joint state."""
    bench.camera.show("empty")
    for name in ("power_drill", "bowl", "mug", "tomato_soup_can", "pudding_box"):
        status, _, leaf = run(b.Detect, bench.ctx, {"object": name}, ("detection", "frame"))
        assert status == Status.FAILURE and failure_code(leaf) == "not_found", f"{name} found on an empty table"
    bench.camera.show("mug")
    _, out, _ = run(b.Detect, bench.ctx, {"object": "mug"}, ("detection", "frame"))
    assert out["frame"].robot is not None and out["frame"].robot.any(), "the frame Detect passes on is marked"
    assert not (out["frame"].robot & out["detection"].best.mask).any()


def test_frames_are_marked_from_a_live_camera_and_a_driver_that_answers(bench):
    bench.camera.show("mug")
    assert bench.ctx.read_frame().robot.any()
    recorded = dataclasses.replace(bench.ctx, live_camera=False)  # a recording shows the robot as it was
    assert recorded.read_frame().robot is None
    dead = dataclasses.replace(bench.ctx, driver=SimDriver(bench.platform, world=bench.world))  # never connected
    status, _, leaf = run(b.Detect, dead, {"object": "mug"}, ("detection", "frame"))
    assert status == Status.FAILURE and failure_code(leaf) == "driver_fault"


def test_estimate_pose_locates_the_mug_and_carries_the_detections_table(bench):
    bench.camera.show("mug")
    _, det, _ = run(b.Detect, bench.ctx, {"object": "mug"}, ("detection", "frame"))
    status, out, _ = run(b.EstimatePose, bench.ctx, det, ("estimate",))
    assert status == Status.SUCCESS
    located = out["estimate"]
    assert isinstance(located, Located) and located.object == "mug"
    assert located.table is det["detection"].table, "the table plane travels as a field, not through stats"
    assert np.linalg.norm(located.estimate.best.T_W_O[:3, 3] - bench.T_W_O[:3, 3]) < NEAR
    with pytest.raises(dataclasses.FrozenInstanceError):
        located.table = None


def test_track_holds_on_unchanged_frames_and_is_lost_when_the_mug_is_gone(bench):
    located, pose, hypotheses = perceived(bench)
    assert np.linalg.norm(pose[:3, 3] - bench.T_W_O[:3, 3]) < NEAR
    assert hypotheses.shape[1:] == (4, 4) and len(hypotheses) >= 1
    np.testing.assert_allclose(hypotheses[0], pose, atol=1e-9)  # the best moved with the track
    bench.camera.show("empty")
    status, _, leaf = run(b.Track, bench.ctx, {"estimate": located}, ("pose", "hypotheses"))
    assert status == Status.FAILURE and failure_code(leaf) == "track_lost"


# -- grasp planning -----------------------------------------------------------------------------------------------
def test_select_repertoire_resolves_the_name_first(bench):
    status, out, _ = run(b.SelectRepertoire, bench.ctx, {"object": "the mug"}, ("repertoire",))
    assert status == Status.SUCCESS and out["repertoire"].object == "mug" and len(out["repertoire"]) > 0
    status, _, leaf = run(b.SelectRepertoire, bench.ctx, {"object": "box"}, ("repertoire",))
    assert status == Status.FAILURE and failure_code(leaf) == "ambiguous_name"


def test_adapt_outputs_the_symmetric_equivalent_poses_and_every_trajectory_under_each(bench):
    rep = bench.rep
    poses = np.stack([bench.T_W_O, bench.T_W_O @ _shift(0.01)])
    status, out, _ = run(b.Adapt, bench.ctx, {"repertoire": rep, "pose": poses[0], "hypotheses": poses}, ("adapted",))
    assert status == Status.SUCCESS
    a = out["adapted"]
    assert isinstance(a, AdaptedSet) and len(a) == 2 and a.indices == tuple(range(len(rep)))
    S = load_object("mug").symmetry.transforms()
    for h in range(2):  # the chosen pose is one of the symmetric equivalents of the perceived one
        assert min(np.abs(a.poses[h] - poses[h] @ s).max() for s in S) < 1e-9
        k = len(rep) // 2
        np.testing.assert_allclose(a.tcp[h][k], adapt(rep.trajectories[k].tcp_poses, rep.T_W_Osim, a.poses[h]))
    with pytest.raises(ValueError):
        a.poses[0, 0, 3] = 1.0  # read-only: nobody downstream changes it


def test_adapt_refuses_a_pose_under_the_table(bench):
    T = bench.T_W_O.copy()
    T[2, 3] = -0.2
    status, _, leaf = run(b.Adapt, bench.ctx, {"repertoire": bench.rep, "pose": T}, ("adapted",))
    assert status == Status.FAILURE and failure_code(leaf) == "bad_pose"


def _shift(dx: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = dx
    return T


def _adapted(bench: Bench, T: np.ndarray | None = None) -> AdaptedSet:
    _, out, _ = run(
        b.Adapt, bench.ctx, {"repertoire": bench.rep, "pose": bench.T_W_O if T is None else T}, ("adapted",)
    )
    return out["adapted"]


def test_filter_ranks_feasible_candidates_and_puts_the_tried_ones_last(bench):
    home(bench)
    adapted = _adapted(bench)
    status, out, _ = run(b.Filter, bench.ctx, {"repertoire": bench.rep, "adapted": adapted, "keep": 4}, ("candidates",))
    assert status == Status.SUCCESS
    cands = out["candidates"]
    assert isinstance(cands, Candidates) and len(cands) == 4
    assert all(c.verdict.feasible for c in cands.items)
    np.testing.assert_allclose(cands.pose, adapted.best)  # planned for the pose Adapt chose
    tried = Tried(cands, cands.indices[:2])
    _, again, _ = run(
        b.Filter,
        bench.ctx,
        {"repertoire": bench.rep, "adapted": adapted, "keep": 4, "previous": tried},
        ("candidates",),
    )
    assert again["candidates"].indices == (*cands.indices[2:], *cands.indices[:2])


def test_filter_fails_with_no_feasible_trajectory_out_of_reach_and_bad_input_for_an_unknown_strategy(bench):
    home(bench)
    far = bench.T_W_O.copy()
    far[:2, 3] = [3.0, 0.0]
    status, _, leaf = run(
        b.Filter, bench.ctx, {"repertoire": bench.rep, "adapted": _adapted(bench, far)}, ("candidates",)
    )
    assert status == Status.FAILURE and failure_code(leaf) == "no_feasible_trajectory"
    inputs = {"repertoire": bench.rep, "adapted": _adapted(bench), "strategy": "luck"}
    status, _, leaf = run(b.Filter, bench.ctx, inputs, ("candidates",))
    assert status == Status.FAILURE and failure_code(leaf) == "bad_input"


def _candidates(bench: Bench, keep: int = 3) -> Candidates:
    _, out, _ = run(
        b.Filter, bench.ctx, {"repertoire": bench.rep, "adapted": _adapted(bench), "keep": keep}, ("candidates",)
    )
    return out["candidates"]


def test_plan_plans_the_next_untried_candidate_and_records_it_on_its_own_port(bench):
    home(bench)
    cands = _candidates(bench)
    before = cands.items
    status, first, _ = run(
        b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": cands}, ("plan", "choice", "tried")
    )
    assert status == Status.SUCCESS
    assert first["choice"] == cands.indices[0] and first["tried"].of(cands) == cands.indices[:1]
    plan = first["plan"]
    assert isinstance(plan, GraspPlan) and plan.synergy == bench.rep.trajectories[first["choice"]].synergy
    np.testing.assert_allclose(plan.grasp_tcp, bench.platform.kinematics().fk(plan.reach.q[-1]))
    inputs = {"repertoire": bench.rep, "candidates": cands, "previous": first["tried"]}
    _, second, _ = run(b.Plan, bench.ctx, inputs, ("plan", "choice", "tried"))
    assert second["choice"] == cands.indices[1] and second["tried"].of(cands) == cands.indices[:2]
    assert cands.items is before, "Plan does not replace or change the candidates it read"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cands.items[0].tried = True
    done = Tried(cands, cands.indices)
    status, _, leaf = run(b.Plan, bench.ctx, {**inputs, "previous": done}, ("plan", "choice", "tried"))
    assert status == Status.FAILURE and failure_code(leaf) == "no_more_candidates"
    fresh = _candidates(bench)  # a record about another set counts for nothing in this one
    _, out, _ = run(b.Plan, bench.ctx, {**inputs, "candidates": fresh, "previous": done}, ("plan", "choice", "tried"))
    assert out["choice"] == fresh.indices[0] and out["tried"].of(fresh) == fresh.indices[:1]


def test_plan_records_a_candidate_that_fails_to_plan_as_tried(bench):
    home(bench)
    cands = _candidates(bench, keep=2)
    c = cands.items[0]
    blocked = dataclasses.replace(c.verdict, q=np.vstack([c.verdict.q[:1] + 50.0, c.verdict.q[1:]]))  # beyond limits
    bad = Candidates(cands.object, cands.pose, (Candidate(c.index, blocked), *cands.items[1:]))
    status, out, leaf = run(
        b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": bad}, ("plan", "choice", "tried")
    )
    assert status == Status.FAILURE and failure_code(leaf) == "no_plan"
    assert out["tried"].of(bad) == (c.index,), "the retry moves on to the next candidate"


def test_a_tree_whose_plan_does_not_read_back_its_tried_record_is_refused(tmp_path):
    tree = tmp_path / "t.yaml"
    tree.write_text(
        "tree:\n  behaviour: Plan\n  inputs: {repertoire: '{r}', candidates: '{c}'}\n"
        "  outputs: {plan: '{p}', tried: '{tried}'}\n"
    )
    with pytest.raises(TreeValidationError, match="input 'previous' must read"):
        load_tree(tree)


# -- motion -------------------------------------------------------------------------------------------------------
def test_execute_close_lift_then_verify_holds_the_mug(bench):
    home(bench)
    cands = _candidates(bench, keep=4)
    ctx = dataclasses.replace(bench.ctx, live_camera=False)  # the fixed frames do not show the lift: fingers decide
    tried = None
    for _ in range(len(cands)):
        inputs = {"repertoire": bench.rep, "candidates": cands, **({"previous": tried} if tried else {})}
        status, out, _ = run(b.Plan, ctx, inputs, ("plan", "choice", "tried"))
        tried = out["tried"]
        if status == Status.SUCCESS:
            break
    plan = out["plan"]
    for leaf in (b.Execute, b.CloseGripper, b.Lift):
        status, _, done = run(leaf, ctx, {"plan": plan})
        assert status == Status.SUCCESS, done.feedback_message
    np.testing.assert_allclose(bench.driver.read_state().q, plan.lift.q[-1], atol=0.05)
    status, _, leaf = run(b.VerifyGrasp, ctx, {"plan": plan, "pose": bench.T_W_O, "object": "mug"})
    held = bench.world.contacts(bench.world.robot, bench.world.object_body("mug"))
    assert (status == Status.SUCCESS) == bool(held), leaf.feedback_message


def test_verify_grasp_fails_when_the_fingers_closed_on_nothing(bench):
    home(bench)
    cands = _candidates(bench, keep=2)
    _, out, _ = run(b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": cands}, ("plan", "choice", "tried"))
    ctx = dataclasses.replace(bench.ctx, live_camera=False)
    assert run(b.CloseGripper, ctx, {"plan": out["plan"]})[0] == Status.SUCCESS  # at home: in free air
    status, _, leaf = run(b.VerifyGrasp, ctx, {"plan": out["plan"]})
    assert status == Status.FAILURE and failure_code(leaf) == "grasp_failed"
    assert "closed on nothing" in leaf.feedback_message


def test_an_approach_that_runs_into_something_fails_blocked_and_leaves_the_arm_still(bench):
    # an obstacle the plan did not know (a fixed block where the hand arrives: the object nearer than it was seen)
    # stops the approach short of the reach's start; the next trajectory at the same pose would meet it too, so the
    # code is one the grasp tree answers with a fresh look, not bad_trajectory
    import pybullet as pb

    home(bench)
    cands = _candidates(bench, keep=2)
    _, out, _ = run(b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": cands}, ("plan", "choice", "tried"))
    plan, w = out["plan"], bench.world
    tcp = bench.platform.kinematics().fk(plan.approach.q[-1])[:3, 3]
    shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.03] * 3, physicsClientId=w.client)
    block = pb.createMultiBody(0.0, shape, basePosition=tcp.tolist(), physicsClientId=w.client)
    try:
        status, _, leaf = run(b.Execute, bench.ctx, {"plan": plan})
        assert status == Status.FAILURE and failure_code(leaf) == "blocked", leaf.feedback_message
        assert "short of the grasp's start" in leaf.feedback_message
        assert w.contacts(w.robot, block), "the arm did not reach the block"
        q = bench.driver.read_state().q
        w.step(120)
        np.testing.assert_allclose(bench.driver.read_state().q, q, atol=0.01)  # no motion left running
    finally:
        pb.removeBody(block, physicsClientId=w.client)
        home(bench)


WHERE = [
    "hanging in the hand",
    "hanging on its side",
    "falling past the hand",
    "pushed along the table",
    "knocked off",
    "still there",
    "standing on a box under the hand",
]


@pytest.mark.parametrize("where", WHERE)
def test_verify_grasp_with_the_fingers_closed_looks_for_the_mug_at_the_hand(bench, where):
    # Fingers closed fully (in free air, 25 cm above the mug) and the mug not where it rested: held only where the
    # live camera sees it hanging at the hand (a handle hooked, the mug slid in the hand; on its side, a region whose
    # size fits no mug resting on a table); pushed along the table, knocked off it (out of view: no evidence of a
    # grasp) or left where it was, it is not; nor standing on a box under the hand (off the table, of its hue, at
    # the hand, but not hanging); nor falling past the hand (seen hanging once, gone after the arm held still).
    import pybullet as pb

    home(bench)
    p, kin = bench.platform, bench.platform.kinematics()
    cands = _candidates(bench, keep=2)
    _, out, _ = run(b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": cands}, ("plan", "choice", "tried"))
    lifted = kin.fk(p.home)
    lifted[:3, 3] = bench.T_W_O[:3, 3] + [0, 0, 0.25]
    q = kin.ik(lifted, p.home)
    assert q.success
    bench.world.reset_robot(q.q, p.gripper.posture(p.gripper.default_synergy, 0.0))
    bench.driver.connect()
    camera = SimCamera(bench.world, next(iter(p.config.cameras)))
    ctx = dataclasses.replace(bench.ctx, camera=camera, live_camera=True)
    assert run(b.CloseGripper, ctx, {"plan": out["plan"]})[0] == Status.SUCCESS
    T = bench.T_W_O.copy()
    if where == "hanging on its side":
        T[:3, :3] = Rotation.from_euler("x", 80, degrees=True).as_matrix() @ T[:3, :3]
    T[:3, 3] = {
        "hanging in the hand": lifted[:3, 3] - [0, 0, 0.12],
        "hanging on its side": lifted[:3, 3] - [0, 0, 0.09],
        "falling past the hand": lifted[:3, 3] - [0, 0, 0.12],
        "pushed along the table": T[:3, 3] + [0.06, -0.05, 0],
        "knocked off": T[:3, 3] + [0, 3.0, -1.0],
        "still there": T[:3, 3],
        "standing on a box under the hand": T[:3, 3] + [0.0, 0.03, 0.0],
    }[where]
    if where.startswith("standing on a box"):  # the box on its end, the mug on top: its centre 8-10 cm from the TCP
        box = load_object("pudding_box")
        T_box = rest_pose(box, xy=tuple(T[:2, 3]), yaw=0.0, face=2)
        T[2, 3] += (box.mesh.vertices @ T_box[:3, :3].T + T_box[:3, 3])[:, 2].max() + 0.001
        bench.world.add_object("pudding_box", T_box, key="support")
    w, hook = bench.world, None
    try:
        w.set_object_pose("mug", T)  # VerifyGrasp steps the world only while the arm holds still for its second look
        if where.startswith("hanging"):  # hooked: held where it hangs
            hook = pb.createConstraint(
                w.object_body("mug"),
                -1,
                -1,
                -1,
                pb.JOINT_FIXED,
                [0, 0, 0],
                [0, 0, 0],
                T[:3, 3].tolist(),
                childFrameOrientation=Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
                physicsClientId=w.client,
            )
        status, _, leaf = run(b.VerifyGrasp, ctx, {"plan": out["plan"], "pose": bench.T_W_O, "object": "mug"})
    finally:
        if hook is not None:
            pb.removeConstraint(hook, physicsClientId=w.client)
        w.set_object_pose("mug", bench.T_W_O)
        if "support" in w.objects:
            w.remove_object("support")
    assert (status == Status.SUCCESS) == where.startswith("hanging"), leaf.feedback_message
    if where == "falling past the hand":  # the first look saw it hanging: only the second one told
        assert "closed on nothing" in leaf.feedback_message


def test_close_gripper_closes_the_named_synergy_and_needs_one(bench):
    home(bench)
    g = bench.platform.gripper
    synergy = g.synergy_names[-1]
    assert run(b.CloseGripper, bench.ctx, {"synergy": synergy})[0] == Status.SUCCESS
    want, got = g.posture(synergy, 1.0), bench.driver.read_state().gripper
    assert max(abs(got[j] - want[j]) for j in g.actuated) < 0.03, "closed in free air"
    status, _, leaf = run(b.CloseGripper, bench.ctx)
    assert status == Status.FAILURE and failure_code(leaf) == "bad_input"


def test_return_home_goes_home_and_is_a_no_op_there(bench):
    home(bench)
    p = bench.platform
    status, _, leaf = run(b.ReturnHome, bench.ctx)
    assert status == Status.SUCCESS and leaf.feedback_message == "already there"
    away = p.home.copy()
    away[0] += 0.3
    bench.world.reset_robot(away)
    bench.driver.connect()
    status, _, leaf = run(b.ReturnHome, bench.ctx)
    assert status == Status.SUCCESS, leaf.feedback_message
    assert np.abs(bench.driver.read_state().q - p.home).max() < 0.02


def test_move_object_refuses_a_bad_place_before_moving(bench):
    home(bench)
    cands = _candidates(bench, keep=2)
    _, out, _ = run(b.Plan, bench.ctx, {"repertoire": bench.rep, "candidates": cands}, ("plan", "choice", "tried"))
    q0 = bench.driver.read_state().q
    status, _, leaf = run(b.MoveObject, bench.ctx, {"plan": out["plan"], "pose": bench.T_W_O, "place": [0.5]})
    assert status == Status.FAILURE and failure_code(leaf) == "bad_input"
    assert np.abs(bench.driver.read_state().q - q0).max() < 1e-3


# -- the functions the leaves are thin over -----------------------------------------------------------------------
def _yaw(a: float, xyz=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = xyz
    return T


def test_judge_hold_lets_a_conclusive_look_overrule_the_fingers():
    assert judge_hold(0.3, 0.02, None)[0] is True  # blocked fingers, no look
    assert judge_hold(0.0, 0.02, None)[0] is False  # closed on nothing
    assert judge_hold(0.0, 0.02, (SEEN + 0.1, 0.1))[0] is True  # a hooked handle: closed fingers, seen in the hand
    assert judge_hold(0.3, 0.02, (0.1, SEEN + 0.1))[0] is False  # blocked fingers, but the mug is still on the table
    assert judge_hold(0.3, 0.02, (0.1, 0.1))[0] is True  # an inconclusive look: the fingers decide
    # closed fully, the look inconclusive: a region like the object hanging at the hand decides (a hooked mug slid)
    assert judge_hold(0.0, 0.02, (0.0, 0.05), hanging=True)[0] is True
    assert judge_hold(0.0, 0.02, (0.0, 0.05), hanging=False)[0] is False
    assert judge_hold(0.0, 0.02, (0.0, 0.05))[0] is False  # nobody looked


def test_moved_with_hand_and_place_targets_keep_the_grasp_offset():
    T_W_O = _yaw(0.4, (0.5, 0.1, 0.05))
    T_tcp = T_W_O @ _yaw(-1.0, (0.0, 0.03, 0.08))  # the TCP somewhere on the object
    lifted = _yaw(0.2, (0.02, -0.01, 0.15)) @ T_tcp
    moved = moved_with_hand(T_W_O, T_tcp, lifted)
    np.testing.assert_allclose(np.linalg.inv(moved) @ lifted, np.linalg.inv(T_W_O) @ T_tcp, atol=1e-12)
    above, at = place_targets(T_W_O, T_tcp, [0.3, -0.2, 0.5], clearance=0.1)
    placed = place_pose(T_W_O, [0.3, -0.2, 0.5])
    np.testing.assert_allclose(placed[:3, 3], [0.3, -0.2, 0.05 + 0.005])
    np.testing.assert_allclose(placed[:3, :3], _yaw(0.9)[:3, :3], atol=1e-12)  # turned by the yaw asked
    np.testing.assert_allclose(np.linalg.inv(placed) @ at, np.linalg.inv(T_W_O) @ T_tcp, atol=1e-12)
    np.testing.assert_allclose(above[:3, 3] - at[:3, 3], [0, 0, 0.1], atol=1e-12)
    with pytest.raises(ValueError, match=r"\[x, y\]"):
        place_pose(T_W_O, [0.3])


@pytest.mark.parametrize("platform_name", _platforms_with("mug"))
def test_feasible_at_gives_the_same_verdicts_in_one_batch_as_pose_by_pose(platform_name):
    p = load_platform(platform_name)
    rep = find_repertoire(p, "mug")
    poses = np.stack(
        [rep.T_W_Osim, _yaw(0.0, (0.05, -0.04, 0.0)) @ rep.T_W_Osim, _yaw(0.0, (2.0, 0, 0)) @ rep.T_W_Osim]
    )
    picks = [0, len(rep) // 3, len(rep) - 1]
    filt = FeasibilityFilter(p, collision_scene(p))
    grid = feasible_at(filt, rep, poses, picks)
    assert len(grid) == 3 and all(len(row) == 3 for row in grid)
    assert not any(v.feasible for v in grid[2]), "2 m away: out of reach"
    for i, T in enumerate(poses):
        one = feasible_at(filt, rep, adapt_set(rep, T, picks))[0]
        assert [v.feasible for v in one] == [v.feasible for v in grid[i]]


def test_collision_scene_holds_the_table_the_object_and_the_pre_shape(platform):
    p = platform
    at_hand = p.kinematics().fk(p.home)
    box = load_object("cracker_box")  # 21 cm tall: centred on the TCP, it cannot fit between open fingers
    centred = at_hand.copy()
    centred[:3, 3] -= at_hand[:3, :3] @ box.mesh.vertices.mean(axis=0)
    assert collision_scene(p, 0.0, "cracker_box", centred).in_collision(p.home)
    assert not collision_scene(p, 0.0).in_collision(p.home)
    assert not collision_scene(p, 0.0, "mug", _yaw(0.0, (0.5, 0.0, 0.0))).in_collision(p.home)
    assert collision_scene(p, float(at_hand[2, 3])).in_collision(p.home)  # the table top through the hand
    synergy = p.gripper.synergy_names[-1]
    shaped = collision_scene(p, 0.0, synergy=synergy)
    bare = collision_scene(p, 0.0)
    bare.set_gripper(p.gripper.posture(synergy, 0.0))
    probe = np.linspace(p.home, p.home + 0.3, 5)
    assert [shaped.in_collision(q) for q in probe] == [bare.in_collision(q) for q in probe]


def test_tried_counts_only_for_its_own_candidate_set():
    v = None
    a = Candidates("mug", np.eye(4), (Candidate(3, v), Candidate(1, v), Candidate(2, v)))
    other = Candidates("mug", np.eye(4), a.items)
    t = Tried(a).plus(3)
    assert a.next(t).index == 1 and a.next(None).index == 3
    assert other.next(t).index == 3, "a record is about one set, even an equal one"
    assert a.next(t.plus(1).plus(2)) is None
