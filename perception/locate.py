"""Frame + object name -> ranked 6-DoF pose hypotheses in the world: the default perception pipeline."""

from __future__ import annotations

import time

from qdgrasp.errors import PerceptionError
from qdgrasp.perception.camera import Frame
from qdgrasp.perception.detect import Detector, GeometricDetector
from qdgrasp.perception.pose import PoseEstimate, PoseEstimator

_estimators: dict[str, PoseEstimator] = {}


def estimator(name: str) -> PoseEstimator:
    """The (cached) estimator of catalogue object ``name``."""
    if name not in _estimators:
        _estimators[name] = PoseEstimator(name)
    return _estimators[name]


def locate(
    frame: Frame, name: str, detector: Detector | None = None, min_score: float = 0.25, confident: float = 0.6
) -> PoseEstimate:
    """Detect ``name`` in ``frame`` and estimate its pose; the candidate region whose best pose agrees most wins."""
    start = time.perf_counter()
    detection = (detector or GeometricDetector()).detect(frame, name)
    est = estimator(detection.object)
    results = []
    for segment, fit in detection.candidates:  # best size fit first; a convincing pose ends the search
        results.append((est.estimate(frame, segment, detection.table), fit))
        if results[-1][0].best.score >= confident:
            break
    best = max(results, key=lambda r: r[0].best.score * r[1])[0]  # depth agreement and size/colour fit together
    if best.best.score < min_score:
        raise PerceptionError(
            f"'{detection.object}': no pose explains the depth (best agreement {best.best.score:.2f} < {min_score})"
        )
    best.runtime = time.perf_counter() - start
    best.stats["candidates"] = len(results)
    best.stats["table"] = detection.table
    return best
