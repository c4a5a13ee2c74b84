"""The mission file: which platform, which world (simulation, a simulated robot behind the real drivers, or the real
robot's endpoints), and the tasks, each a tree with parameters, a timeout and what to do when it fails."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, Field, ValidationInfo, field_validator, model_validator

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.platforms.config import AllowNetwork, CanInterface, StatusTimeout, lcm_url_problem
from qdgrasp.yamlio import STRICT, load_yaml, validate

MAX_TASK_SECONDS = 7 * 24 * 3600.0  # a task timeout beyond a week is a typo
MAX_PLACE = 10.0  # m: objects are placed within 10 m of the world origin


class Strict(BaseModel):
    model_config = STRICT


MAX_CONVEYOR = 0.05  # m/s: the moving-object scenarios cover a conveyor up to 5 cm/s
MAX_CIRCLE = 0.03  # m/s along the circle: "slow"
PUSH_DISTANCE = (0.03, 0.08)  # m: a push displaces the object 3-8 cm ...
MAX_PUSH_TURN = 45.0  # deg: ... and turns it up to 45 deg


class Conveyor(Strict):
    """Constant velocity along a line in the table plane, from where the object was placed."""

    kind: Literal["conveyor"]
    speed: Annotated[float, Field(ge=0, le=MAX_CONVEYOR, description="m/s, 0 to 0.05")]
    direction: Annotated[float, Field(ge=-360, le=360, description="deg from the world x axis, about z")] = 0.0
    lead: Annotated[float, Field(ge=0, le=60, description="s: the object starts this long upstream of its pose")] = 0.0
    reachable_for: Annotated[
        float,
        Field(ge=0, le=60, description="s: with pose random, a pose drawn where the object stays reachable this long"),
    ] = 0.0

    def path(self, rng: np.random.Generator):
        from qdgrasp.sim.world import conveyor

        return conveyor(self.speed, math.radians(self.direction), self.lead)

    def offsets(self) -> list[np.ndarray]:
        """World xy offsets (m) from the placed pose where the object must be reachable too: where it starts and
        where it is ``reachable_for`` s later (none without ``reachable_for``)."""
        if self.reachable_for <= 0 or self.speed <= 0:
            return []
        a = math.radians(self.direction)
        v = self.speed * np.array([math.cos(a), math.sin(a)])
        return ([-v * self.lead] if self.lead > 0 else []) + [v * (self.reachable_for - self.lead)]


class Circle(Strict):
    """The object's origin on a circle through its placed pose (its orientation unchanged): a slow turntable."""

    kind: Literal["circle"]
    radius: Annotated[float, Field(gt=0, le=0.2, description="m")] = 0.05
    speed: Annotated[float, Field(ge=0, le=MAX_CIRCLE, description="m/s along the circle")] = 0.01
    direction: Annotated[float, Field(ge=-360, le=360, description="deg: from the pose towards the centre")] = 90.0

    def path(self, rng: np.random.Generator):
        from qdgrasp.sim.world import circle

        return circle(self.radius, self.speed, math.radians(self.direction))


class Push(Strict):
    """One push at a random moment of the window: the object displaced ``distance`` and turned by ``turn``."""

    kind: Literal["push"]
    distance: Annotated[float, Field(ge=PUSH_DISTANCE[0], le=PUSH_DISTANCE[1], description="m, 0.03 to 0.08")]
    turn: Annotated[float, Field(ge=-MAX_PUSH_TURN, le=MAX_PUSH_TURN, description="deg about z, at most 45")] = 0.0
    direction: Annotated[float | None, Field(ge=-360, le=360, description="deg; default: random")] = None
    window: list[float] = Field(
        [1.0, 4.0], description="s of motion (the world's clock runs while the robot moves): when the push happens"
    )
    duration: Annotated[float, Field(gt=0, le=2, description="s the push takes")] = 0.3

    @field_validator("window")
    @classmethod
    def _ordered(cls, v):
        if len(v) != 2 or not (0 <= v[0] <= v[1] <= 600):
            raise ValueError("expected [earliest, latest] seconds, 0 <= earliest <= latest <= 600")
        return v

    def path(self, rng: np.random.Generator):
        """The push's moment (and its direction when not given) drawn from ``rng``: a seed fixes them."""
        from qdgrasp.sim.world import push

        at = float(rng.uniform(*self.window))
        direction = (
            math.radians(self.direction) if self.direction is not None else float(rng.uniform(-math.pi, math.pi))
        )
        return push(self.distance, math.radians(self.turn), direction, at, self.duration)


ObjectMotion = Annotated[Conveyor | Circle | Push, Field(discriminator="kind")]


class PlacedObject(Strict):
    name: str = Field(description="catalogue object")
    pose: Literal["random"] | list[float] = Field(
        "random", description="'random' (a random pose the platform's repertoire can reach) or [x, y, yaw]"
    )
    face: int | None = Field(
        None,
        ge=0,
        le=63,
        description="the stable face it rests on (`qdgrasp repertoire faces OBJECT`); default: a random pose rests as "
        "the object's default repertoire was trained, [x, y, yaw] stands as the mesh stands",
    )
    motion: ObjectMotion | None = Field(
        None, description="simulation: scripted motion of the object (conveyor, circle or push) until it is grasped"
    )

    @field_validator("pose")
    @classmethod
    def _xy_yaw(cls, v):
        if isinstance(v, list) and (
            len(v) != 3 or not all(math.isfinite(x) for x in v) or max(abs(v[0]), abs(v[1])) > MAX_PLACE
        ):
            raise ValueError(f"expected [x, y, yaw] (m, m, rad), finite, x and y within {MAX_PLACE:g} m")
        return v


