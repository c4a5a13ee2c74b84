"""Model-based 6-DoF pose estimation from one RGB-D frame and a segmented object region.

Hypotheses cover the rotations densely (a near-uniform SO(3) grid plus every box face resting on the table at fine
yaw steps); each is placed on the observed points, refined in bulk by point-to-plane ICP, and scored by rendered
depth/mask agreement. The best few are refined exactly and rescored; distinct poses (modulo the object's symmetry)
come back ranked, so the grasp skill can pick grasps valid under every plausible one (the failures of published CPU
baselines: a hidden mug handle, box faces, explain the visible depth equally well).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.geometry import ModelGeometry, model_geometry
from qdgrasp.perception.icp import COARSE_GATES, FINE_GATES, icp
from qdgrasp.perception.metrics import pose_distances
from qdgrasp.perception.parts import part_of, part_votes
from qdgrasp.perception.score import DepthAgreement
from qdgrasp.perception.segment import Segment, TablePlane
from qdgrasp.perception.threads import torch
from qdgrasp.platforms.camera import Frame
from qdgrasp.platforms.depth_noise import depth_sigma

SINK_TOLERANCE = 0.006  # m below the table plane before a hypothesis counts as sinking into it
PRUNE_AFTER = 4  # coarse ICP gates run on every hypothesis; then only the best-fitting share ``prune`` goes on
# an elongated object seen in part (its handle hidden or too thin to segment) is not centred on what is seen: its
# resting hypotheses are also placed slid along the long axis by these fractions of its length
ELONGATED, SLIDES = 2.2, (-1 / 6, 1 / 6)
# a pixel of a symmetry-breaking part (a handle) seen where a pose puts it, or seen through, weighs this many
# pixels of the body in the ranking: the part is what tells the body's equally good fits apart (parts.py)
PART_WEIGHT = 4.0
# the best FINE_TOP sides of a body of revolution are also tried turned by FINE_TURNS_DEG about its axis
FINE_TOP, FINE_TURNS_DEG = 3, (-10.0, -5.0, 5.0, 10.0)
PART_TIE = 0.05  # agreement within this of the best: an equally good fit of the body, whose side the part decides
PLACE_POINTS = 400  # model points that place each hypothesis on the observed ones
FITNESS_TOLERANCE = 0.0015  # m beyond the depth noise and the model's sample spacing: a point on the surface


@dataclass
class PoseHypothesis:
    T_W_O: np.ndarray
    score: float  # rendered-depth/mask agreement, [0, 1]
    fitness: float  # share of observed points on the model surface (within the depth noise)
    rmse: float  # of those points, m
    part: float = 0.0  # net pixels of a symmetry-breaking part that agree, per pixel of the region (parts.py)
    visible: float = 1.0  # share of the model's image cells not hidden by something in front (score.py)
    part_share: float | None = None  # of the part's pixels, the net share seen where the pose puts it (parts.py)

    @property
    def evidence(self) -> float:
        """What the hypotheses are ranked by: the agreement, and the part's evidence where the object has one."""
        return self.score + PART_WEIGHT * self.part


@dataclass
class PoseEstimate:
    """Ranked, pairwise distinct pose hypotheses of one object (best first)."""

    object: str
    hypotheses: list[PoseHypothesis]
    segment: Segment
    runtime: float
    stats: dict = field(default_factory=dict)

    @property
    def best(self) -> PoseHypothesis:
        return self.hypotheses[0]

    @property
    def poses(self) -> np.ndarray:
        return np.stack([h.T_W_O for h in self.hypotheses])

    @property
    def scores(self) -> np.ndarray:
        return np.array([h.score for h in self.hypotheses])

    @property
    def gap(self) -> float:
        """How far the best hypothesis is ahead of the next one (evidence): near 0, a tie the view cannot break
        (a hidden handle); the grasp skill then plans for each of them."""
        return self.hypotheses[0].evidence - self.hypotheses[1].evidence if len(self.hypotheses) > 1 else np.inf


def fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def _rz(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _align_z(d: np.ndarray) -> np.ndarray:
    """Rotations taking +z to each unit vector d (N,3)."""
    out = np.tile(np.eye(3), (len(d), 1, 1))
    for k, v in enumerate(d):
        axis = np.cross([0.0, 0.0, 1.0], v)
        s, c = np.linalg.norm(axis), v[2]
        if s < 1e-9:
            out[k] = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
            continue
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) / s
        out[k] = np.eye(3) + s * K + (1 - c) * K @ K
    return out


N_YAW = 24
N_RESTING = 6 * N_YAW  # the last hypotheses of rotation_hypotheses: resting on a face


def rotation_hypotheses(up: np.ndarray, n_directions: int = 48, n_spin: int = 12, n_yaw: int = N_YAW) -> np.ndarray:
    """R_W_O candidates (H,3,3): a near-uniform grid of SO(3), plus each object axis (±x, ±y, ±z) pointing along the
    table normal ``up`` at ``n_yaw`` headings (objects resting on a face are the common case), last."""
    spin = _rz(np.arange(n_spin) * 2 * np.pi / n_spin)
    grid = np.einsum("aij,bjk->abik", _align_z(fibonacci_sphere(n_directions)), spin).reshape(-1, 3, 3)
    faces = [np.eye(3)[:, i] * s for i in range(3) for s in (1.0, -1.0)]
    to_up = np.stack([_rotation_between(f, np.array([0.0, 0.0, 1.0])) for f in faces])
    yaw = _rz(np.arange(n_yaw) * 2 * np.pi / n_yaw)
    table = np.einsum("aij,bjk->abik", yaw, to_up).reshape(-1, 3, 3)
    tilt = _rotation_between(np.array([0.0, 0.0, 1.0]), up)
    return np.concatenate([grid, tilt @ table])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation taking unit vector a to unit vector b."""
    return _align_z(b[None])[0] @ _align_z(a[None])[0].T


class _Clock:
    """Lap times of the stages, for the benchmark's per-stage breakdown."""

    def __init__(self):
        self.laps: dict[str, float] = {}
        self._last = time.perf_counter()

    def __call__(self, stage: str) -> None:
        now = time.perf_counter()
        self.laps[stage] = now - self._last
        self._last = now


