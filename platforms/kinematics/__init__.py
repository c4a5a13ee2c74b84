"""Kinematics backends behind one interface (``Kinematics``): pinocchio (default), placo, pybullet.

pybullet is for simulation only: its IK is imprecise (millimetres) and ignores limits unless verified, so its
backend re-checks every answer with pybullet's own FK and the limits, and it is never the deployment default.
"""

from __future__ import annotations

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms.kinematics.base import Kinematics
from qdgrasp.platforms.kinematics.solver import IKResult

BACKENDS = ("pinocchio", "placo", "pybullet")


def make_kinematics(platform, backend: str | None = None) -> Kinematics:
    backend = backend or platform.config.ik.backend
    if backend == "pinocchio":
        from qdgrasp.platforms.kinematics.pinocchio_backend import PinocchioKinematics as cls
    elif backend == "placo":
        from qdgrasp.platforms.kinematics.placo_backend import PlacoKinematics as cls
    elif backend == "pybullet":
        from qdgrasp.platforms.kinematics.pybullet_backend import PybulletKinematics as cls
    else:
        raise NotFoundError(f"unknown IK backend '{backend}'; available: {', '.join(BACKENDS)}")
    return cls(platform)


__all__ = ["BACKENDS", "IKResult", "Kinematics", "make_kinematics"]
