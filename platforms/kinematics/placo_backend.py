"""placo backend: placo's QP kinematics solver with the joint limits as hard constraints.

Useful as a cross-check and where task-space constraints matter; slower than the default (one QP per iteration).
"""

from __future__ import annotations

import numpy as np
import placo

from qdgrasp.platforms.kinematics.base import IterativeKinematics


class PlacoKinematics(IterativeKinematics):
    backend = "placo"

    def __init__(self, platform):
        super().__init__(platform)
        self.robot = placo.RobotWrapper(str(platform.description.urdf_path), placo.Flags.ignore_collisions)
        self.T_W_B = platform.T_W_B
        self.T_B_W = np.linalg.inv(self.T_W_B)
        self.robot.set_T_world_fbase(np.eye(4))
        tcp = platform.config.arm.tcp
        self.link = tcp.link
        self.offset = tcp.offset.matrix()
        self.offset_inv = np.linalg.inv(self.offset)
        for j, lo, hi in zip(self.joint_names, self.lower, self.upper, strict=True):
            self.robot.set_joint_limits(j, lo, hi)
        for j, v in platform.gripper.posture(platform.gripper.default_synergy, 0.0).items():
            self.robot.set_joint(j, v)
        self.robot.update_kinematics()
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(False)
        for j in self.robot.joint_names():
            if j not in self.joint_names:
                self.solver.mask_dof(j)
        self.task = self.solver.add_frame_task(self.link, np.eye(4))
        self.task.configure("tcp", "soft", 1.0, 1.0)
        self.solver.add_regularization_task(1e-6)

    def _set(self, q: np.ndarray) -> None:
        for j, v in zip(self.joint_names, q, strict=True):
            self.robot.set_joint(j, float(v))
        self.robot.update_kinematics()

    def _get(self) -> np.ndarray:
        return np.array([self.robot.get_joint(j) for j in self.joint_names])

    def _fk_one(self, q):
        self._set(q)
        return self.T_W_B @ self.robot.get_T_world_frame(self.link) @ self.offset

    def _jac_one(self, q):
        T = self._fk_one(q)
        J = self.robot.frame_jacobian(self.link, "local_world_aligned")
        idx = [self.robot.get_joint_v_offset(j) for j in self.joint_names]
        J = J[:, idx].copy()
        r = T[:3, 3] - (self.T_W_B @ self.robot.get_T_world_frame(self.link))[:3, 3]
        R = self.T_W_B[:3, :3]
        Jv, Jw = R @ J[:3], R @ J[3:]
        return np.vstack([Jv + np.cross(Jw.T, r).T, Jw])  # shift the velocity point from the link to the TCP

    def _aim(self, T_target: np.ndarray) -> None:
        self.task.T_world_frame = self.T_B_W @ T_target @ self.offset_inv

    def _step(self) -> np.ndarray:
        self.solver.solve(True)
        self.robot.update_kinematics()
        return self._get()
