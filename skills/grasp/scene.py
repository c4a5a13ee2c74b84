"""The one collision scene the grasp skill checks and plans in: the robot, the table, the object to grasp.

Filtering, planning, the mission's search for reachable poses and the adaptation experiment all build it here, so a
trajectory is judged in the same world it is planned and executed in.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from qdgrasp.objects import load_object
from qdgrasp.platforms import Platform
from qdgrasp.platforms.collision import CollisionChecker

OBJECT = "object"  # the body name of the object to grasp: finger contact with it is allowed from the closing waypoint


def collision_scene(
    platform: Platform,
    table_height: float = 0.0,
    obj: str | None = None,
    T_W_O: np.ndarray | None = None,
    synergy: str | None = None,
    others: Mapping[str, tuple[str, np.ndarray]] | None = None,
) -> CollisionChecker:
    """A fresh checker with the table top at ``table_height``; catalogue object ``obj`` (body ``OBJECT``) at
    ``T_W_O`` when both are given; ``others``: more catalogue objects, body name -> (object, pose); ``synergy``: the
    hand pre-shaped (open) for it, as it approaches a grasp."""
    checker = platform.collision()
    checker.add_table(table_height)
    bodies = dict(others or {})
    if obj is not None and T_W_O is not None:
        bodies[OBJECT] = (obj, T_W_O)
    for body, (name, T) in bodies.items():
        model = load_object(name)
        checker.add_mesh(body, model.mesh.vertices, model.mesh.faces, np.asarray(T, dtype=float))
    if synergy is not None:
        checker.set_gripper(platform.gripper.posture(synergy, 0.0))
    return checker


def mission_scene(ctx, obj: str | None = None, T_W_O=None, synergy: str | None = None) -> CollisionChecker:
    """``collision_scene`` for a mission's context (its platform and table): the scene every grasp behaviour uses,
    with the hand pre-shaped for ``synergy`` when given (a grasp's approach is planned with the hand open)."""
    return collision_scene(ctx.platform, ctx.table_height, obj, T_W_O, synergy)