class CameraSource(Strict):
    """Where the mission's camera frames come from; the intrinsics and ``T_W_C`` are always the platform's."""

    kind: Literal["sim", "lcm", "realsense", "recorded"] = Field(
        description="sim: rendered in this process (world: sim); lcm: drake lcmt_image_array from another process "
        "(a sim-server's cameras, a camera driver); realsense: an Intel RealSense D4xx on this host (pyrealsense2); "
        "recorded: the frames a run recorded (path)"
    )
    path: str | None = Field(None, description="recorded: the folder of frames.jsonl (relative to the mission file)")
    url: str | None = Field(None, description="lcm: the LCM URL (default: the arm's LCM group, next port)")
    channel: str | None = Field(None, description="lcm: the channel (default QDGRASP_RGBD_<CAMERA>)")
    serial: str | None = Field(None, description="realsense: the device's serial number (default: the only one)")
    fps: Annotated[int, Field(ge=1, le=90)] = 30
    stale: Annotated[float, Field(gt=0, le=60, description="s: an older newest frame is a lost camera")] = 2.0

    @field_validator("url")
    @classmethod
    def _host_only(cls, url: str | None) -> str | None:
        problem = url and lcm_url_problem(url, False)
        if problem:
            raise ValueError(problem)
        return url


class World(Strict):
    kind: Literal["sim", "sim-server", "robot"] = Field(
        "sim",
        description="sim: pybullet in this process; sim-server: a simulated robot in another process behind the "
        "platform's real drivers; robot: the real drivers at the platform's endpoints",
    )
    camera: str | None = Field(None, description="the platform camera perception uses (default: its first)")
    camera_source: CameraSource | None = Field(
        None,
        description="default: sim for world sim, lcm (the sim-server's live cameras) for sim-server; robot: required",
    )
    objects: list[PlacedObject] = []
    allow_network: AllowNetwork = False  # before lcm_url: its check reads it
    lcm_url: str | None = Field(None, description="replaces the platform's LCM URL; ttl must be 0 unless allow_network")
    can_channel: str | None = None
    can_interface: CanInterface | None = None
    status_timeout: StatusTimeout | None = Field(
        None,
        description="s: the drivers' status timeout on every transport (default: the platform's; sim-server: 0.5, "
        "its robot side is a process sharing this machine's CPU)",
    )
    realtime: bool = Field(False, description="sim: step the physics in real time (as with --gui)")

    @field_validator("lcm_url")
    @classmethod
    def _host_only(cls, url: str | None, info: ValidationInfo) -> str | None:
        problem = url and lcm_url_problem(url, bool(info.data.get("allow_network")))
        if problem:
            raise ValueError(problem)
        return url

    @model_validator(mode="after")
    def _motion_in_sim(self):
        moving = [o.name for o in self.objects if o.motion is not None]
        if moving and self.kind != "sim":
            raise ValueError(f"objects {moving} have a scripted motion: only world kind 'sim' moves objects")
        return self


class Task(Strict):
    tree: str = Field(description="tree name (trees/) or path")
    name: str | None = None
    params: dict = {}
    timeout: Annotated[float, Field(gt=0, le=MAX_TASK_SECONDS, description="s, at most a week")] = 120.0
    on_failure: Literal["continue", "abort"] = "continue"


class Mission(Strict):
    description: str = ""
    platform: str
    world: World = World()
    tasks: Annotated[list[Task], Field(min_length=1)]


def builtin_mission_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "missions"


def load_mission(path_or_name: str | Path) -> tuple[Mission, Path]:
    """A validated mission (errors name the file and line) and its path; a bare name looks in missions/."""
    path = Path(path_or_name)
    if not path.exists() and not path.suffix:
        path = builtin_mission_dir() / f"{path_or_name}.yaml"
    if not path.exists():
        found = sorted(p.stem for p in builtin_mission_dir().glob("*.yaml"))
        raise NotFoundError(f"no mission file {path_or_name}; built-in missions: {', '.join(found) or 'none'}")
    data, lines = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError("a mission file is a mapping (platform, world, tasks)", file=str(path), line=1)
    mission = validate(Mission, data, lines)
    from qdgrasp.platforms import discover
    from qdgrasp.skills.tree import load_tree

    platforms = discover()
    if mission.platform not in platforms and not Path(mission.platform).exists():
        raise lines.error(
            ("platform",), f"unknown platform '{mission.platform}'; available: {', '.join(sorted(platforms))}"
        )
    for i, task in enumerate(mission.tasks):
        try:  # every tree validated before the robot moves
            load_tree(_resolve_tree(task.tree, path.parent), task.params)
        except ConfigError as exc:
            raise lines.error(("tasks", i, "tree"), f"tree '{task.tree}' is invalid: {exc}") from None
        except NotFoundError as exc:
            raise lines.error(("tasks", i, "tree"), str(exc)) from None
    return mission, path


def _resolve_tree(ref: str, folder: Path) -> str:
    """A tree path relative to the mission's folder if it exists there, else the name for the tree search path."""
    local = folder / ref
    return str(local) if local.exists() else ref
