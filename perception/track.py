"""Frame-to-frame pose tracking with a loss detector and a constant-velocity filter on the pose.

Each frame: predict to the frame's stamp (constant velocity), gather the depth points around the predicted model,
refine by exact ICP, and score with the same rendered-depth agreement as detection. The track is *lost* after
``lost_after`` consecutive frames below ``low`` (or with the model mostly hidden), and only counts as regained above
``high`` (hysteresis), so a lost track asks the caller to re-detect instead of drifting silently.

The velocity (linear m/s, angular rad/s about the object's origin, in the world) is an alpha-beta filter over the
measured poses, on the frames' clock (``Frame.stamp``; frames without increasing stamps count one time unit each):
``predict(t)`` extrapolates the last measured pose to any time on that clock, e.g. to now (the latency since the
frame) or to when the hand closes. While the track is failing, predictions coast on the last velocity for at most
``COAST`` s, so an object occluded on a conveyor is searched for where it went. A tracker made with ``reacquire``
looks farther, on a frame the prediction does not fit, for an object pushed farther than ICP reaches in one frame
(the model re-centred on the depth points around it); such a jump restarts the velocity from rest. With the table
known, the velocity is that of an object resting on it: along the table and about its normal.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.icp import icp
from qdgrasp.perception.score import DepthAgreement
from qdgrasp.perception.segment import TablePlane
from qdgrasp.platforms.camera import Frame, pixels_to_world, project

TRACK_GATES = (0.02, 0.01, 0.006, 0.004, 0.004)
VELOCITY_GAIN = 0.5  # beta of the alpha-beta filter (alpha = 1: ICP's pose is kept as measured)
COAST = 1.0  # s (time units without stamps): how far past the last good frame a prediction extrapolates


@dataclass
class TrackState:
    T_W_O: np.ndarray
    score: float
    visible: float
    lost: bool
    frames_low: int
    runtime: float
    stamp: float = 0.0  # of the frame
    velocity: np.ndarray | None = None  # (6,): m/s then rad/s, world frame, after this frame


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
        reacquire: float = 0.0,
    ):
        """``reacquire`` (m): on a frame the prediction does not fit, look for the object this much farther around
        it (the object pushed further between two frames than ICP's first gate reaches); 0: never."""
        self.geom = model_geometry(name)
        self.T = np.array(T_W_O, float)
        self.v = np.zeros(6)  # linear m/s, angular rad/s (world frame, about the object origin)
        self.stamp: float | None = None  # of the last good frame
        self.table = table
        self.low, self.high, self.lost_after, self.max_points = low, high, lost_after, max_points
        self.reacquire = reacquire
        self.frames_low = 0
        self.lost = False
        self.rng = np.random.default_rng(0)
        self._lock = threading.Lock()

    def update(self, frame: Frame) -> TrackState:
        start = time.perf_counter()
        frame.check()
        dt = self._dt(frame.stamp)
        predicted = self._extrapolate(dt)
        T, score, visible = self._fit(frame, predicted)
        good, jumped = self._good(score, visible), False
        if not good and self.reacquire > 0:
            there = self._recentred(frame, predicted)
            if there is not None:
                T2, score2, visible2 = self._fit(frame, there)
                if self._good(score2, visible2):
                    T, score, visible, good, jumped = T2, score2, visible2, True, True
        with self._lock:  # predict() may run in another thread: it sees the state before or after, never between
            if good:
                if self.lost or self.stamp is None or jumped:
                    self.v = np.zeros(6)  # a regained track starts from rest; a jump is a push, not a velocity
                elif dt > 0:
                    self.v = self._on_table(self.v + VELOCITY_GAIN * _twist(predicted, T) / dt)
                self.T, self.stamp, self.frames_low, self.lost = T, float(frame.stamp), 0, False
            else:
                self.frames_low += 1
                self.lost = self.lost or self.frames_low >= self.lost_after
        return TrackState(
            self.T.copy(), score, visible, self.lost, self.frames_low, time.perf_counter() - start,
            float(frame.stamp), self.v.copy(),
        )  # fmt: skip

    def predict(self, t: float, now: float | None = None) -> np.ndarray:
        """The object's pose at time ``t`` on the frames' clock: the last measured pose moved on at the filtered
        velocity (not before it). ``COAST`` bounds the staleness, not the look-ahead: a track that had its last good
        frame more than ``COAST`` s before ``now`` (default ``t``) is extrapolated from that frame for ``COAST`` s
        plus ``t - now``, so a prediction of when the hand closes, seconds ahead, goes all the way there."""
        with self._lock:
            if now is None or self.stamp is None or t <= now:
                return self._extrapolate(self._dt(t))
            return self._extrapolate(min(self._dt(now), COAST) + (float(t) - float(now)), coast=False)

    def reset(self, T_W_O: np.ndarray) -> None:
        """Restart from a new pose (after re-detection)."""
        with self._lock:
            self.T, self.v, self.stamp = np.array(T_W_O, float), np.zeros(6), None
            self.frames_low, self.lost = 0, False

    # -- motion model --------------------------------------------------------------------------------------------
    def _on_table(self, v: np.ndarray) -> np.ndarray:
        """An object resting on the known table moves in its plane: the velocity along the normal and the turn about
        any other axis are ICP's noise, and extrapolated seconds ahead (to when the hand closes) they would tilt it."""
        if self.table is None:
            return v
        n = np.asarray(self.table.normal, float)
        return np.r_[v[:3] - (v[:3] @ n) * n, (v[3:] @ n) * n]

    def _dt(self, t: float) -> float:
        """Time from the last good frame to ``t``: one unit per frame when the frames carry no increasing stamps."""
        if self.stamp is None:
            return 0.0
        dt = float(t) - self.stamp
        return dt if dt > 0 else (1.0 + self.frames_low if t == 0.0 == self.stamp else 0.0)

    def _extrapolate(self, dt: float, coast: bool = True) -> np.ndarray:
        dt = min(dt, COAST) if coast and self.stamp != 0.0 else dt  # unit steps (no stamps): one-frame prediction
        T = self.T.copy()
        T[:3, :3] = Rotation.from_rotvec(self.v[3:] * dt).as_matrix() @ T[:3, :3]
        T[:3, 3] += self.v[:3] * dt
        return T

    # -- helpers -------------------------------------------------------------------------------------------------
    def _good(self, score: float, visible: float) -> bool:
        """A fit the track accepts: above ``low``, or ``high`` to regain a lost track, with the model mostly seen."""
        return score >= (self.high if self.lost else self.low) and visible >= 0.3

    def _fit(self, frame: Frame, start: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(pose, score, visible fraction): exact ICP of the depth points around the model at ``start``, scored by
        the rendered-depth agreement; ``start`` with a zero score where too few points are there."""
        g = self.geom
        roi, (u, v, pts) = self._pixels_near(frame, start)
        if len(pts) < 30:
            return start, 0.0, 0.0
        sub = self.rng.choice(len(pts), min(len(pts), self.max_points), replace=False)
        T = icp(g, pts[sub], start[None], frame.T_W_C[:3, 3], TRACK_GATES)[0][0]
        on_model = np.isfinite(g.tree.query((pts - T[:3, 3]) @ T[:3, :3], distance_upper_bound=0.01)[0])
        mask = np.zeros(frame.shape, bool)
        mask[v[on_model], u[on_model]] = True
        mask = _fill(mask, roi[5])
        sparse = g.sparse[:1500]
        s, vis = DepthAgreement(frame, roi[:4], roi[4], mask=mask)(T[None], g.points[sparse], g.normals[sparse])
        return T, float(s[0]), float(vis[0])

    def _recentred(self, frame: Frame, T: np.ndarray) -> np.ndarray | None:
        """``T`` moved (along the table, when known) so that the model's centre sits on the centroid of the depth
        points within ``reacquire`` m more around it: where a pushed object went; None if nothing is there."""
        _, (_, _, pts) = self._pixels_near(frame, T, extra=self.reacquire)
        if len(pts) < 30:
            return None
        centre = T[:3, :3] @ self.geom.model.mesh.bounding_sphere.primitive.center + T[:3, 3]
        shift = pts.mean(axis=0) - centre
        if self.table is not None:
            n = np.asarray(self.table.normal, float)
            shift -= (shift @ n) * n
        out = T.copy()
        out[:3, 3] += shift
        return out

    def _pixels_near(
        self, frame: Frame, T: np.ndarray, extra: float = 0.0
    ) -> tuple[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The image region around the model at T (x0, y0, x1, y1, cell, stride) and, on a pixel grid of that
        stride, the valid depth points within reach of the model (above the table); ``extra`` m farther out."""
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
        margin = (0.25 * g.diameter + extra) * f / zc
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
        near = np.linalg.norm(pts - centre, axis=1) < 0.5 * g.diameter + 0.03 + extra
        if self.table is not None:
            near &= self.table.height(pts) > 0.006
        return (x0, y0, x1, y1, cell, stride), (u[near], v[near], pts[near])


def _twist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(6,): the translation and the world-frame rotation vector taking pose A to pose B."""
    return np.concatenate([B[:3, 3] - A[:3, 3], Rotation.from_matrix(B[:3, :3] @ A[:3, :3].T).as_rotvec()])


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
