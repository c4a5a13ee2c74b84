"""The schema of ``platforms/<name>/platform.yaml`` (pydantic v2, unknown fields forbidden).

Only per-field checks live here. Checks that relate fields to each other or to the robot description (joint
names, limits, synergies, the driver class) are done by the loader, which knows where each value sits in the file.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Name = Annotated[str, Field(min_length=1)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Pose(Strict):
    """A rigid transform: position plus either roll-pitch-yaw (rad, fixed axes XYZ as in URDF) or a quaternion."""

    xyz: Vec3 = [0.0, 0.0, 0.0]
    rpy: Vec3 | None = None
    quat: Annotated[list[float], Field(min_length=4, max_length=4, description="[x, y, z, w]")] | None = None

    @model_validator(mode="after")
    def _one_rotation(self) -> Pose:
        if self.rpy is not None and self.quat is not None:
            raise ValueError("give either rpy or quat, not both")
        values = [*self.xyz, *(self.rpy or []), *(self.quat or [])]
        if not all(math.isfinite(v) for v in values):
            raise ValueError("pose values must be finite numbers")
        if self.quat is not None and abs(np.linalg.norm(self.quat) - 1.0) > 1e-3:
            raise ValueError(f"quaternion must have unit norm (norm is {np.linalg.norm(self.quat):.4f})")
        return self

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix ``T_parent_child``."""
        from scipy.spatial.transform import Rotation

        T = np.eye(4)
        if self.quat is not None:
            T[:3, :3] = Rotation.from_quat(self.quat).as_matrix()
        elif self.rpy is not None:
            T[:3, :3] = Rotation.from_euler("xyz", self.rpy).as_matrix()
        T[:3, 3] = self.xyz
        return T


class Attachment(Strict):
    """Another description (e.g. a hand) rigidly mounted on a link of the main one."""

    urdf: Name
    srdf: Name | None = None
    parent_link: Name
    pose: Pose = Pose()


class RobotDescription(Strict):
    urdf: Name = Field(description="URDF path relative to the platform folder, absolute, or package://...")
    srdf: Name | None = Field(None, description="SRDF with the disabled collision pairs")
    attach: list[Attachment] = []
    base_pose: Pose = Field(Pose(), description="pose of the robot base in the world frame (T_W_B)")
    base_links: list[Name] = Field([], description="links resting on the support surface: never checked against it")


class JointLimit(Strict):
    lower: float | None = None
    upper: float | None = None
    velocity: float | None = Field(None, gt=0)
    acceleration: float | None = Field(None, gt=0)
    jerk: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> JointLimit:
        if self.lower is not None and self.upper is not None and self.lower >= self.upper:
            raise ValueError(f"lower limit {self.lower} must be below upper limit {self.upper}")
        return self


class Tcp(Strict):
    link: Name
    offset: Pose = Pose()


class Arm(Strict):
    joints: list[Name] = Field(min_length=1)
    tcp: Tcp
    limits: dict[Name, JointLimit] = Field({}, description="overrides of the URDF where the real robot differs")
    default_acceleration: float = Field(5.0, gt=0, description="rad/s^2 for joints without an acceleration limit")
    configurations: dict[Name, list[float]] = Field(
        description="named arm configurations; 'home' is required. Optionally 'folded': one known to self-collide"
    )

    @field_validator("joints")
    @classmethod
    def _unique(cls, joints: list[str]) -> list[str]:
        if len(set(joints)) != len(joints):
            raise ValueError("joint names must be unique")
        return joints


class IkParams(Strict):
    position_tolerance: float = Field(1e-4, gt=0, description="m")
    orientation_tolerance: float = Field(1e-3, gt=0, description="rad")
    max_iterations: int = Field(30, ge=1, description="iterations per attempt")
    local_restarts: int = Field(4, ge=0, description="restarts near the seed (small perturbations) tried first")
    restarts: int = Field(64, ge=0, description="random restart seeds tried after the seeded attempt")
    parallel_seeds: int = Field(8, ge=1, description="restart seeds tried at once per target (vectorised)")
    damping: float = Field(1e-4, gt=0, description="Levenberg-Marquardt damping")
    error_damping: float = Field(0.1, ge=0, description="extra damping per squared error (Sugihara-style)")
    seed: int = 0


class Ik(Strict):
    backend: Literal["pinocchio", "placo", "pybullet"] = "pinocchio"
    params: IkParams = IkParams()


class Synergy(Strict):
    """A named hand posture: ``preshape`` before the approach, ``close`` the closing target.

    Keys are actuated gripper joints; a parallel gripper may use the key ``width`` (m) instead.
    """

    preshape: dict[Name, float]
    close: dict[Name, float]


class Parallel(Strict):
    max_width: float = Field(gt=0, description="m, fully open")
    joint_per_width: float = Field(gt=0, description="joint value per metre of opening (0.5 for two fingers)")


class Gripper(Strict):
    kind: Literal["parallel", "synergy"]
    joints: list[Name] = Field(min_length=1, description="actuated gripper joints; URDF mimic joints follow them")
    parallel: Parallel | None = None
    synergies: dict[Name, Synergy] = Field(min_length=1)
    default_synergy: Name | None = None


class LcmTransport(Strict):
    kind: Literal["lcm"]
    protocol: Literal["drake_panda", "joint"] = Field(
        description="drake_panda: drake's lcmt_panda_command/status; joint: qdgrasp_lcm.lcmt_joint_command/status"
    )
    url: Name = "udpm://239.255.76.67:7667?ttl=0"
    command_channel: Name
    status_channel: Name
    status_timeout: float = Field(0.15, gt=0, description="s without status before the driver raises")


class CanTransport(Strict):
    kind: Literal["can"]
    protocol: Literal["sih"] = Field(description="sih: the SIH hand frames (see platforms/ur5_sih/README.md)")
    interface: Literal["virtual", "udp_multicast", "socketcan", "pcan", "kvaser", "slcan"] = "udp_multicast"
    channel: Name
    bitrate: int = Field(1_000_000, gt=0)
    node_ids: dict[Name, int] = Field(description="CAN ids of the frames (command, status, heartbeat, ...)")
    status_timeout: float = Field(0.15, gt=0, description="s without a status frame before the driver raises")

    @model_validator(mode="after")
    def _ids(self) -> CanTransport:
        missing = sorted({"command", "status", "heartbeat"} - set(self.node_ids))
        if missing:
            raise ValueError(f"node_ids must give the {missing} frame id(s)")
        return self


Transport = Annotated[LcmTransport | CanTransport, Field(discriminator="kind")]


class Driver(Strict):
    class_: Name = Field(
        alias="class",
        pattern=r"^[\w./-]+\.py:[A-Za-z_]\w*$",
        description="'driver.py:ClassName', relative to the platform folder",
    )
    command_rate: float = Field(250.0, gt=0, description="Hz at which arm commands are streamed")
    transports: dict[Name, Transport] = Field({}, description="named endpoints: 'arm' and 'hand'")


class Camera(Strict):
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    T_W_C: Pose = Field(description="camera pose in the world (optical frame: z forward, x right, y down)")
    depth_noise: Literal["none", "d435", "d455"] = "d435"


class PlatformConfig(Strict):
    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]
    description: str = ""
    robot: RobotDescription
    arm: Arm
    ik: Ik = Ik()
    gripper: Gripper
    driver: Driver
    cameras: dict[Name, Camera] = {}
