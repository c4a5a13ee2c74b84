"""Frame + object name -> ranked 6-DoF pose hypotheses in the world: the default perception pipeline."""

from __future__ import annotations

import time

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.camera import Frame
from qdgrasp.perception.detect import Detection, Detector, GeometricDetector
from qdgrasp.perception.pose import PoseEstimate, PoseEstimator

_estimators: dict[str, PoseEstimator] = {}


def estimator(name: str) -> PoseEstimator:
    """The (cached) estimator of catalogue object ``name``."""
    if name not in _estimators:
        _estimators[name] = PoseEstimator(name)
    return _estimators[name]


def estimate(frame: Frame, detection: Detection, min_score: float = 0.25, confident: float = 0.6) -> PoseEstimate:
    """Pose hypotheses of a detected object; among its candidate regions (best size fit first), the one whose best
    pose agrees most with the depth, weighted by its fit, wins. A convincing pose ends the search early."""
    est = estimator(detection.object)
    results = []
    for segment, fit in detection.candidates:
        results.append((est.estimate(frame, segment, detection.table), fit))
        if results[-1][0].best.score >= confident:
            break
    best = max(results, key=lambda r: r[0].best.score * r[1])[0]
    if best.best.score < min_score:
        raise PerceptionError(
            f"'{detection.object}': no pose explains the depth (best agreement {best.best.score:.2f} < {min_score})"
        )
    best.stats["candidates"] = len(results)
    best.stats["table"] = detection.table
    return best


def locate(frame: Frame, name: str, detector: Detector | None = None, **kw) -> PoseEstimate:
    """Detect ``name`` in ``frame`` and estimate its pose (``kw``: see ``estimate``)."""
    start = time.perf_counter()
    result = estimate(frame, (detector or GeometricDetector()).detect(frame, name), **kw)
    result.runtime = time.perf_counter() - start
    return result
