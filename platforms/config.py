"""The schema of ``platforms/<name>/platform.yaml`` (pydantic v2, unknown fields forbidden).

Only per-field checks live here. Checks that relate fields to each other or to the robot description (joint
names, limits, synergies, the driver class) are done by the loader, which knows where each value sits in the file.

Numbers are strict and finite (``qdgrasp.yamlio.StrictModel``) and lie within physical ranges, the constants below:
a value outside them is a typo or an attempt to switch a check off (``status_timeout: .inf`` is no watchdog), never a
robot. docs/platforms.md lists the ranges with their reasons.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from typing import Annotated, Any, Literal
from urllib.parse import parse_qs

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from qdgrasp.realtime import Mode as RealtimeMode
from qdgrasp.yamlio import STRICT

MAX_POSITION = 100.0  # m: poses (base, camera, tool offset) within 100 m of the world origin
MAX_ANGLE = 4 * math.pi  # rad: rpy angles and joint position limits (two turns either way)
MAX_VELOCITY = 20.0  # rad/s or m/s: above the fastest industrial joint (about 14 rad/s)
MAX_ACCELERATION = 500.0  # rad/s^2 or m/s^2
MAX_JERK = 1e6  # rad/s^3 or m/s^3 (the FR3: 5000)
STATUS_TIMEOUT = (0.0, 1.0)  # s, (low, high]: beyond 1 s the arm moves blind for a second
COMMAND_RATE = (50.0, 2000.0)  # Hz, [low, high]: robot interfaces take 125 Hz (UR) to 1 kHz (FR3)


class Strict(BaseModel):
    model_config = STRICT


Vec3 = Annotated[list[Annotated[float, Field(ge=-MAX_POSITION, le=MAX_POSITION)]], Field(min_length=3, max_length=3)]
Angles = Annotated[list[Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE)]], Field(min_length=3, max_length=3)]
Name = Annotated[str, Field(min_length=1)]
CanInterface = Literal["virtual", "udp_multicast", "socketcan", "pcan", "kvaser", "slcan"]
StatusTimeout = Annotated[
    float,
    Field(
        gt=STATUS_TIMEOUT[0],
        le=STATUS_TIMEOUT[1],
        description="s without status before the driver stops the robot and raises; in (0, 1]",
    ),
]
AllowNetwork = Annotated[
    bool,
    Field(
        description="let this transport's packets leave the host (default: TTL 0, loopback only); "
        "LCM: allows a ttl > 0 or a network provider in the url"
    ),
]


def lcm_url_problem(url: str, allow_network: bool) -> str | None:
    """Why ``url`` may send LCM traffic off this host, or None. LCM's udpm default ttl is 0 (host only)."""
    provider, sep, rest = url.partition("://")
    if not sep:
        return f"expected an LCM URL such as udpm://239.255.76.67:7667?ttl=0; found {url!r}"
    if allow_network or provider == "memq":
        return None
    if provider != "udpm":
        return f"LCM provider '{provider}' reaches other hosts; use udpm with ttl=0, or set allow_network: true"
    query = parse_qs(rest.partition("?")[2], keep_blank_values=True)
    ttl = query.get("ttl", ["0"])[-1]
    if not ttl.isdigit():
        return f"expected an integer ttl in {url!r}; found {ttl!r}"
    if int(ttl) > 0:
        return f"ttl={ttl} sends LCM packets off this host; use ttl=0, or set allow_network: true to allow it"
    return None


class Pose(Strict):
    """A rigid transform: position plus either roll-pitch-yaw (rad, fixed axes XYZ as in URDF) or a quaternion."""

    xyz: Vec3 = [0.0, 0.0, 0.0]
    rpy: Angles | None = None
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
    """Overrides of one joint's limits; they may only narrow the URDF's."""

    lower: float | None = Field(None, ge=-MAX_ANGLE, le=MAX_ANGLE, description="rad or m")
    upper: float | None = Field(None, ge=-MAX_ANGLE, le=MAX_ANGLE, description="rad or m")
    velocity: float | None = Field(None, gt=0, le=MAX_VELOCITY, description="rad/s or m/s, in (0, 20]")
    acceleration: float | None = Field(None, gt=0, le=MAX_ACCELERATION, description="rad/s^2 or m/s^2, in (0, 500]")
    jerk: float | None = Field(None, gt=0, le=MAX_JERK, description="rad/s^3 or m/s^3, in (0, 1e6]")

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
    limits: dict[Name, JointLimit] = Field(
        {}, description="overrides of the URDF where the real robot differs: they may only narrow its limits"
    )
    default_acceleration: float = Field(
        5.0, gt=0, le=MAX_ACCELERATION, description="rad/s^2 for joints without an acceleration limit, in (0, 500]"
    )
    configurations: dict[Name, list[Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE)]]] = Field(
        description="named arm configurations; 'home' is required. Optionally 'folded': one known to self-collide"
    )

    @field_validator("joints")
    @classmethod
    def _unique(cls, joints: list[str]) -> list[str]:
        if len(set(joints)) != len(joints):
            raise ValueError("joint names must be unique")
        return joints


