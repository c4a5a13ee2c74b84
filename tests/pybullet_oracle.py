"""An independent pybullet load of a platform's description, used by the tests as the reference."""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation


class PybulletRobot:
    def __init__(self, platform):
        self.platform = platform
        self.client = pb.connect(pb.DIRECT)
        T = platform.T_W_B
        self.body = pb.loadURDF(
            str(platform.description.urdf_path),
            T[:3, 3].tolist(),
            Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            useFixedBase=True,
            flags=pb.URDF_USE_SELF_COLLISION,
            physicsClientId=self.client,
        )
        self.joint = {}
        self.link = {pb.getBodyInfo(self.body, physicsClientId=self.client)[0].decode(): -1}
        for i in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            self.joint[info[1].decode()] = i
            self.link[info[12].decode()] = i

    def close(self):
        pb.disconnect(self.client)

    def set(self, values: dict[str, float]) -> None:
        for name, v in values.items():
            pb.resetJointState(self.body, self.joint[name], float(v), physicsClientId=self.client)

    def set_arm(self, q) -> None:
        self.set(dict(zip(self.platform.arm_joints, q, strict=True)))

    def link_pose(self, link: str) -> np.ndarray:
        i = self.link[link]
        if i == -1:
            pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
        else:
            s = pb.getLinkState(self.body, i, computeForwardKinematics=True, physicsClientId=self.client)
            pos, orn = s[4], s[5]
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        T[:3, 3] = pos
        return T

    def tcp_pose(self) -> np.ndarray:
        tcp = self.platform.config.arm.tcp
        return self.link_pose(tcp.link) @ tcp.offset.matrix()

    def closest_distance(self, link_a: str, link_b: str, within: float = 0.01) -> float:
        pts = pb.getClosestPoints(
            self.body, self.body, within, self.link[link_a], self.link[link_b], physicsClientId=self.client
        )
        return min((p[8] for p in pts), default=np.inf)
