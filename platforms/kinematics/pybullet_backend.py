"""pybullet backend, for simulation only.

Bullet's IK is damped least squares without hard limits: its raw answers are off by millimetres and may leave the
joint limits. This backend therefore clips, re-evaluates with pybullet's own FK and reports success only inside
the tolerances, which makes it correct but slow; use it to cross-check a simulation, never as the filter.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from qdgrasp.platforms.kinematics.base import IterativeKinematics


def _pose(pos, orn) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T[:3, 3] = pos
    return T


class PybulletKinematics(IterativeKinematics):
    steps_per_attempt = 15  # each step is a full Bullet IK solve
    backend = "pybullet"

    def __init__(self, platform):
        super().__init__(platform)
        self.client = pb.connect(pb.DIRECT)
        base = platform.config.robot.base_pose.matrix()
        self.body = pb.loadURDF(
            str(platform.description.urdf_path),
            base[:3, 3].tolist(),
            Rotation.from_matrix(base[:3, :3]).as_quat().tolist(),
            useFixedBase=True,
            physicsClientId=self.client,
        )
        names = {}
        self.link_index = {pb.getBodyInfo(self.body, physicsClientId=self.client)[0].decode(): -1}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            names[info[1].decode()] = (i, info[2])
            self.link_index[info[12].decode()] = i
        self.joint_index = [names[j][0] for j in self.joint_names]
        self.dofs = [i for i, t in sorted(names.values()) if t != pb.JOINT_FIXED]
        tcp = platform.config.arm.tcp
        self.tcp_link = self.link_index[tcp.link]
        self.offset = tcp.offset.matrix()
        self.offset_inv = np.linalg.inv(self.offset)
        posture = platform.gripper.posture(platform.gripper.default_synergy, 0.0)
        for j, v in posture.items():
            pb.resetJointState(self.body, names[j][0], v, physicsClientId=self.client)
        lower, upper, rest = [], [], []
        arm = dict(zip(self.joint_index, zip(self.lower, self.upper, strict=True), strict=True))
        by_index = {i: n for n, (i, _) in names.items()}
        for i in self.dofs:
            held = posture.get(by_index[i], 0.0)
            lo, hi = arm.get(i, (held - 1e-4, held + 1e-4))
            lower.append(lo)
            upper.append(hi)
            rest.append((lo + hi) / 2)
        self._ik_limits = dict(
            lowerLimits=lower,
            upperLimits=upper,
            jointRanges=[h - lo for lo, h in zip(lower, upper, strict=True)],
            restPoses=rest,
        )
        self._arm_in_dofs = [self.dofs.index(i) for i in self.joint_index]

    def __del__(self):
        with contextlib.suppress(Exception):  # at interpreter shutdown pybullet may already be gone
            pb.disconnect(self.client)

    def _set(self, q):
        for i, v in zip(self.joint_index, q, strict=True):
            pb.resetJointState(self.body, i, float(v), physicsClientId=self.client)

    def _link_pose(self) -> np.ndarray:
        s = pb.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True, physicsClientId=self.client)
        return _pose(s[4], s[5])

    def _fk_one(self, q):
        self._set(q)
        return self._link_pose() @ self.offset

    def _jac_one(self, q):
        self._set(q)
        all_q = [pb.getJointState(self.body, i, physicsClientId=self.client)[0] for i in self.dofs]
        zero = [0.0] * len(self.dofs)
        Jv, Jw = pb.calculateJacobian(
            self.body, self.tcp_link, self.offset[:3, 3].tolist(), all_q, zero, zero, physicsClientId=self.client
        )
        J = np.vstack([np.array(Jv), np.array(Jw)])[:, self._arm_in_dofs]
        return J

    def _aim(self, T_target: np.ndarray) -> None:
        goal = T_target @ self.offset_inv
        self._goal = goal[:3, 3].tolist(), Rotation.from_matrix(goal[:3, :3]).as_quat().tolist()

    def _step(self) -> np.ndarray:
        # null-space IK with the rest pose at the current state: plain DLS drifts, a fixed rest pulls away
        rest = [pb.getJointState(self.body, i, physicsClientId=self.client)[0] for i in self.dofs]
        sol = pb.calculateInverseKinematics(
            self.body,
            self.tcp_link,
            *self._goal,
            maxNumIterations=200,
            residualThreshold=1e-10,
            physicsClientId=self.client,
            **{**self._ik_limits, "restPoses": rest},
        )
        q = np.clip(np.array(sol)[self._arm_in_dofs], self.lower, self.upper)
        self._set(q)  # Bullet's IK starts from the current joint state
        return q
