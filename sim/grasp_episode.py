"""One open-loop reach-and-grasp episode in the ``World``: the rollout that QD training evaluates and that
deployment checks replay.

The arm starts at the approach configuration (deployment plans the way there), moves to the prehension pose, closes
the gripper at the first gripper-object contact (the arm held still while it closes), lifts, then holds still for
``hold`` seconds. Success (Huber et al. 2023): the object is off the table and still in the hand at the end; it was
touching the table when the closing began (not knocked into the air); the robot never touched the table.
Everything deployment needs is recorded: the TCP poses, the synergy and the index where the closing began.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb

from qdgrasp.sim.world import TIME_STEP, World

RECORD_EVERY = 10  # steps between recorded TCP poses (24 Hz)
LIFT_MIN = 0.03  # m above the resting height to count as lifted
DROPPED_STEPS = 24  # steps (0.1 s) the object lies on the table untouched by the gripper before a lift is given up


@dataclass
class Episode:
    success: bool
    reason: str
    touched: bool = False
    touch_position_O: np.ndarray | None = None  # TCP position at first touch (or at closing), object frame
    closing_index: int = -1
    tcp_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))  # world frame
    joint_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    energy: float = 0.0  # sum over steps of sum |joint torque| * dt (N m s)
    contact_stability: float = 0.0  # fraction of gripper links touching the object at the end of the hold
    object_lift: float = 0.0


class GraspEpisode:
    """Reusable episode runner on one world; ``run`` restores the saved start state first (cheap resets)."""

    def __init__(
        self,
        world: World,
        object_key: str,
        close_time: float = 0.5,
        hold: float = 1.0,
        speed: float = 0.3,
        lift_speed: float = 0.12,
    ):
        self.world = world
        self.key = object_key
        self.body = world.object_body(object_key)
        self.close_time, self.hold, self.speed, self.lift_speed = close_time, hold, speed, lift_speed
        p = world.platform
        tcp_link = world.link_index[p.config.arm.tcp.link]
        self.gripper_links = _subtree(world, tcp_link)
        self.base_links = {world.link_index[b] for b in p.config.robot.base_links}
        self.rest_z = world.object_pose(object_key)[2, 3]
        self.kin = p.kinematics()
        self.start_state = world.save()

    def rebase(self) -> None:
        """The world as it is now becomes the start state (the object moved elsewhere: a new scene to check)."""
        pb.removeState(self.start_state, physicsClientId=self.world.client)
        self.start_state = self.world.save()
        self.rest_z = self.world.object_pose(self.key)[2, 3]

    def reset(self, state: int | None = None) -> None:
        """Back to ``state`` (default: the start state). Not history-free: restoreState leaves the object's contact
        pairs with the history of the episodes since, so an outcome can depend on the episode before it (``fresh``
        removes that; every episode fresh would change some shipped trajectories' replays: docs/training.md)."""
        self.world.restore(self.start_state if state is None else state)

    def fresh(self) -> None:
        """The start state with no contact history: the object (``object_key`` must be its catalogue name) removed
        and loaded again under the same body id, then the start state restored. What follows depends on nothing
        that ran in this world before (about 20 ms: training pays it once per chunk of genomes, not per episode)."""
        from qdgrasp.objects import load_object, object_urdf

        c = self.world.client
        pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=c)
        pb.removeBody(self.body, physicsClientId=c)
        flags = pb.URDF_USE_INERTIA_FROM_FILE
        again = pb.loadURDF(str(object_urdf(load_object(self.key))), pos, orn, flags=flags, physicsClientId=c)
        if again != self.body:
            raise RuntimeError(f"object '{self.key}' came back as body {again}, not {self.body}: saved states lost")
        self.reset()

    def run(self, q_path: np.ndarray, synergy: str, closing_index: int = 1, start_state: int | None = None) -> Episode:
        """Follow the joint-space path ``q_path`` and grasp.

        Rows up to ``closing_index`` are the reach (stopped early at the first gripper-object contact); the gripper
        closes there with the arm still; the remaining rows are the lift, followed by the hold. Genome rollouts pass
        [approach, prehension, lift]; replays of a recorded trajectory pass its IK solutions and closing index.
        """
        w, p = self.world, self.world.platform
        self.reset(start_state)
        g = p.gripper
        q_path = np.asarray(q_path, float)
        w.reset_robot(q_path[0], g.posture(synergy, 0.0))
        if self._start_penetrates():
            return Episode(False, "start pose in contact")
        poses, qs = [w.tcp_pose()], [q_path[0]]
        energy = 0.0
        step = 0
        commanded = None

        def advance(q_cmd):
            nonlocal energy, step, commanded
            if commanded is None or not np.array_equal(q_cmd, commanded):  # the same targets again change nothing
                w.command_arm(q_cmd)
                commanded = q_cmd
            w.step()
            step += 1
            energy += sum(abs(s[3]) for s in pb.getJointStates(w.robot, w.arm, physicsClientId=w.client)) * TIME_STEP
            if step % RECORD_EVERY == 0:
                poses.append(w.tcp_pose())
                qs.append(w.arm_state()[0])

        def segments(rows, speed):
            for q0, q1 in itertools.pairwise(rows):
                n = max(int(np.linalg.norm(self._fk(q1) - self._fk(q0)) / speed / TIME_STEP), RECORD_EVERY)
                for k in range(1, n + 1):
                    yield q0 + (q1 - q0) * _smooth(k / n)

        touched = False
        for q in segments(q_path[: closing_index + 1], self.speed):
            advance(q)
            if self._robot_contacts(w.table):
                return self._fail("robot touched the table", poses, qs, energy)
            if self._gripper_object_contacts():
                touched = True
                break
        T_W_O = w.object_pose(self.key)
        touch = (np.linalg.inv(T_W_O) @ np.append(w.tcp_pose()[:3, 3], 1.0))[:3]
        on_table = bool(w.contacts(self.body, w.table))
        q_hold = w.arm_state()[0]
        poses.append(w.tcp_pose())
        qs.append(q_hold)
        closing = len(poses) - 1
        w.command_gripper(g.posture(synergy, 1.0))
        for _ in range(int(self.close_time / TIME_STEP)):
            advance(q_hold)
        lift_rows = np.vstack([q_hold, q_path[closing_index + 1 :]])
        dropped = 0
        for q in segments(lift_rows, self.lift_speed):
            advance(q)
            if self._robot_contacts(w.table):
                return self._fail("robot touched the table", poses, qs, energy, touched, touch, closing)
            dropped = self._dropped(dropped)
            if dropped >= DROPPED_STEPS:
                return self._fail("object not held", poses, qs, energy, touched, touch, closing)
        for _ in range(int(self.hold / TIME_STEP)):
            advance(lift_rows[-1])
            dropped = self._dropped(dropped)
            if dropped >= DROPPED_STEPS:
                return self._fail("object not held", poses, qs, energy, touched, touch, closing)
        lift = w.object_pose(self.key)[2, 3] - self.rest_z
        held = self._gripper_object_contacts()
        links_in_contact = {c[3] for c in pb.getContactPoints(w.robot, self.body, physicsClientId=w.client)}
        stability = len(links_in_contact & self.gripper_links) / max(1, len(self.gripper_links))
        ok = bool(lift > LIFT_MIN and held and on_table and not w.contacts(self.body, w.table))
        reason = (
            "success"
            if ok
            else (
                "object knocked before closing"
                if not on_table
                else "object not held"
                if not held
                else "object not lifted"
            )
        )
        return Episode(
            ok, reason, touched, touch, closing, np.array(poses), np.array(qs), energy, stability, float(lift)
        )

    def _fk(self, q) -> np.ndarray:
        """TCP position at ``q``, to time the segments (the kinematics model, not the simulation)."""
        return self.kin.fk(q)[:3, 3]

    def _fail(self, reason, poses, qs, energy, touched=False, touch=None, closing_index=-1) -> Episode:
        return Episode(False, reason, touched, touch, closing_index, np.array(poses), np.array(qs), energy)

    def _dropped(self, steps: int) -> int:
        """Consecutive steps so far with the object on the table and out of the hand: a closed hand that only rises
        or holds still cannot pick it up again, so the episode's verdict is known."""
        if self._gripper_object_contacts() or not self.world.contacts(self.body, self.world.table):
            return 0
        return steps + 1

    def _start_penetrates(self) -> bool:
        """Whether the robot, just teleported to its start, is inside the table or the object: a start no motion
        could reach (deployment's filter rejects it too). Contact points are computed by a step, so after a
        teleport they are the previous state's until recomputed here; points within the contact margin but apart
        (distance >= 0) do not count: the first step registers them as the touch."""
        pb.performCollisionDetection(physicsClientId=self.world.client)
        return self._robot_contacts(self.world.table, below=0.0) or self._robot_contacts(self.body, below=0.0)

    def _gripper_object_contacts(self) -> bool:
        pts = pb.getContactPoints(self.world.robot, self.body, physicsClientId=self.world.client)
        return any(c[3] in self.gripper_links for c in pts)

    def _robot_contacts(self, other: int, below: float = np.inf) -> bool:
        """Whether a robot link other than the base touches ``other`` (contact distance under ``below``)."""
        pts = pb.getContactPoints(self.world.robot, other, physicsClientId=self.world.client)
        return any(c[3] not in self.base_links and c[8] < below for c in pts)


def _smooth(s: float) -> float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _subtree(world: World, link: int) -> set[int]:
    links = {link}
    changed = True
    while changed:
        changed = False
        for i in range(pb.getNumJoints(world.robot, physicsClientId=world.client)):
            if pb.getJointInfo(world.robot, i, physicsClientId=world.client)[16] in links and i not in links:
                links.add(i)
                changed = True
    return links
