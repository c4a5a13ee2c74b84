"""Frame + object name -> ranked 6-DoF pose hypotheses in the world: the default perception pipeline."""

from __future__ import annotations

import time

from qdgrasp.perception.detect import Detection, Detector, GeometricDetector
from qdgrasp.perception.pose import PoseEstimate, PoseEstimator
from qdgrasp.perception.presence import check_presence, features, presence_score
from qdgrasp.platforms.camera import Frame

_estimators: dict[str, PoseEstimator] = {}


def estimator(name: str) -> PoseEstimator:
    """The (cached) estimator of catalogue object ``name``."""
    if name not in _estimators:
        _estimators[name] = PoseEstimator(name)
    return _estimators[name]


def estimate(
    frame: Frame, detection: Detection, confident: float = 0.6, fitting: float = 0.9, presence: bool = True
) -> PoseEstimate:
    """Pose hypotheses of a detected object; among its candidate regions (best size fit first), the one with the
    highest presence score (presence.py) wins. A convincing pose ends the search
    early: agreement ``confident`` with the depth and ``fitting`` of the region's points on the model's surface
    (agreement alone is not enough: a sphere agrees 0.7 with a cube's visible faces, and only two thirds of the cube's
    points lie on it). AbsentError when even the winner does not pass the calibrated presence threshold
    (``presence``: decide)."""
    est = estimator(detection.object)
    camera = frame.T_W_C[:3, 3]
    results = []
    for segment, fit in detection.candidates:
        r = est.estimate(frame, segment, detection.table)
        r.stats["size_fit"] = fit
        r.stats["features"] = features(r, est.geom.model, detection.table, camera)
        r.stats["presence"] = presence_score(r.stats["features"])
        results.append(r)
        if r.best.score >= confident and r.best.fitness >= fitting:
            break
    best = max(results, key=lambda r: r.stats["presence"])
    best.stats["considered"] = [(r.stats["features"], r.segment) for r in results]  # bench/presence.py reads them
    if presence:
        check_presence(detection.object, best.stats["features"])
    best.stats["candidates"] = len(results)
    best.stats["table"] = detection.table
    return best


def locate(frame: Frame, name: str, detector: Detector | None = None, **kw) -> PoseEstimate:
    """Detect ``name`` in ``frame`` and estimate its pose (``kw``: see ``estimate``)."""
    start = time.perf_counter()
    result = estimate(frame, (detector or GeometricDetector()).detect(frame, name), **kw)
    result.runtime = time.perf_counter() - start
    return result
