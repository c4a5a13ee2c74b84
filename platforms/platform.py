"""``Platform``: one validated robot plugin (config + description), the immutable model every part shares.

Heavy per-process objects (kinematics, collision) are built on demand from it, like pinocchio's Model -> Data: the
immutable models (parsed URDF, arm chain, collision geometry) once per process, shared by every platform object
with the same description and configuration (``shared_model``); each ``kinematics()`` / ``collision()`` call gets
its own mutable data on top (cheap), so threads never share one.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from qdgrasp.errors import ConfigError
from qdgrasp.platforms.config import PlatformConfig
from qdgrasp.platforms.description import Description
from qdgrasp.platforms.gripper import GripperModel
from qdgrasp.yamlio import LineMap

_MODELS: dict[tuple, object] = {}  # (kind, model key) -> immutable model, for the life of the process
_MODELS_LOCK = threading.Lock()


@dataclass(frozen=True)
class JointLimits:
    """Arm joint limits after the platform's overrides: arrays in ``arm.joints`` order."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def contains(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        q = np.asarray(q)
        return np.all((q >= self.lower - tol) & (q <= self.upper + tol), axis=-1)


class Platform:
    def __init__(self, config: PlatformConfig, folder: Path, lines: LineMap, description: Description):
        self.config = config
        self.folder = folder
        self.lines = lines
        self.description = description
        self.limits = _merge_limits(config, description)

    def __repr__(self) -> str:
        return f"Platform({self.name!r}, {self.folder})"

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def arm_joints(self) -> list[str]:
        return list(self.config.arm.joints)

    @property
    def n_arm(self) -> int:
        return len(self.config.arm.joints)

    @property
    def T_W_B(self) -> np.ndarray:
        return self.config.robot.base_pose.matrix()

    def configuration(self, name: str = "home") -> np.ndarray:
        from qdgrasp.errors import NotFoundError

        if name not in self.config.arm.configurations:
            raise NotFoundError(
                f"platform '{self.name}' has no configuration '{name}'; it has {sorted(self.config.arm.configurations)}"
            )
        return np.array(self.config.arm.configurations[name], dtype=float)

    @property
    def home(self) -> np.ndarray:
        return self.configuration("home")

    @cached_property
    def gripper(self) -> GripperModel:
        return GripperModel(self.config.gripper, self.description.mimics)

    def with_endpoints(
        self,
        lcm_url: str | None = None,
        can_channel: str | None = None,
        can_interface: str | None = None,
        allow_network: bool | None = None,
        status_timeout: float | None = None,
    ) -> Platform:
        """The same platform with its LCM URL and/or CAN bus replaced (e.g. to run two simulators side by side).
        ``allow_network``, ``status_timeout``: set on every transport (a mission's own choice); None keeps the
        platform's."""
        transports = {}
        for name, t in self.config.driver.transports.items():
            update = {} if allow_network is None else {"allow_network": allow_network}
            if status_timeout is not None:
                update["status_timeout"] = status_timeout
            if t.kind == "lcm" and lcm_url:
                update["url"] = lcm_url
            if t.kind == "can":
                update.update({k: v for k, v in (("channel", can_channel), ("interface", can_interface)) if v})
            # a plugin's transport takes what its model has
            transports[name] = t.model_copy(update={k: v for k, v in update.items() if k in type(t).model_fields})
        return self.with_driver(transports=transports)

    def with_driver(self, **settings) -> Platform:
        """The same platform with these ``driver`` settings replaced (``realtime="off"``, ``transports=...``)."""
        unknown = sorted(set(settings) - set(type(self.config.driver).model_fields))
        if unknown:
            raise ConfigError(f"{self.name}: driver has no setting {', '.join(map(repr, unknown))}")
        driver = self.config.driver.model_copy(update=settings)
        config = self.config.model_copy(update={"driver": driver})
        return Platform(config, self.folder, self.lines, self.description)

    def driver_class(self) -> type:
        """Import the class named by ``driver.class`` from the platform folder (no package import by name)."""
        file, cls = self.config.driver.class_.split(":")
        path = self.folder / file
        module_name = f"qdgrasp_platform_{self.name}_{path.stem}"
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
        return getattr(module, cls)

    @cached_property
    def driver_options(self):
        """``driver.options``, validated by the driver class's ``Options`` model if it has one (else the mapping)."""
        model = getattr(self.driver_class(), "Options", None)
        options = self.config.driver.options
        return options if model is None else model.model_validate(options)

    @cached_property
    def model_key(self) -> tuple:
        """What the models depend on: the description (its merged URDF's file name carries a content hash) and the
        configuration except the driver's transports (``with_endpoints`` copies share the models)."""
        pairs = tuple(sorted(tuple(sorted(p)) for p in self.description.disabled_pairs))
        return str(self.description.urdf_path), pairs, self.config.model_dump_json(exclude={"driver"})

    def shared_model(self, kind: str, build: Callable[[Platform], object]):
        """The immutable model ``kind`` of this platform, built by ``build(self)`` on first use in this process and
        then shared: never mutate it; put per-call state in data made from it."""
        key = (kind, self.model_key)
        with _MODELS_LOCK:
            if key not in _MODELS:
                _MODELS[key] = build(self)
            return _MODELS[key]

    def kinematics(self, backend: str | None = None):
        from qdgrasp.platforms.kinematics import make_kinematics

        return make_kinematics(self, backend)

    def collision(self):
        from qdgrasp.platforms.collision import CollisionChecker

        return CollisionChecker(self)


def _merge_limits(cfg: PlatformConfig, desc: Description) -> JointLimits:
    rows = []
    for j in cfg.arm.joints:
        lo, hi, vel = desc.joint_limits.get(j, (-np.inf, np.inf, np.inf))
        o = cfg.arm.limits.get(j)
        acc, jerk = cfg.arm.default_acceleration, np.inf
        if o is not None:
            lo = lo if o.lower is None else o.lower
            hi = hi if o.upper is None else o.upper
            vel = vel if o.velocity is None else o.velocity
            acc = acc if o.acceleration is None else o.acceleration
            jerk = jerk if o.jerk is None else o.jerk
        rows.append((lo, hi, vel, acc, jerk))
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return JointLimits(*(a[:, i].copy() for i in range(5)))
