"""Kinematics backends behind one interface (``Kinematics``): pinocchio (default), placo, pybullet, or a plugin's.

Backends are names of ``registry.IK_BACKENDS`` (a plugin adds one through the ``qdgrasp.ik_backends`` entry-point
group). pybullet is for simulation only: its IK is imprecise (millimetres) and ignores limits unless verified, so its
backend re-checks every answer with pybullet's own FK and the limits, and it is never the deployment default.
"""

from __future__ import annotations

from qdgrasp.platforms.kinematics.base import Kinematics
from qdgrasp.platforms.kinematics.solver import IKResult
from qdgrasp.platforms.registry import IK_BACKENDS, load_ref


def backends() -> list[str]:
    """Every registered IK backend."""
    return IK_BACKENDS.names()


def make_kinematics(platform, backend: str | None = None) -> Kinematics:
    """The kinematics of ``platform`` by ``backend`` (default: its ``ik.backend``); NotFoundError lists the names."""
    name = backend or platform.config.ik.backend
    cls = load_ref(IK_BACKENDS.get(name).kinematics)
    if not (isinstance(cls, type) and issubclass(cls, Kinematics)):
        raise TypeError(f"IK backend '{name}': {cls!r} is not a subclass of Kinematics")
    return cls(platform)


__all__ = ["IKResult", "Kinematics", "backends", "make_kinematics"]
