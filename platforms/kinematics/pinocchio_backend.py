"""Default backend: the arm as a pinocchio model (gripper joints locked at the default pre-shape).

The model, its limits and the TCP frame come from pinocchio; single FK/Jacobian queries call pinocchio, while
batches and the IK iterations run the compiled ``Chain`` copy of the same model (see chain.py and solver.py).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qdgrasp.platforms.kinematics.base import Kinematics
from qdgrasp.platforms.kinematics.chain import Chain
from qdgrasp.platforms.kinematics.solver import IKResult, solve

TCP_FRAME = "qdgrasp_tcp"


def shared_arm(platform) -> tuple[pin.Model, int, Chain]:
    """The arm model, its TCP frame id and its compiled chain, built once per process (``Platform.shared_model``)."""

    def build(p):
        model, fid = build_arm_model(p)
        return model, fid, Chain(model, fid, p.T_W_B)

    return platform.shared_model("pinocchio_arm", build)


def build_arm_model(platform) -> tuple[pin.Model, int]:
    """The arm-only model: non-arm joints locked at the gripper's default pre-shape; the platform's limits set."""
    full = pin.buildModelFromUrdf(str(platform.description.urdf_path))
    q_ref = pin.neutral(full)
    for name, value in platform.gripper.posture(platform.gripper.default_synergy, 0.0).items():
        q_ref[full.joints[full.getJointId(name)].idx_q] = value
    locked = [full.getJointId(n) for n in full.names[1:] if n not in platform.arm_joints]
    model = pin.buildReducedModel(full, locked, q_ref)
    order = [model.names[j] for j in range(1, model.njoints)]
    if order != platform.arm_joints:
        raise ValueError(f"arm.joints must list the chain from base to tip: {order}")
    lim = platform.limits
    model.lowerPositionLimit = lim.lower.copy()
    model.upperPositionLimit = lim.upper.copy()
    model.velocityLimit = np.where(np.isfinite(lim.velocity), lim.velocity, model.velocityLimit)
    tcp = platform.config.arm.tcp
    link_id = model.getFrameId(tcp.link)
    parent = model.frames[link_id]
    placement = parent.placement * pin.SE3(tcp.offset.matrix())
    fid = model.addFrame(pin.Frame(TCP_FRAME, parent.parentJoint, link_id, placement, pin.FrameType.OP_FRAME))
    return model, fid


class PinocchioKinematics(Kinematics):
    backend = "pinocchio"

    def __init__(self, platform):
        super().__init__(platform)
        self.model, self.tcp_id, self.chain = shared_arm(platform)  # shared, immutable
        self.data = self.model.createData()  # this object's own
        self.T_W_B = platform.T_W_B
        R = self.T_W_B[:3, :3]
        self._R6 = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), R]])

    def fk(self, q):
        q = self._check_q(q)
        if q.ndim == 2:
            return self.chain.fk_jacobian(q)[0]
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.T_W_B @ self.data.oMf[self.tcp_id].homogeneous

    def jacobian(self, q):
        q = self._check_q(q)
        if q.ndim == 2:
            return self.chain.fk_jacobian(q)[1]
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)
        return self._R6 @ J

    def beyond_reach(self, T_targets: np.ndarray) -> np.ndarray:
        origin, last, radius = self.chain.reach()
        T = np.asarray(T_targets, float)
        wrist = T[:, :3, 3] + T[:, :3, :3] @ last  # the last joint's origin, fixed relative to the TCP
        return np.linalg.norm(wrist - origin, axis=1) > radius

    def _ik(self, T_targets, q0, seeds, local, params=None) -> IKResult:
        return solve(self.chain, T_targets, q0, self.lower, self.upper, params or self.params, seeds, local)
