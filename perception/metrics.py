"""Pose error metrics (BOP benchmark): ADD, ADD-S, and rotation/translation errors modulo the object's symmetry."""

from __future__ import annotations

import numpy as np

from qdgrasp.perception.geometry import ModelGeometry

SUCCESS_FRACTION = 0.1  # of the diameter


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def add(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> float:
    """Mean distance between the model points under the two poses (m)."""
    p = geom.points[geom.sparse[:points]]
    return float(np.linalg.norm(_apply(T_est, p) - _apply(T_true, p), axis=1).mean())


def adds(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> float:
    """Mean distance from each model point under T_est to the closest model point under T_true (m)."""
    p = geom.points[geom.sparse[:points]]
    rel = np.linalg.inv(T_true) @ T_est
    return float(geom.tree.query(_apply(rel, p))[0].mean())


def pose_distance(geom: ModelGeometry, T_a: np.ndarray, T_b: np.ndarray, points: int | None = None) -> float:
    """The metric that decides success for this object: ADD-S if it has symmetries, ADD otherwise (on the first
    ``points`` of the sparse model points: fewer is faster and coarser)."""
    return adds(geom, T_a, T_b, points) if geom.symmetric else add(geom, T_a, T_b, points)


def pose_errors(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray) -> dict:
    """ADD, ADD-S, the success metric and verdict, and rotation (deg) / translation (m) errors modulo symmetry."""
    candidates = T_true @ geom.symmetries
    rel = np.einsum("ji,njk->nik", T_est[:3, :3], candidates[:, :3, :3])
    angles = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    k = int(np.argmin(angles))
    metric = pose_distance(geom, T_est, T_true)
    return {
        "add": add(geom, T_est, T_true),
        "adds": adds(geom, T_est, T_true),
        "metric": "adds" if geom.symmetric else "add",
        "error": metric,
        "success": metric < SUCCESS_FRACTION * geom.diameter,
        "rotation_deg": float(angles[k]),
        "translation_m": float(np.linalg.norm(T_est[:3, 3] - candidates[k][:3, 3])),
    }
