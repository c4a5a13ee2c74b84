"""Pose error metrics (BOP benchmark): ADD, ADD-S, and rotation/translation errors modulo the object's symmetry."""

from __future__ import annotations

import numpy as np

from qdgrasp.perception.geometry import ModelGeometry

SUCCESS_FRACTION = 0.1  # of the diameter


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Points (N,3) moved by each pose T (...,4,4): (...,N,3)."""
    return np.einsum("...ij,nj->...ni", T[..., :3, :3], p) + T[..., None, :3, 3]


def adds_many(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> np.ndarray:
    """ADD-S of one pose against each of poses (K,4,4), (K,) m."""
    p = geom.points[geom.sparse[:points]]
    moved = _apply(np.linalg.inv(T_true) @ T_est, p)  # (K,N,3) in each true pose's object frame
    return geom.tree.query(moved.reshape(-1, 3), workers=1)[0].reshape(len(T_true), -1).mean(axis=1)


def add_many(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> np.ndarray:
    """ADD of one pose against each of poses (K,4,4), (K,) m."""
    p = geom.points[geom.sparse[:points]]
    return np.linalg.norm(_apply(T_est, p)[None] - _apply(T_true, p), axis=-1).mean(axis=1)


def add(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> float:
    """Mean distance between the model points under the two poses (m)."""
    return float(add_many(geom, T_est, T_true[None], points)[0])


def adds(geom: ModelGeometry, T_est: np.ndarray, T_true: np.ndarray, points: int | None = None) -> float:
    """Mean distance from each model point under T_est to the closest model point under T_true (m)."""
    return float(adds_many(geom, T_est, T_true[None], points)[0])


def pose_distances(geom: ModelGeometry, T_a: np.ndarray, T_b: np.ndarray, points: int | None = None) -> np.ndarray:
    """The metric that decides success for this object, of pose ``T_a`` against each of ``T_b`` (K,4,4): ADD-S if it
    has symmetries, ADD otherwise (on the first ``points`` of the sparse model points: fewer is faster and
    coarser)."""
    return (adds_many if geom.symmetric else add_many)(geom, T_a, np.asarray(T_b, float).reshape(-1, 4, 4), points)


def pose_distance(geom: ModelGeometry, T_a: np.ndarray, T_b: np.ndarray, points: int | None = None) -> float:
    """``pose_distances`` for one pair."""
    return float(pose_distances(geom, T_a, T_b[None], points)[0])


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