class IkParams(Strict):
    position_tolerance: float = Field(1e-4, gt=0, le=0.01, description="m")
    orientation_tolerance: float = Field(1e-3, gt=0, le=0.1, description="rad")
    max_iterations: int = Field(30, ge=1, le=10_000, description="iterations per attempt")
    local_restarts: int = Field(
        4, ge=0, le=10_000, description="restarts near the seed (small perturbations) tried first"
    )
    restarts: int = Field(64, ge=0, le=10_000, description="random restart seeds tried after the seeded attempt")
    parallel_seeds: int = Field(8, ge=1, le=4096, description="restart seeds tried at once per target (vectorised)")
    damping: float = Field(1e-4, gt=0, le=1.0, description="Levenberg-Marquardt damping")
    error_damping: float = Field(0.1, ge=0, le=100.0, description="extra damping per squared error (Sugihara-style)")
    seed: int = Field(0, ge=0, lt=2**32)


def _registered(registry_name: str, field: str, value: Any, loc_model: str) -> str:
    """``value`` if it is a name of the registry (``qdgrasp.platforms.registry``); else a located error listing
    the names there are. A one-field model whose ``Literal`` holds them gives pydantic's own message and location."""
    from qdgrasp.platforms import registry

    head = _head(loc_model, field, tuple(getattr(registry, registry_name).names()))
    return getattr(head.model_validate({field: value}), field)


@lru_cache(maxsize=32)
def _head(loc_model: str, field: str, names: tuple[str, ...]) -> type[BaseModel]:
    return create_model(loc_model, __config__=ConfigDict(extra="ignore"), **{field: (Literal[names], ...)})


def _by_registry(value: Any, registry_name: str, key: str, model_of) -> BaseModel:
    """Validate a mapping by the model its ``key`` names in a registry (``model_of(entry)``)."""
    if isinstance(value, BaseModel):  # a model_copy of a validated platform
        return value
    if not isinstance(value, dict):
        raise ValueError(f"expected a mapping; found {type(value).__name__}")
    from qdgrasp.platforms import registry

    name = _registered(registry_name, key, value.get(key), "Entry")
    return model_of(getattr(registry, registry_name).get(name)).model_validate(value)


class Ik(Strict):
    backend: Name = Field("pinocchio", description="a registered IK backend: pinocchio, placo, pybullet or a plugin's")
    params: Annotated[
        IkParams,
        Field(validate_default=True, description="solver parameters: the backend's own model (a subclass of IkParams)"),
    ] = IkParams()

    @field_validator("backend")
    @classmethod
    def _known(cls, backend: str) -> str:
        from qdgrasp.platforms.registry import IK_BACKENDS

        if backend not in IK_BACKENDS.names():
            raise ValueError(f"unknown IK backend '{backend}'; available: {', '.join(IK_BACKENDS.names())}")
        return backend

    @field_validator("params", mode="wrap")
    @classmethod
    def _backend_params(cls, value: Any, handler, info: ValidationInfo) -> IkParams:
        """The parameters by the backend's own model (the built-ins: IkParams itself)."""
        from qdgrasp.platforms.registry import IK_BACKENDS

        backend = info.data.get("backend")
        model = IK_BACKENDS.get(backend).params if backend is not None else IkParams
        if model is IkParams or isinstance(value, model):
            return handler(value)
        return model.model_validate(value.model_dump() if isinstance(value, BaseModel) else value)


class Synergy(Strict):
    """A named hand posture: ``preshape`` before the approach, ``close`` the closing target.

    Keys are actuated gripper joints; a parallel gripper may use the key ``width`` (m) instead.
    """

    preshape: dict[Name, Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE)]]
    close: dict[Name, Annotated[float, Field(ge=-MAX_ANGLE, le=MAX_ANGLE)]]


class Parallel(Strict):
    max_width: float = Field(gt=0, le=1.0, description="m, fully open")
    joint_per_width: float = Field(gt=0, le=100.0, description="joint value per metre of opening (0.5 for two fingers)")


