"""The behaviour registry: the names that tree leaves (``behaviour: Name``) resolve to.

Behaviours register with the ``@register("Name")`` decorator, or from another distribution through the entry-point
group ``qdgrasp.behaviours`` (``Name = "package.module:Class"``), loaded only when a tree asks for that name. The
generic built-ins (Wait, SetBlackboard, CheckBlackboard, Fail, Log) are always available.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from collections.abc import Callable
from functools import lru_cache
from typing import TypeVar

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.skills.tree.leaf import Leaf

ENTRY_POINT_GROUP = "qdgrasp.behaviours"
RESERVED_PORTS = ("name", "ID")
_PORT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
L = TypeVar("L", bound=type[Leaf])

_classes: dict[str, type[Leaf]] = {}


def register(name: str, *, replace: bool = False) -> Callable[[L], L]:
    """Class decorator: make a Leaf subclass available to trees as ``behaviour: <name>``."""

    def decorate(cls: L) -> L:
        if not (isinstance(cls, type) and issubclass(cls, Leaf)):
            raise TypeError(f"@register({name!r}) expects a subclass of qdgrasp.skills.tree.Leaf; found {cls!r}")
        both = set(cls.inputs) & set(cls.outputs)
        if both:
            raise TypeError(f"behaviour '{name}': port names {sorted(both)} are both inputs and outputs")
        bad = [p for p in (*cls.inputs, *cls.outputs) if not _PORT_NAME.fullmatch(p) or p in RESERVED_PORTS]
        if bad:
            raise TypeError(
                f"behaviour '{name}': port names {bad} must be identifiers other than {', '.join(RESERVED_PORTS)} "
                "(reserved by BehaviorTree.CPP's XML)"
            )
        existing = _classes.get(name)
        if existing is not None and not replace and _origin(existing) != _origin(cls):
            raise ConfigError(
                f"behaviour '{name}' is registered twice: {_origin(existing)} and {_origin(cls)} "
                "(pick another name, or register(..., replace=True))"
            )
        if "behaviour_name" not in cls.__dict__:
            cls.behaviour_name = name
        _classes[name] = cls
        return cls

    return decorate


def _origin(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _builtins() -> None:
    importlib.import_module("qdgrasp.skills.tree.builtins")


def names() -> list[str]:
    """Every behaviour name a tree may use (entry points included, not yet imported)."""
    _builtins()
    return sorted(set(_classes) | set(_entry_points()))


def get(name: str) -> type[Leaf]:
    """The class registered as ``name``; NotFoundError lists the available names."""
    _builtins()
    if name not in _classes and name in _entry_points():
        obj = _entry_points()[name].load()
        if isinstance(obj, type) and issubclass(obj, Leaf) and name not in _classes:
            register(name)(obj)
    if name not in _classes:
        raise NotFoundError(
            f"unknown behaviour '{name}'; available: {', '.join(names())} "
            f"(register one with @register('{name}') or the '{ENTRY_POINT_GROUP}' entry-point group)"
        )
    return _classes[name]
