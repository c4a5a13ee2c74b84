"""Typed ports and their bindings: what a behaviour reads and writes, checked before a tree runs.

A behaviour class declares ``inputs`` and ``outputs`` as ``{name: Port(...)}``. In a tree each port is *bound* either
to a literal (inputs only; checked against the port's type when the tree is loaded) or to a blackboard key written
``"{key}"`` (relative to the enclosing subtree's namespace) or ``"{/abs/key}"`` (absolute).
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import py_trees

_SEGMENT = r"[A-Za-z_][A-Za-z0-9_]*"
_KEY = re.compile(rf"/?{_SEGMENT}(?:/{_SEGMENT})*")


@dataclass(frozen=True)
class Key:
    """A blackboard key bound to a port; ``path`` is absolute ("/object_pose") except in subtree templates."""

    path: str

    def __str__(self) -> str:
        return "{" + self.path + "}"


def is_key_text(value: Any) -> bool:
    """A string in braces names a blackboard key; everything else is a literal."""
    return isinstance(value, str) and len(value) >= 2 and value[0] == "{" and value[-1] == "}"


def parse_key(text: str, namespace: str | None = "/") -> Key:
    """``"{pose}"`` -> ``Key("/ns/pose")``; with ``namespace=None`` a relative key stays relative (templates)."""
    inner = text[1:-1] if is_key_text(text) else text
    if not _KEY.fullmatch(inner):
        raise ValueError(
            f"invalid blackboard key {text!r}: expected '{{name}}' or '{{/abs/name}}' with names made of letters, "
            "digits and '_', separated by '/'"
        )
    if namespace is None:
        return Key(inner)
    return Key(py_trees.blackboard.Blackboard.absolute_name(namespace, inner))


def as_binding(value: Any, namespace: str = "/") -> Any:
    """A binding as stored: a ``Key`` for ``"{...}"`` strings (and Keys), the literal itself otherwise."""
    if isinstance(value, Key):
        return value
    return parse_key(value, namespace) if is_key_text(value) else value


@dataclass(frozen=True)
class Port:
    """One typed input or output of a behaviour.

    ``type`` is a type, a tuple of types, ``typing.Any``, or a type named ``"package.module:Class"``: imported when a
    value is first checked, so validating, drawing and exporting a tree need not import what its behaviours compute
    with (torch, OMPL, pybullet). ``required``: an input must be bound and, when bound to a
    key, present on the blackboard at tick time (else the behaviour fails with ``missing_input``); an output must be
    bound. ``default`` is what an unbound input reads.
    """

    type: Any = Any
    required: bool = False
    default: Any = None
    doc: str = ""

    def __post_init__(self) -> None:
        if self.required and self.default is not None:
            raise ValueError("a required port cannot have a default (it must be bound)")
        if self.default is not None:
            object.__setattr__(self, "default", self.coerce(self.default))

    @property
    def types(self) -> tuple[type, ...] | None:
        """The accepted types, or None for any."""
        if self.type is Any:
            return None
        return tuple(_resolve(t) for t in (self.type if isinstance(self.type, tuple) else (self.type,)))

    @property
    def type_name(self) -> str:
        if self.type is Any:
            return "any"
        types = self.type if isinstance(self.type, tuple) else (self.type,)
        return " | ".join(t.rpartition(":")[2] if isinstance(t, str) else getattr(t, "__name__", str(t)) for t in types)

    def coerce(self, value: Any) -> Any:
        """``value`` as this port's type, or TypeError saying what was expected and found.

        The only conversions are the lossless ones YAML needs: int -> float, list -> tuple / numpy array.
        A bool is never taken for a number.
        """
        types = self.types
        if types is None:
            return value
        for t in types:
            if _is_instance(value, t):
                return value
        for t in types:
            converted = _convert(value, t)
            if converted is not None:
                return converted
        raise TypeError(f"expected {self.type_name}; found {describe(value)}")


@cache
def _resolve(t: type | str) -> type:
    """A type, or the class a ``"package.module:Class"`` string names."""
    if not isinstance(t, str):
        return t
    module, _, name = t.partition(":")
    return getattr(importlib.import_module(module), name)


def _is_instance(value: Any, t: type) -> bool:
    if t is type(None):
        return value is None
    if isinstance(value, bool) and t in (int, float):
        return False
    return isinstance(value, t)


def _convert(value: Any, t: type) -> Any:
    if t is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if t is tuple and isinstance(value, list):
        return tuple(value)
    if t is list and isinstance(value, tuple):
        return list(value)
    if t is np.ndarray and isinstance(value, list | tuple):
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            return None
        return array
    return None


def describe(value: Any) -> str:
    """A short 'type value' phrase for error messages."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"
