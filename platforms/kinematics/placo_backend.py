"""placo backend: placo's QP kinematics solver with the joint limits as hard constraints.

Useful as a cross-check and where task-space constraints matter; slower than the default (one QP per iteration).
"""

from __future__ import annotations

import numpy as np
import placo

from qdgrasp.platforms.kinematics.base import Kinematics
from qdgrasp.platforms.kinematics.solver import IKResult


class PlacoKinematics(Kinematics):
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

    def fk(self, q):
        q = self._check_q(q)
        return np.array([self._fk_one(x) for x in q]) if q.ndim == 2 else self._fk_one(q)

    def jacobian(self, q):
        q = self._check_q(q)
        return np.array([self._jac_one(x) for x in q]) if q.ndim == 2 else self._jac_one(q)

    def _ik(self, T_targets, q0) -> IKResult:
        B = T_targets.shape[0]
        q = np.empty((B, self.n))
        ok = np.zeros(B, bool)
        ep, er, it = np.full(B, np.inf), np.full(B, np.inf), np.zeros(B, int)
        p = self.params
        for b in range(B):
            self.task.T_world_frame = self.T_B_W @ T_targets[b] @ self.offset_inv
            for attempt in range(p.restarts + 1):
                self._set(np.clip(q0[b] if attempt == 0 else self.seeds[attempt - 1], self.lower, self.upper))
                for _ in range(p.max_iterations):
                    self.solver.solve(True)
                    self.robot.update_kinematics()
                    it[b] += 1
                    qb = np.clip(self._get(), self.lower, self.upper)
                    pe, re = _errors(self._fk_one(qb), T_targets[b])
                    if pe + 0.1 * re < ep[b] + 0.1 * er[b]:
                        q[b], ep[b], er[b] = qb, pe, re
                    if pe < p.position_tolerance and re < p.orientation_tolerance:
                        ok[b] = True
                        break
                if ok[b]:
                    break
        return IKResult(q, ok, ep, er, it)


def _errors(T: np.ndarray, T_target: np.ndarray) -> tuple[float, float]:
    R = T_target[:3, :3] @ T[:3, :3].T
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    return float(np.linalg.norm(T_target[:3, 3] - T[:3, 3])), float(angle)