class PoseEstimator:
    """Estimates the pose of one catalogue object; build once per object and reuse across frames."""

    def __init__(self, name: str, keep: int = 8, refine: int = 12, seed: int = 0, prune: float = 0.5):
        self.geom: ModelGeometry = model_geometry(name)
        self.part = part_of(self.geom)
        self.keep, self.refine, self.seed, self.prune = keep, refine, seed, prune

    @property
    def name(self) -> str:
        return self.geom.model.name

    def estimate(self, frame: Frame, segment: Segment, table: TablePlane | None = None) -> PoseEstimate:
        start = time.perf_counter()
        g = self.geom
        pts = segment.points
        if len(pts) < 30:
            raise PerceptionError(f"{self.name}: only {len(pts)} depth points on the object: too few for a pose")
        rng = np.random.default_rng(self.seed)
        coarse = pts[rng.choice(len(pts), min(120, len(pts)), replace=False)]
        fine = pts[rng.choice(len(pts), min(500, len(pts)), replace=False)]
        camera = frame.T_W_C[:3, 3]
        up = table.normal if table is not None else np.array([0.0, 0.0, 1.0])
        clock = _Clock()
        R = rotation_hypotheses(up)
        keep = self._distinct_modulo_symmetry(R)
        T = self._place(R[keep], pts, camera)
        T = np.concatenate([T, self._slid(T[keep >= len(R) - N_RESTING])])
        rough, tight = COARSE_GATES[:PRUNE_AFTER], COARSE_GATES[PRUNE_AFTER:]
        T, fit, _ = icp(g, coarse, T, camera, rough, dtype=torch.float32, candidates=4)
        n_kept = max(4 * self.refine, int(np.ceil(self.prune * len(T))))
        T = T[np.argsort(-fit, kind="stable")[:n_kept]]  # the worst-fitting half rarely wins (docs/perception.md)
        T, _, _ = icp(g, coarse, T, camera, tight, dtype=torch.float32, candidates=4)
        clock("coarse_icp")
        sparse = g.sparse[:1500]
        s, _ = self._scorer(frame, segment, coarse_points=True)(T, g.points[sparse], g.normals[sparse])
        s *= self._support(T, table)
        order = self._distinct(T, s, self.refine)
        clock("coarse_score")
        T2, fit, rmse = icp(g, fine, T[order], camera, FINE_GATES, exact=True)
        clock("fine_icp")
        s2, vis = self._scorer(frame, segment, coarse_points=False)(T2, g.points, g.normals)
        s2 *= self._support(T2, table)
        part, share = np.zeros(len(T2)), None
        if self.part is not None:
            T2, s2, vis, fit, rmse, part, share = self._sides(frame, segment, table, T2, s2, vis, fit, rmse)
            part[s2 < s2.max() - PART_TIE] = 0.0  # the part ranks the body's equally good fits, not worse ones
        keep = self._distinct(T2, s2 + PART_WEIGHT * part, self.keep)
        clock("fine_score")
        fit[keep] = self._fitness(T2[keep], fine, camera)
        hyps = [
            PoseHypothesis(
                T2[i],
                float(s2[i]),
                float(fit[i]),
                float(rmse[i]),
                float(part[i]),
                float(vis[i]),
                None if share is None else float(share[i]),
            )
            for i in keep
        ]
        # the best pose scored against the whole region, its holes filled (Segment.solid; presence.py reads it): the
        # ranking stays on the segmented pixels, where a pose fitted to the rim alone cannot win by its inside
        whole, seen = self._scorer(frame, segment, coarse_points=False, whole=True)(T2[keep[:1]], g.points, g.normals)
        whole *= self._support(T2[keep[:1]], table)
        stats = {"hypotheses": len(R), "refined": len(order), "coarse_best": float(s.max()), "seconds": clock.laps}
        stats["whole"] = {"agreement": float(whole[0]), "visible": float(seen[0])}
        return PoseEstimate(self.name, hyps, segment, time.perf_counter() - start, stats)

    # -- steps ---------------------------------------------------------------------------------------------------
    def _place(self, R: np.ndarray, pts: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """Translate each rotation so the model's points the camera would see centre on the observed points.

        Seen means facing the camera and in front in its cell of a coarse grid across the view: a mug lying on its
        side, seen from above, shows the top of its wall, not the inside below it that faces the camera too (counted,
        that inside put the model 3 cm low, beyond what ICP recovers)."""
        g = self.geom
        centre = pts.mean(axis=0)
        view = (camera - centre) / np.linalg.norm(camera - centre)
        across = np.linalg.svd(view[None])[2][1:]  # two unit vectors across the view
        sp, sn = g.points[g.sparse[:PLACE_POINTS]], g.normals[g.sparse[:PLACE_POINTS]]
        axes = np.einsum("hji,aj->hai", R, np.vstack([view, across]))  # (H,3,3) the view's axes, object frame
        depth, u, v = np.einsum("ni,hai->ahn", sp, axes)  # (H,N) each: towards the camera, across
        cell = 2.0 * np.sqrt(g.model.mesh.area / len(sp))
        key = np.floor(u / cell) * 4096 + np.floor(v / cell)
        # the nearest point per (hypothesis, cell), then every point of its cell less than a cell behind it
        hyp = np.repeat(np.arange(len(R)), len(sp))
        order = np.lexsort((-depth.ravel(), key.ravel(), hyp))  # by hypothesis, cell, nearest first
        k, h = key.ravel()[order], hyp[order]
        first = np.r_[True, (k[1:] != k[:-1]) | (h[1:] != h[:-1])]
        front = np.empty(order.size)
        front[order] = depth.ravel()[order][np.maximum.accumulate(np.where(first, np.arange(order.size), 0))]
        seen = (depth > front.reshape(depth.shape) - cell) & ((sn @ axes[:, 0].T).T > 0.0)
        count = np.maximum(seen.sum(axis=1), 1)
        c_vis = (seen.astype(float) @ sp) / count[:, None]  # (H,3) object frame
        T = np.tile(np.eye(4), (len(R), 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = centre - np.einsum("hij,hj->hi", R, c_vis)
        return T

    def _distinct_modulo_symmetry(self, R: np.ndarray, tolerance_deg: float = 4.0) -> np.ndarray:
        """Indices of the rotations that differ modulo the object's symmetry group: for a body of revolution only
        the direction of its axis matters (the bowl's 720 hypotheses are 74), for a sphere nothing does, and a box's
        discrete group merges its equivalent rotations."""
        sym = self.geom.model.symmetry
        if len(sym.axes) > 1:  # two continuous axes generate every rotation
            return np.arange(1)
        group = np.asarray(sym.rotations, float)
        if len(sym.axes) == 0 and len(group) == 1:
            return np.arange(len(R))
        similar = np.full((len(R), len(R)), -np.inf)
        for g in group:
            if len(sym.axes) == 1:  # the cosine of the angle between the axes
                a = np.asarray(sym.axes[0], float)
                np.maximum(similar, (R @ (g @ a)) @ (R @ a).T, out=similar)
            else:  # the cosine of the rotation angle between R_i g and R_j
                np.maximum(similar, ((R @ g).reshape(-1, 9) @ R.reshape(-1, 9).T - 1) / 2, out=similar)
        near = similar > np.cos(np.radians(tolerance_deg))
        covered = np.zeros(len(R), bool)
        keep = []
        for i in range(len(R)):
            if not covered[i]:
                keep.append(i)
                covered |= near[i]
        return np.array(keep)

    def _sides(self, frame: Frame, segment: Segment, table: TablePlane | None, T, s, vis, fit, rmse) -> tuple:
        """Every refined pose turned through the body's symmetry (each side of the part), scored again, with the
        part's evidence per pixel of the region and per pixel of the part (parts.py). For a body of revolution, the
        best few are also turned a little either way: a handle seen from above is about as wide as the steps'
        miss (30 degrees apart, a few mm off, it was confirmed on 9 % of its pixels instead of 42 %)."""
        g, (part, idx) = self.geom, self.part
        turns = part.body_turns
        n = len(turns)
        T = (T[:, None] @ turns[None]).reshape(-1, 4, 4)
        s = np.concatenate([s[:, None], np.zeros((len(s), n - 1))], axis=1).ravel()
        vis, fit, rmse = np.repeat(vis, n), np.repeat(fit, n), np.repeat(rmse, n)
        turned = np.arange(len(T)) % n != 0
        scorer = self._scorer(frame, segment, coarse_points=False)
        s[turned], vis[turned] = scorer(T[turned], g.points, g.normals)
        s[turned] *= self._support(T[turned], table)
        net, cover = part_votes(frame, T, g.points[idx], g.normals[idx], table)
        if part.turns == 0:
            best = np.argsort(-(s + PART_WEIGHT * net / max(segment.pixels, 1)))[:FINE_TOP]
            fine = part.turned(np.radians(FINE_TURNS_DEG))
            T2 = (T[best, None] @ fine[None]).reshape(-1, 4, 4)
            s2, vis2 = scorer(T2, g.points, g.normals)
            net2, cover2 = part_votes(frame, T2, g.points[idx], g.normals[idx], table)
            src = np.r_[np.arange(len(T)), np.repeat(best, len(fine))]  # each fine turn's refined pose
            T, s = np.concatenate([T, T2]), np.concatenate([s, s2 * self._support(T2, table)])
            vis, net, cover = np.concatenate([vis, vis2]), np.concatenate([net, net2]), np.concatenate([cover, cover2])
            fit, rmse = fit[src], rmse[src]
        evidence, share = net / max(segment.pixels, 1), net / np.maximum(cover, 1)
        return T, s, vis, fit, rmse, evidence, share

    def _fitness(self, T: np.ndarray, pts: np.ndarray, camera: np.ndarray) -> np.ndarray:
        """Share of the observed points (M,3) within the depth noise of the model's surface at each pose (H,4,4):
        ICP's last gate (4 mm) rejects a third of the points of an object 1 m away, whatever the pose."""
        g = self.geom
        tolerance = FITNESS_TOLERANCE + 2 * depth_sigma(np.linalg.norm(pts - camera, axis=1)) + g.spacing / 2
        out = np.empty(len(T))
        for h, Th in enumerate(T):
            d, _ = g.tree.query((pts - Th[:3, 3]) @ Th[:3, :3], workers=1)
            out[h] = float(np.mean(d < tolerance))
        return out

    def _slid(self, T: np.ndarray) -> np.ndarray:
        """Copies of poses ``T`` moved along the model's long axis (none unless the model is elongated)."""
        e = np.asarray(self.geom.model.extents, float)
        length, second = np.sort(e)[::-1][:2]
        if length < ELONGATED * second:
            return T[:0]
        axis = np.eye(3)[int(np.argmax(e))]
        along = T[:, :3, :3] @ axis  # the long axis in the world, per pose
        T = T[np.abs(along[:, 2]) < 0.5]  # lying: standing on its end, it is seen whole
        out = [T.copy() for _ in SLIDES]
        for S, f in zip(out, SLIDES, strict=True):
            S[:, :3, 3] += (S[:, :3, :3] @ axis) * f * length
        return np.concatenate(out)

    def _scorer(self, frame: Frame, segment: Segment, coarse_points: bool, whole: bool = False) -> DepthAgreement:
        g = self.geom
        ys, xs = np.nonzero(segment.mask)
        T_C_W = frame.T_C_W
        z = float(np.median(segment.points @ T_C_W[2, :3] + T_C_W[2, 3]))
        f = float(frame.K[0, 0])
        margin = int(0.6 * g.diameter * f / z)
        roi = (xs.min() - margin, ys.min() - margin, xs.max() + 1 + margin, ys.max() + 1 + margin)
        spacing = g.spacing * (np.sqrt(len(g.points) / 1500) if coarse_points else 1.0)
        cell = int(np.ceil(1.6 * spacing * f / z))
        return DepthAgreement(frame, roi, cell, mask=segment.solid if whole else segment.mask)

    def _support(self, T: np.ndarray, table: TablePlane | None) -> np.ndarray:
        """1 for poses resting on or above the table, falling to 0 as they sink 2 cm into it."""
        if table is None:
            return np.ones(len(T))
        g = self.geom
        p = np.matmul(g.points[g.sparse[:400]], T[:, :3, :3].transpose(0, 2, 1)) + T[:, None, :3, 3]
        lowest = table.height(p.reshape(-1, 3)).reshape(len(T), -1).min(axis=1)
        return np.clip(1.0 + (lowest + SINK_TOLERANCE) / 0.02, 0.0, 1.0)

    def _distinct(self, T: np.ndarray, score: np.ndarray, n: int) -> list[int]:
        """Indices of up to ``n`` best-scoring poses, each at least 0.08 diameters from those kept before it."""
        kept: list[int] = []
        limit = 0.08 * self.geom.diameter
        for i in np.argsort(-score):
            if len(kept) == n:
                break
            if not kept or (pose_distances(self.geom, T[i], T[kept], points=64) > limit).all():
                kept.append(int(i))
        return kept
