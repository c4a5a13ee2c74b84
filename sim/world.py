"""The pybullet world: a table, one platform's robot at its base pose, catalogue objects, cameras.

Deterministic for a seed (DIRECT by default, GUI on request), stepped at 240 Hz, with cheap save/restore for resets
between evaluations. Everything in SI units and the world frame of the platform (REP-103, z up).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms.platform import Platform
from qdgrasp.sim.camera import Frame, render
from qdgrasp.sim.display import require_display

TIME_STEP = 1.0 / 240.0
DRIVE_FORCE = 60.0  # N: what the scripted motion may exert on an object (more than friction, less than the arm)
GRASP_CHECK_STEPS = 8  # physics steps between the checks of whether the hand holds a driven object

#: a scripted object motion: seconds since it started -> (dx, dy) m and dyaw rad, from the starting pose
ObjectPath = Callable[[float], tuple[np.ndarray, float]]


def conveyor(speed: float, direction: float, lead: float = 0.0) -> ObjectPath:
    """Constant velocity ``speed`` (m/s) along ``direction`` (rad about z); ``lead`` s upstream at the start."""
    v = speed * np.array([np.cos(direction), np.sin(direction)])
    return lambda t: (v * (t - lead), 0.0)


def circle(radius: float, speed: float, direction: float) -> ObjectPath:
    """Along a circle of ``radius`` through the start, its centre towards ``direction`` (rad), counter-clockwise
    at ``speed`` m/s; the orientation is kept."""
    u = np.array([np.cos(direction), np.sin(direction)])
    w = speed / radius

    def path(t: float) -> tuple[np.ndarray, float]:
        a = w * t  # angle travelled; the start is at -u from the centre
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return radius * (u - rot @ u), 0.0

    return path


def push(distance: float, turn: float, direction: float, at: float, duration: float = 0.3) -> ObjectPath:
    """Once, at ``at`` s: displaced ``distance`` m along ``direction`` (rad) and turned ``turn`` rad, smoothly over
    ``duration`` s (a minimum-jerk profile: a quick shove the tracker sees as motion, not a teleport)."""
    d = distance * np.array([np.cos(direction), np.sin(direction)])

    def path(t: float) -> tuple[np.ndarray, float]:
        u = float(np.clip((t - at) / duration, 0.0, 1.0))
        s = 10 * u**3 - 15 * u**4 + 6 * u**5
        return s * d, s * turn

    return path


@dataclass
class Driven:
    """An object the world moves along a path (a constraint of bounded force: contacts still act on it) until the
    hand holds it."""

    body: int
    start: np.ndarray  # T_W_O when the motion started
    path: ObjectPath
    t0: float
    constraint: int
    released: bool = False


def pose_to_pb(T: np.ndarray) -> tuple[list[float], list[float]]:
    return T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()


def pb_to_pose(pos, orn) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(orn).as_matrix()
    T[:3, 3] = pos
    return T


class World:
    def __init__(
        self,
        platform: Platform,
        *,
        gui: bool = False,
        table_height: float = 0.0,
        table_size=(1.6, 1.6, 0.05),
        table_center=(0.45, 0.0),
        seed: int = 0,
        self_collision: bool = False,
    ):
        self.platform = platform
        if gui:
            require_display()
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self.rng = np.random.default_rng(seed)
        self.time = 0.0
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pb.setTimeStep(TIME_STEP, physicsClientId=self.client)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=self.client)
        self.table_height = table_height
        half = [s / 2 for s in table_size]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        visual = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.76, 0.64, 0.5, 1], physicsClientId=self.client
        )
        self.table = pb.createMultiBody(
            0, shape, visual, [table_center[0], table_center[1], table_height - half[2]], physicsClientId=self.client
        )
        pb.changeDynamics(self.table, -1, lateralFriction=0.8, physicsClientId=self.client)
        pos, orn = pose_to_pb(platform.T_W_B)
        flags = pb.URDF_USE_INERTIA_FROM_FILE | (pb.URDF_USE_SELF_COLLISION if self_collision else 0)
        self.robot = pb.loadURDF(
            str(platform.description.urdf_path), pos, orn, useFixedBase=True, flags=flags, physicsClientId=self.client
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {pb.getBodyInfo(self.robot, physicsClientId=self.client)[0].decode(): -1}
        self.max_force: dict[str, float] = {}
        for i in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, i, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
            self.max_force[info[1].decode()] = float(info[10]) if info[10] > 0 else 100.0
        self.arm = [self.joint_index[j] for j in platform.arm_joints]
        self.gripper_joints = platform.gripper.joints
        for j in self.gripper_joints:
            pb.changeDynamics(
                self.robot, self.joint_index[j], lateralFriction=1.0, spinningFriction=0.01, physicsClientId=self.client
            )
        self.objects: dict[str, int] = {}
        self.driven: dict[str, Driven] = {}
        self.finger_links = {self.joint_index[j] for j in self.gripper_joints}  # a joint's child link shares its index
        self.hand_closing = False
        self._steps = 0
        self.reset_robot(platform.home, platform.gripper.posture(platform.gripper.default_synergy, 0.0))

    def close(self) -> None:
        if self.client is not None:
            pb.disconnect(self.client)
            self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- robot --------------------------------------------------------------------------------------------------
    def reset_robot(self, q: np.ndarray, gripper: dict[str, float] | None = None) -> None:
        """Teleport the arm (and gripper) and hold there."""
        for i, v in zip(self.arm, q, strict=True):
            pb.resetJointState(self.robot, i, float(v), 0.0, physicsClientId=self.client)
        self.command_arm(np.asarray(q, float))
        if gripper is not None:
            full = self.platform.gripper.expand({j: gripper[j] for j in self.platform.gripper.actuated})
            for j, v in full.items():
                pb.resetJointState(self.robot, self.joint_index[j], v, 0.0, physicsClientId=self.client)
            self.command_gripper(gripper)

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self.robot, self.arm, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def gripper_state(self) -> dict[str, float]:
        idx = [self.joint_index[j] for j in self.platform.gripper.actuated]
        states = pb.getJointStates(self.robot, idx, physicsClientId=self.client)
        return {j: s[0] for j, s in zip(self.platform.gripper.actuated, states, strict=True)}

    def command_arm(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Position targets for the arm's joint controllers (velocity feed-forward if given)."""
        dq = np.zeros(len(self.arm)) if dq is None else dq
        forces = [self.max_force[j] for j in self.platform.arm_joints]
        pb.setJointMotorControlArray(
            self.robot,
            self.arm,
            pb.POSITION_CONTROL,
            targetPositions=list(q),
            targetVelocities=list(dq),
            forces=forces,
            positionGains=[0.3] * len(self.arm),
            velocityGains=[1.0] * len(self.arm),
            physicsClientId=self.client,
        )

    def command_gripper(self, actuated: dict[str, float], force: float | None = None) -> None:
        """Position targets for the actuated gripper joints; mimic joints get their coupled targets."""
        g = self.platform.gripper
        self.hand_closing = not any(  # a target that is no synergy's pre-shape: the hand is closing (on something)
            all(abs(actuated[j] - open_[j]) < 1e-6 for j in g.actuated)
            for open_ in (g.posture(s, 0.0) for s in g.synergy_names)
        )
        full = self.platform.gripper.expand({j: actuated[j] for j in self.platform.gripper.actuated})
        idx = [self.joint_index[j] for j in full]
        forces = [force or min(self.max_force[j], 40.0) for j in full]
        pb.setJointMotorControlArray(
            self.robot,
            idx,
            pb.POSITION_CONTROL,
            targetPositions=list(full.values()),
            forces=forces,
            positionGains=[0.2] * len(idx),
            physicsClientId=self.client,
        )

    def link_pose(self, link: str) -> np.ndarray:
        """The URDF frame of ``link`` (the base link too) in the world."""
        index = self.link_index[link]
        if index == -1:  # pybullet's base: its position is the inertial frame's, its URDF frame is the mounting pose
            return self.platform.T_W_B
        s = pb.getLinkState(self.robot, index, computeForwardKinematics=True, physicsClientId=self.client)
        return pb_to_pose(s[4], s[5])

    def tcp_pose(self) -> np.ndarray:
        tcp = self.platform.config.arm.tcp
        return self.link_pose(tcp.link) @ tcp.offset.matrix()

    # -- objects ------------------------------------------------------------------------------------------------
    def add_object(self, name: str, T_W_O: np.ndarray, key: str | None = None) -> int:
        """Place a catalogue object (by name or alias) at ``T_W_O``; returns its pybullet body id."""
        from qdgrasp.objects import load_object, object_urdf

        obj = load_object(name)
        key = key or obj.name
        if key in self.objects:
            raise ValueError(f"an object named '{key}' is already in the world")
        pos, orn = pose_to_pb(np.asarray(T_W_O, float))
        body = pb.loadURDF(
            str(object_urdf(obj)), pos, orn, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client
        )
        self.objects[key] = body
        return body

    def object_body(self, key: str) -> int:
        if key not in self.objects:
            raise NotFoundError(f"no object '{key}' in the world; objects: {sorted(self.objects)}")
        return self.objects[key]

    def object_pose(self, key: str) -> np.ndarray:
        """Pose of the object's frame (the mesh frame), not of its centre of mass."""
        body = self.object_body(key)
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        T_W_com = pb_to_pose(pos, orn)
        info = pb.getDynamicsInfo(body, -1, physicsClientId=self.client)
        T_O_com = pb_to_pose(info[3], info[4])
        return T_W_com @ np.linalg.inv(T_O_com)

    def clear_configurations(self, n: int, rng: np.random.Generator, clearance: float = 0.025) -> list[np.ndarray]:
        """Home and ``n`` random in-limit arm configurations (each joint within +-pi) whose links stay above the table
        and ``clearance`` (m) from every object's bounding box: the arm posed apart from the scene, for checks of what
        the camera sees of it (the robot self-filter's)."""
        p = self.platform
        lo, hi = np.maximum(p.limits.lower, -np.pi), np.minimum(p.limits.upper, np.pi)
        checker = p.collision()
        checker.add_table(self.table_height)
        for key, body in self.objects.items():
            a, b = (np.array(v) for v in pb.getAABB(body, physicsClientId=self.client))
            T = np.eye(4)
            T[:3, 3] = (a + b) / 2
            checker.add_box(key, b - a + 2 * clearance, T)
        out = [p.home]
        while len(out) < n + 1:
            q = rng.uniform(lo, hi)
            if not checker.in_collision(q):
                out.append(q)
        return out

    def set_object_pose(self, key: str, T_W_O: np.ndarray) -> None:
        body = self.object_body(key)
        info = pb.getDynamicsInfo(body, -1, physicsClientId=self.client)
        pos, orn = pose_to_pb(np.asarray(T_W_O, float) @ pb_to_pose(info[3], info[4]))
        pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=self.client)
        pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def drive_object(self, key: str, path: ObjectPath) -> None:
        """Move object ``key`` along ``path`` from now (from its current pose) until the hand closes on it: touched
        by the robot while the hand closes (or by two finger links at once), it is let go (grasped). Contacts act on
        it throughout, with bounded force."""
        if key in self.driven:
            raise ValueError(f"object '{key}' is already driven")
        body, start = self.object_body(key), self.object_pose(key)
        self.set_object_pose(key, self._driven_pose(start, path, 0.0))
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        cid = pb.createConstraint(
            body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=orn,
            physicsClientId=self.client,
        )  # fmt: skip
        pb.changeConstraint(cid, pos, orn, maxForce=DRIVE_FORCE, physicsClientId=self.client)
        self.driven[key] = Driven(body, start, path, self.time, cid)

    def driven_target(self, key: str) -> np.ndarray:
        """Where the scripted motion puts object ``key`` now (T_W_O): the truth the tracker is measured against."""
        d = self.driven[key]
        return self._driven_pose(d.start, d.path, self.time - d.t0)

    def release_object(self, key: str) -> None:
        """Stop driving ``key``: from now on only contacts and gravity move it."""
        d = self.driven[key]
        if not d.released:
            pb.removeConstraint(d.constraint, physicsClientId=self.client)
            d.released = True

    @staticmethod
    def _driven_pose(start: np.ndarray, path: ObjectPath, t: float) -> np.ndarray:
        dxy, dyaw = path(t)
        T = np.array(start, float)
        c, s = np.cos(dyaw), np.sin(dyaw)
        T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
        T[:2, 3] += dxy
        return T

    def _holds(self, body: int) -> bool:
        """The hand closes on ``body``: it touches the robot while the hand is closing, or two finger links at once."""
        links = {c[3] for c in self.contacts(self.robot, body)}
        return (bool(links) and self.hand_closing) or len(links & self.finger_links) >= 2

    def _drive(self) -> None:
        """Before a physics step: each driven object's constraint to where its path is now, or let go when held."""
        check = self._steps % GRASP_CHECK_STEPS == 0
        for key, d in self.driven.items():
            if d.released:
                continue
            if check and self._holds(d.body):
                self.release_object(key)
                continue
            info = pb.getDynamicsInfo(d.body, -1, physicsClientId=self.client)
            pos, orn = pose_to_pb(self.driven_target(key) @ pb_to_pose(info[3], info[4]))
            pb.changeConstraint(d.constraint, pos, orn, maxForce=DRIVE_FORCE, physicsClientId=self.client)

    def remove_object(self, key: str) -> None:
        if key in self.driven:
            self.release_object(key)
            del self.driven[key]
        pb.removeBody(self.object_body(key), physicsClientId=self.client)
        del self.objects[key]

    def contacts(self, a: int, b: int | None = None) -> list:
        kwargs = {} if b is None else {"bodyB": b}
        return pb.getContactPoints(bodyA=a, physicsClientId=self.client, **kwargs)

    # -- time and state -----------------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            if self.driven:
                self._drive()
            pb.stepSimulation(physicsClientId=self.client)
            self._steps += 1
            self.time += TIME_STEP

    def save(self) -> int:
        return pb.saveState(physicsClientId=self.client)

    def restore(self, state: int) -> None:
        """Back to a saved state: poses, velocities and the saved contacts. Not everything: an object's contact pairs
        keep history that restoreState leaves in place, so what follows can depend on what ran since the save."""
        pb.restoreState(stateId=state, physicsClientId=self.client)

    # -- cameras ------------------------------------------------------------------------------------------------
    def render(self, camera: str, noise: str | None = None, decimate: int = 1) -> Frame:
        """An RGB-D frame from one of the platform's cameras (seeded noise: reproducible per world seed); every
        ``decimate``-th pixel (``sim.camera.decimated_camera``)."""
        cams = self.platform.config.cameras
        if camera not in cams:
            raise NotFoundError(f"platform '{self.platform.name}' has no camera '{camera}'; cameras: {sorted(cams)}")
        cam = cams[camera]  # a wrist camera renders from its link's pose now
        return render(
            self.client, cam, cam.pose(self.link_pose), noise=noise, rng=self.rng, stamp=self.time, decimate=decimate
        )