class Gripper(Strict):
    kind: Name = Field(description="a registered gripper kind: parallel, synergy or a plugin's")
    joints: list[Name] = Field(min_length=1, description="actuated gripper joints; URDF mimic joints follow them")
    parallel: Parallel | None = Field(None, description="the options of a parallel gripper (its name for 'options')")
    options: Any = Field(None, description="the gripper kind's own options, validated by the kind's model")
    synergies: dict[Name, Synergy] = Field(min_length=1)
    default_synergy: Name | None = None

    @field_validator("kind")
    @classmethod
    def _known(cls, kind: str) -> str:
        from qdgrasp.platforms.registry import GRIPPER_KINDS

        if kind not in GRIPPER_KINDS.names():
            raise ValueError(f"unknown gripper kind '{kind}'; available: {', '.join(GRIPPER_KINDS.names())}")
        return kind

    @field_validator("options")
    @classmethod
    def _kind_options(cls, value: Any, info: ValidationInfo) -> Any:
        from qdgrasp.platforms.registry import GRIPPER_KINDS

        kind = info.data.get("kind")
        if value is None or kind is None:
            return value
        model = GRIPPER_KINDS.get(kind).Options
        if model is None:
            raise ValueError(f"gripper kind '{kind}' takes no options")
        return value if isinstance(value, model) else model.model_validate(value)

    @model_validator(mode="after")
    def _parallel_is_options(self) -> Gripper:
        if self.parallel is not None:
            if self.kind != "parallel":
                raise ValueError(f"a 'parallel' block belongs to a parallel gripper; this one is '{self.kind}'")
            if self.options is not None:
                raise ValueError("give the parallel gripper's options once: 'parallel' or 'options', not both")
        return self

    @property
    def kind_options(self) -> BaseModel | None:
        """The options of the gripper kind (a parallel gripper's are written ``parallel:``)."""
        return self.parallel if self.parallel is not None else self.options


class LcmTransport(Strict):
    kind: Literal["lcm"]
    protocol: Name = Field(
        description="drake_panda: drake's lcmt_panda_command/status; joint: qdgrasp_lcm.lcmt_joint_command/status; "
        "or an LCM protocol a plugin registers"
    )
    allow_network: AllowNetwork = False  # before url: the url's check reads it
    url: Name = Field("udpm://239.255.76.67:7667?ttl=0", description="LCM URL; ttl must be 0 unless allow_network")
    command_channel: Name
    status_channel: Name
    status_timeout: StatusTimeout = 0.15

    @field_validator("url")
    @classmethod
    def _host_only(cls, url: str, info: ValidationInfo) -> str:
        problem = lcm_url_problem(url, bool(info.data.get("allow_network")))
        if problem:
            raise ValueError(problem)
        return url


class CanTransport(Strict):
    kind: Literal["can"]
    protocol: Name = Field(
        description="sih: the SIH hand frames (specified in platforms/transports/sih_can.py), or a CAN protocol a "
        "plugin registers"
    )
    interface: CanInterface = "udp_multicast"
    channel: Name
    bitrate: int = Field(1_000_000, ge=10_000, le=8_000_000, description="bit/s (CAN FD data phase: up to 8 M)")
    node_ids: dict[Name, Annotated[int, Field(ge=0, le=0x1FFFFFFF)]] = Field(
        description="CAN ids of the frames (command, status, heartbeat, ...): 11 or 29 bits"
    )
    status_timeout: StatusTimeout = 0.15
    allow_network: AllowNetwork = False

    @model_validator(mode="after")
    def _ids(self) -> CanTransport:
        missing = sorted({"command", "status", "heartbeat"} - set(self.node_ids))
        if missing:
            raise ValueError(f"node_ids must give the {missing} frame id(s)")
        return self


Transport = Annotated[
    BaseModel,
    PlainValidator(
        lambda v: _by_registry(v, "PROTOCOLS", "protocol", lambda spec: spec.config),
        json_schema_input_type=Annotated[LcmTransport | CanTransport, Field(discriminator="kind")],
    ),
]
"""One ``driver.transports`` entry, validated by the model of the protocol it names (``registry.PROTOCOLS``)."""


class Driver(Strict):
    class_: Name = Field(
        alias="class",
        pattern=r"^[\w./-]+\.py:[A-Za-z_]\w*$",
        description="'driver.py:ClassName': a file inside the platform folder (no '..', no absolute path)",
    )
    command_rate: float = Field(
        250.0,
        ge=COMMAND_RATE[0],
        le=COMMAND_RATE[1],
        description="Hz at which arm commands are streamed, in [50, 2000]",
    )
    transports: dict[Name, Transport] = Field({}, description="named endpoints: 'arm' and 'hand'")
    realtime: RealtimeMode = Field(
        "if_permitted",
        description="SCHED_FIFO for the command stream and the status receivers (qdgrasp/realtime.py): if_permitted "
        "promotes them when the OS allows it, enforce refuses to connect otherwise, off leaves them normal",
    )
    options: dict[Name, Any] = Field(
        {}, description="settings of the driver class, validated by its own pydantic model `Options` if it has one"
    )


