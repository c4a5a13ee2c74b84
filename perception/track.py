"""Frame-to-frame pose tracking with a loss detector.

Each frame: predict (constant velocity), gather the depth points around the predicted model, refine by exact ICP,
and score with the same rendered-depth agreement as detection. The track is *lost* after ``lost_after`` consecutive
frames below ``low`` (or with the model mostly hidden), and only counts as regained above ``high`` (hysteresis), so
a lost track asks the caller to re-detect instead of drifting silently.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.icp import icp
from qdgrasp.perception.score import DepthAgreement
from qdgrasp.perception.segment import TablePlane
from qdgrasp.platforms.camera import Frame, pixels_to_world, project

TRACK_GATES = (0.02, 0.01, 0.006, 0.004, 0.004)


@dataclass
class TrackState:
    T_W_O: np.ndarray
    score: float
    visible: float
    lost: bool
    frames_low: int
    runtime: float


class Tracker:
    """Follows one object from an initial pose; ``update(frame)`` once per frame."""

    def __init__(
        self,
        name: str,
        T_W_O: np.ndarray,
        table: TablePlane | None = None,
        low: float = 0.3,
        high: float = 0.45,
        lost_after: int = 3,
        max_points: int = 600,
    ):
        self.geom = model_geometry(name)
        self.T = np.array(T_W_O, float)
        self.velocity = np.eye(4)
        self.table = table
        self.low, self.high, self.lost_after, self.max_points = low, high, lost_after, max_points
        self.frames_low = 0
        self.lost = False
        self.rng = np.random.default_rng(0)

    def update(self, frame: Frame) -> TrackState:
        start = time.perf_counter()
        frame.check()
        g = self.geom
        predicted = self.velocity @ self.T if not self.lost else self.T
        roi, (u, v, pts) = self._pixels_near(frame, predicted)
        score, visible = 0.0, 0.0
        T = predicted
        if len(pts) >= 30:
            sub = self.rng.choice(len(pts), min(len(pts), self.max_points), replace=False)
            T = icp(g, pts[sub], predicted[None], frame.T_W_C[:3, 3], TRACK_GATES)[0][0]
            on_model = np.isfinite(g.tree.query((pts - T[:3, 3]) @ T[:3, :3], distance_upper_bound=0.01)[0])
            mask = np.zeros(frame.shape, bool)
            mask[v[on_model], u[on_model]] = True
            mask = _fill(mask, roi[5])
            sparse = g.sparse[:1500]
            s, vis = DepthAgreement(frame, roi[:4], roi[4], mask=mask)(T[None], g.points[sparse], g.normals[sparse])
            score, visible = float(s[0]), float(vis[0])
        good = score >= (self.high if self.lost else self.low) and visible >= 0.3
        if good:
            self.velocity = T @ np.linalg.inv(self.T) if not self.lost else np.eye(4)
            self.T, self.frames_low, self.lost = T, 0, False
        else:
            self.frames_low += 1
            self.velocity = np.eye(4)
            self.lost = self.lost or self.frames_low >= self.lost_after
        return TrackState(self.T.copy(), score, visible, self.lost, self.frames_low, time.perf_counter() - start)

    def reset(self, T_W_O: np.ndarray) -> None:
        """Restart from a new pose (after re-detection)."""
        self.T, self.velocity, self.frames_low, self.lost = np.array(T_W_O, float), np.eye(4), 0, False

    # -- helpers -------------------------------------------------------------------------------------------------
    def _pixels_near(self, frame: Frame, T: np.ndarray) -> tuple[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The image region around the model at T (x0, y0, x1, y1, cell, stride) and, on a pixel grid of that
        stride, the valid depth points within reach of the model (above the table)."""
        g = self.geom
        model = g.points[g.sparse[:400]] @ T[:3, :3].T + T[:3, 3]
        uv, z = project(model, frame.K, frame.T_W_C)
        if np.all(z <= 0):
            raise PerceptionError(f"{g.model.name}: the tracked pose is behind the camera")
        H, W = frame.shape
        zc = float(np.median(z[z > 0]))
        f = float(frame.K[0, 0])
        cell = max(1, int(np.ceil(1.6 * g.spacing * np.sqrt(len(g.points) / 1500) * f / zc)))
        stride = max(1, cell // 2)
        margin = 0.25 * g.diameter * f / zc
        x0, y0 = np.floor(uv.min(axis=0) - margin).astype(int)
        x1, y1 = np.ceil(uv.max(axis=0) + margin).astype(int)
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
        empty = (np.empty(0, int), np.empty(0, int), np.empty((0, 3)))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return (0, 0, 1, 1, 1, 1), empty
        vv, uu = np.mgrid[y0:y1:stride, x0:x1:stride]
        depth = frame.depth[vv, uu].astype(float)
        ok = np.isfinite(depth) & (depth > 0)
        u, v = uu[ok], vv[ok]
        pts = pixels_to_world(u, v, depth[ok], frame.K, frame.T_W_C)
        centre = T[:3, :3] @ g.model.mesh.bounding_sphere.primitive.center + T[:3, 3]
        near = np.linalg.norm(pts - centre, axis=1) < 0.5 * g.diameter + 0.03
        if self.table is not None:
            near &= self.table.height(pts) > 0.006
        return (x0, y0, x1, y1, cell, stride), (u[near], v[near], pts[near])


def _fill(mask: np.ndarray, stride: int) -> np.ndarray:
    """Spread the marks of a strided pixel grid over the stride x stride blocks they stand for."""
    if stride == 1:
        return mask
    out = mask.copy()
    ys, xs = np.nonzero(mask)
    for dy in range(stride):
        for dx in range(stride):
            out[np.minimum(ys + dy, mask.shape[0] - 1), np.minimum(xs + dx, mask.shape[1] - 1)] = True
    return out
