"""Named extension points of a platform: transport protocols, IK backends and gripper kinds.

Each registry maps a name (what platform.yaml writes: ``protocol: joint``, ``ik.backend: placo``,
``gripper.kind: parallel``) to an object. The built-in names are listed here as ``module:attribute`` strings,
imported on first use; another distribution adds names through an entry-point group (``[project.entry-points.
"qdgrasp.transports"]`` ``my_proto = "my_pkg.link:MY_PROTOCOL"``), and code may call ``register``. Each entry
brings the pydantic model of its own configuration, which the platform loader validates with file and line.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from pydantic import BaseModel

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.platforms.config import CanTransport, IkParams, LcmTransport

T = TypeVar("T")


def load_ref(ref: object) -> object:
    """``ref`` itself, or the attribute a ``"module:attribute"`` string names (imported now)."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class Protocol:
    """A joint-level transport protocol: the model of its ``driver.transports.<name>`` block (with ``kind`` and
    ``protocol`` fields) and the classes of its two ends, each built as ``cls(config, n, lower, upper)``: the
    driver's ``client`` and the robot side's ``server`` (what ``qdgrasp sim-server`` runs; None: no simulator).
    Both ends follow ``qdgrasp.platforms.transports.links.Link``. Classes may be given as ``"module:Class"``."""

    config: type[BaseModel]
    client: type | str
    server: type | str | None = None


@dataclass(frozen=True)
class IkBackend:
    """A kinematics backend: the model of ``ik.params`` (a subclass of ``IkParams``: the restarts and tolerances
    every backend honours) and the ``Kinematics`` subclass, or ``"module:Class"`` (imported when first used)."""

    kinematics: type | str
    params: type[IkParams] = IkParams


class Registry(Generic[T]):
    """Names of one kind of extension: built-ins, then the entry-point group ``group``, then ``register`` calls."""

    def __init__(self, what: str, group: str, builtins: dict[str, object], check: Callable[[str, object], None]):
        self.what, self.group = what, group
        self._refs: dict[str, object] = dict(builtins)
        self._loaded: dict[str, T] = {}
        self._check = check
        self._scanned = False

    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        for ep in importlib.metadata.entry_points(group=self.group):
            known = self._refs.get(ep.name)
            target = known.value if isinstance(known, importlib.metadata.EntryPoint) else known
            if known is not None and target != ep.value:
                raise ConfigError(
                    f"{self.what} '{ep.name}' is defined twice: {target} and {ep.value} (entry point group "
                    f"'{self.group}'); rename one"
                )
            self._refs.setdefault(ep.name, ep)

    def names(self) -> list[str]:
        """Every registered name (entry points included, not imported)."""
        self._scan()
        return sorted(set(self._refs) | set(self._loaded))

    def get(self, name: str) -> T:
        """The object registered as ``name``; NotFoundError lists the names there are."""
        self._scan()
        if name not in self._loaded:
            ref = self._refs.get(name)
            if ref is None:
                raise NotFoundError(
                    f"unknown {self.what} '{name}'; available: {', '.join(self.names())} "
                    f"(add one through the '{self.group}' entry-point group)"
                )
            obj = ref.load() if isinstance(ref, importlib.metadata.EntryPoint) else load_ref(ref)
            self._check(name, obj)
            self._loaded[name] = obj
        return self._loaded[name]

    def register(self, name: str, obj: T, *, replace: bool = False) -> T:
        """Add ``obj`` as ``name`` from code (tests, a plugin's import); a name taken by another object is refused."""
        self._scan()
        if not replace and name in self.names() and self._loaded.get(name, None) is not obj:
            raise ConfigError(f"{self.what} '{name}' is already registered; pass replace=True to replace it")
        self._check(name, obj)
        self._loaded[name] = obj
        self._refs.pop(name, None)
        return obj

    def unregister(self, name: str) -> None:
        """Forget a name added by ``register`` (tests)."""
        self._loaded.pop(name, None)
        self._refs.pop(name, None)

    def refresh(self) -> None:
        """Read the entry points again: a distribution installed since the first look (tests, notebooks)."""
        for name, ref in list(self._refs.items()):
            if isinstance(ref, importlib.metadata.EntryPoint):
                del self._refs[name]
                self._loaded.pop(name, None)
        self._scanned = False


def _protocol(name: str, obj: object) -> None:
    if not (isinstance(obj, Protocol) and isinstance(obj.config, type) and issubclass(obj.config, BaseModel)):
        raise ConfigError(f"protocol '{name}': expected a qdgrasp.platforms.registry.Protocol; found {obj!r}")
    missing = {"kind", "protocol"} - set(obj.config.model_fields)
    if missing:
        raise ConfigError(f"protocol '{name}': its config model {obj.config.__name__} lacks {sorted(missing)}")


def _backend(name: str, obj: object) -> None:
    if not (isinstance(obj, IkBackend) and isinstance(obj.params, type) and issubclass(obj.params, IkParams)):
        raise ConfigError(
            f"IK backend '{name}': expected a qdgrasp.platforms.registry.IkBackend whose params model subclasses "
            f"IkParams; found {obj!r}"
        )


def _gripper(name: str, obj: object) -> None:
    from qdgrasp.platforms.gripper import GripperKind

    if not (isinstance(obj, type) and issubclass(obj, GripperKind)):
        raise ConfigError(f"gripper kind '{name}': expected a subclass of GripperKind; found {obj!r}")


_LINKS = "qdgrasp.platforms.transports.links"
_KIN = "qdgrasp.platforms.kinematics"
PROTOCOLS: Registry[Protocol] = Registry(
    "transport protocol",
    "qdgrasp.transports",
    {
        "drake_panda": Protocol(LcmTransport, f"{_LINKS}:DrakePandaClient", f"{_LINKS}:DrakePandaServer"),
        "joint": Protocol(LcmTransport, f"{_LINKS}:JointLcmClient", f"{_LINKS}:JointLcmServer"),
        "sih": Protocol(CanTransport, f"{_LINKS}:SihCanClient", f"{_LINKS}:SihCanServer"),
    },
    _protocol,
)
IK_BACKENDS: Registry[IkBackend] = Registry(
    "IK backend",
    "qdgrasp.ik_backends",
    {
        "pinocchio": IkBackend(f"{_KIN}.pinocchio_backend:PinocchioKinematics"),
        "placo": IkBackend(f"{_KIN}.placo_backend:PlacoKinematics"),
        "pybullet": IkBackend(f"{_KIN}.pybullet_backend:PybulletKinematics"),
    },
    _backend,
)
GRIPPER_KINDS: Registry = Registry(
    "gripper kind",
    "qdgrasp.grippers",
    {"parallel": "qdgrasp.platforms.gripper:ParallelKind", "synergy": "qdgrasp.platforms.gripper:SynergyKind"},
    _gripper,
)
