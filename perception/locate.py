"""Frame + object name -> ranked 6-DoF pose hypotheses in the world: the default perception pipeline."""

from __future__ import annotations

import time

from qdgrasp.perception.detect import Detection, Detector, GeometricDetector
from qdgrasp.perception.pose import PoseEstimate, PoseEstimator
from qdgrasp.perception.presence import check_presence, presence_score
from qdgrasp.platforms.camera import Frame

_estimators: dict[str, PoseEstimator] = {}


def estimator(name: str) -> PoseEstimator:
    """The (cached) estimator of catalogue object ``name``."""
    if name not in _estimators:
        _estimators[name] = PoseEstimator(name)
    return _estimators[name]


def estimate(frame: Frame, detection: Detection, confident: float = 0.6, presence: bool = True) -> PoseEstimate:
    """Pose hypotheses of a detected object; among its candidate regions (best size fit first), the one with the
    highest presence score (pose agreement weighted by the region's fit) wins. A convincing pose ends the search
    early. AbsentError when even that one does not pass the calibrated presence threshold (``presence``: decide)."""
    est = estimator(detection.object)
    results = []
    for segment, fit in detection.candidates:
        results.append((est.estimate(frame, segment, detection.table), fit))
        if results[-1][0].best.score >= confident:
            break
    best, fit = max(results, key=lambda r: presence_score(r[0].best.score, r[1], r[0].best.fitness))
    best.stats["presence"] = presence_score(best.best.score, fit, best.best.fitness)
    best.stats["size_fit"] = fit
    if presence:
        check_presence(detection.object, best.best.score, fit, best.best.fitness)
    best.stats["candidates"] = len(results)
    best.stats["table"] = detection.table
    return best


def locate(frame: Frame, name: str, detector: Detector | None = None, **kw) -> PoseEstimate:
    """Detect ``name`` in ``frame`` and estimate its pose (``kw``: see ``estimate``)."""
    start = time.perf_counter()
    result = estimate(frame, (detector or GeometricDetector()).detect(frame, name), **kw)
    result.runtime = time.perf_counter() - start
    return result