class Training(Strict):
    """Where the object rests while a repertoire is trained (``qdgrasp train``), in the world frame."""

    object_xy: Annotated[
        list[Annotated[float, Field(ge=-MAX_POSITION, le=MAX_POSITION)]], Field(min_length=2, max_length=2)
    ] = Field([0.55, 0.0], description="m: the object's position on the table (x, y)")
    object_yaw: float = Field(0.0, ge=-MAX_ANGLE, le=MAX_ANGLE, description="rad about the vertical")


class Camera(Strict):
    """A pinhole RGB-D camera, fixed in the world (``T_W_C``) or carried by a robot link (``link`` and ``T_L_C``: a
    wrist camera, whose world pose is the link's at the moment of capture)."""

    width: int = Field(gt=0, le=16384)
    height: int = Field(gt=0, le=16384)
    fx: float = Field(gt=0, le=1e5, description="pixels")
    fy: float = Field(gt=0, le=1e5, description="pixels")
    cx: float = Field(ge=-16384, le=16384, description="pixels")
    cy: float = Field(ge=-16384, le=16384, description="pixels")
    T_W_C: Pose | None = Field(
        None, description="a world-fixed camera's pose in the world (optical frame: z forward, x right, y down)"
    )
    link: Name | None = Field(None, description="a wrist camera: the URDF link that carries it")
    T_L_C: Pose | None = Field(None, description="a wrist camera: its optical frame in the frame of `link`")
    depth_noise: Literal["none", "d435", "d455"] = "d435"
    rate: float = Field(30.0, gt=0, le=1000, description="frames/s the camera delivers")
    max_age: float | None = Field(
        None,
        gt=0,
        le=60,
        description="s: a frame stamped earlier than this is stale (default: 5 frame periods, >= 0.2 s)",
    )
    timeout: float | None = Field(
        None,
        gt=0,
        le=600,
        description="s without a fresh frame before the camera counts as lost (default: 2 max_age, >= 1 s)",
    )

    @model_validator(mode="after")
    def _one_mount(self) -> Camera:
        if self.link is None and self.T_L_C is not None:
            raise ValueError("T_L_C is the pose on a link: give `link` too (or T_W_C for a world-fixed camera)")
        if self.link is not None and self.T_L_C is None:
            raise ValueError(f"a camera on link '{self.link}' needs T_L_C, its optical frame in the link's frame")
        if (self.link is None) == (self.T_W_C is None):
            raise ValueError(
                "give either T_W_C (a world-fixed camera) or link and T_L_C (a camera on a robot link), not both"
                if self.link
                else "expected T_W_C (a world-fixed camera) or link and T_L_C (a camera on a robot link); found neither"
            )
        return self

    @property
    def on_link(self) -> bool:
        return self.link is not None

    def pose(self, link_pose: Callable[[str], np.ndarray] | None = None) -> np.ndarray:
        """``T_W_C`` now: the fixed pose, or for a wrist camera ``link_pose(link) @ T_L_C`` (the link's world pose
        at capture, e.g. from the arm's forward kinematics or the simulator)."""
        if self.link is None:
            return self.T_W_C.matrix()
        if link_pose is None:
            raise ValueError(f"the camera on link '{self.link}' moves with the arm: its pose needs the link's pose")
        return np.asarray(link_pose(self.link), float) @ self.T_L_C.matrix()

    @property
    def stale_after(self) -> float:
        """s: the age beyond which a frame is stale (``max_age``, default five frame periods, at least 0.2 s)."""
        return self.max_age if self.max_age is not None else max(0.2, 5.0 / self.rate)

    @property
    def lost_after(self) -> float:
        """s without a fresh frame before the camera is lost (``timeout``, default twice the age limit, >= 1 s)."""
        return self.timeout if self.timeout is not None else max(1.0, 2.0 * self.stale_after)


class PlatformConfig(Strict):
    name: Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]
    description: str = ""
    robot: RobotDescription
    arm: Arm
    ik: Ik = Ik()
    gripper: Gripper
    driver: Driver
    cameras: dict[Name, Camera] = {}
    training: Training = Field(Training(), description="the training scene: where the object rests")
