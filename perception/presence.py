"""Is the named object in view at all? A calibrated decision on the best hypothesis, not a guess.

No single number separates "the object" from "another object of a similar shape": the mug's best pose on a soup can
agrees with the depth about as well as a mug partly hidden by a box. The decision is a small logistic model over
several features of the best hypothesis and its region (``features``): its rendered-depth agreement (score.py), the
share of the region's points on the model's surface, the share of the model's image not hidden by something, the
region's size fit and colour distance to the model (segment.py; raw and in chromaticity, which shading
changes less), its size in pixels, the view's elevation and, for an object whose symmetry a part breaks (parts.py),
how much of the part is seen where the pose puts it: a red can fits a mug's body as well as a mug does, but shows no
handle on any side (a mug whose handle is hidden behind its body is rarer, and has only its body to show). The
weights and the threshold come from ``perception/presence.json``, written by ``python bench/presence.py``: it builds
scenes where the target is present and where it is absent (another catalogue object asked for, the target removed,
the camera turned away from it), fits the model on the scenes of one seed and measures the false and lost detections
on the scenes of others and of the second generator.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from qdgrasp.errors import ConfigError, PerceptionError
from qdgrasp.objects import ObjectModel
from qdgrasp.perception.segment import TablePlane, size_fit

CALIBRATION = Path(__file__).with_name("presence.json")
FLOOR = 1e-3  # logs of shares and fits are taken of at least this
# chromaticity distance a region may be off the catalogue colour for free: light, white balance, print wear and
# another renderer's shading move it by up to this much; only a region of another hue counts against the object
CHROMA_TOLERANCE = 0.08


def chroma_distance(seen, own) -> float:
    """Distance between two RGB colours' chromaticities (each divided by its sum): the hue, free of shading."""
    seen, own = np.asarray(seen, float), np.asarray(own, float)
    return float(np.linalg.norm(seen / max(seen.sum(), 1e-6) - own / max(own.sum(), 1e-6)))


class AbsentError(PerceptionError):
    """The best hypothesis does not pass the presence threshold: the object is not in view."""


def features(estimate, model: ObjectModel, table: TablePlane, camera: np.ndarray) -> dict:
    """What the presence model reads, of the best hypothesis of a ``PoseEstimate`` on its region: its agreement
    with the whole region, holes included (pose.py)."""
    hypothesis, segment, whole = estimate.best, estimate.segment, estimate.stats["whole"]
    centre = segment.centroid
    view = (camera - centre) / max(float(np.linalg.norm(camera - centre)), 1e-9)
    seen, own = np.asarray(segment.colour, float), np.asarray(model.rgba[:3], float)
    colour = float(np.linalg.norm(seen - own))
    chroma = chroma_distance(seen, own)
    return {
        "agreement": whole["agreement"],
        "fitness": float(hypothesis.fitness),
        "visible": whole["visible"],
        "shape_fit": size_fit(segment, model, use_colour=False),
        "colour": colour if np.isfinite(colour) else 0.0,
        "chroma": chroma if np.isfinite(chroma) else 0.0,
        "pixels": float(segment.pixels),
        "elevation": float(np.degrees(np.arcsin(np.clip(view @ table.normal, -1.0, 1.0)))),
        "part_share": hypothesis.part_share,  # None: the object declares no part
    }


def vector(f: dict) -> dict:
    """The model's inputs from ``features``: logs of the shares and fits (their products matter, not sums), the
    chromaticity distance beyond ``CHROMA_TOLERANCE``, the share of a declared part not confirmed (0 without one)."""
    log = lambda k: float(np.log(max(f[k], FLOOR)))  # noqa: E731
    return {
        "log_agreement": log("agreement"),
        "log_fitness": log("fitness"),
        "log_visible": log("visible"),
        "log_shape_fit": log("shape_fit"),
        "colour": f["colour"],
        "chroma": max(0.0, f["chroma"] - CHROMA_TOLERANCE),
        "log10_pixels": float(np.log10(max(f["pixels"], 1.0))),
        "sin_elevation": float(np.sin(np.radians(f["elevation"]))),
        "part_missing": 0.0 if f.get("part_share") is None else 1.0 - float(np.clip(f["part_share"], 0.0, 1.0)),
    }


@lru_cache(maxsize=1)
def calibration(path: Path = CALIBRATION) -> dict:
    """The calibrated ``weights`` (per input of ``vector``), ``bias`` and ``threshold`` (and the rates measured)."""
    try:
        data = json.loads(path.read_text())
        float(data["threshold"]), float(data["bias"])
        unknown = set(data["weights"]) - set(vector(dict.fromkeys(FEATURES, 1.0)))
        if unknown:
            raise ValueError(f"unknown inputs {sorted(unknown)}")
        {k: float(v) for k, v in data["weights"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(
            f"{path}: expected JSON with 'weights' (input: number), 'bias', 'threshold' ({exc})"
        ) from None
    return data


FEATURES = ("agreement", "fitness", "visible", "shape_fit", "colour", "chroma", "pixels", "elevation", "part_share")


def presence_score(f: dict, model: dict | None = None) -> float:
    """The probability, by the logistic model (``model`` or the calibrated one), that ``features`` ``f`` are those of
    the object itself."""
    cal = model or calibration()
    x = vector(f)
    z = float(cal["bias"]) + sum(float(w) * x[k] for k, w in cal["weights"].items())
    return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))


def check_presence(name: str, f: dict) -> float:
    """The presence score; AbsentError if it is below the calibrated threshold."""
    cal = calibration()
    p = presence_score(f)
    if p < cal["threshold"]:
        shown = ", ".join(f"{k} {v:.2f}" for k, v in f.items() if k != "pixels" and v is not None)
        raise AbsentError(
            f"'{name}' is not in view: the best region's presence score {p:.2f} ({shown}, {f['pixels']:.0f} pixels) "
            f"is below the threshold {cal['threshold']:.2f} ({CALIBRATION.name})"
        )
    return p
