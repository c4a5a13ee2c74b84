"""Find the requested object in a frame: resolve its name, segment the table top, rank the regions.

Detection backends are plugins (``Detector``): the default is geometric (``GeometricDetector``: table plane,
clusters, size and colour fit, no learned weights). A learned backend registers under the entry-point group
``qdgrasp.detectors`` and is built with a local ``weights`` path: qdgrasp never downloads weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Protocol

from qdgrasp.errors import NotFoundError, PerceptionError
from qdgrasp.objects import load_object
from qdgrasp.perception.names import resolve_name
from qdgrasp.perception.segment import (
    Segment,
    TablePlane,
    fit_table,
    gap,
    join,
    segment_regions,
    shape_extents,
    size_fit,
)
from qdgrasp.platforms.camera import Frame, world_image

MIN_FIT = 0.15  # below this size/colour fit a region is not the object
JOIN_GAP = 0.04  # m: regions this close may be parts of one object


@dataclass
class Detection:
    """Regions that may be the object, best first, with the table they stand on."""

    object: str
    candidates: list[tuple[Segment, float]]
    table: TablePlane

    @property
    def best(self) -> Segment:
        return self.candidates[0][0]


class Detector(Protocol):
    def detect(self, frame: Frame, name: str) -> Detection: ...


class GeometricDetector:
    """Table-plane removal, depth-aware clustering, ranking by fit to the catalogue model's size and colour."""

    def __init__(self, weights: Path | None = None, max_candidates: int = 3):
        self.max_candidates = max_candidates

    def detect(self, frame: Frame, name: str) -> Detection:
        obj = resolve_name(name)
        cloud = world_image(frame.check())  # checked and back-projected once, for the table and the regions
        table = fit_table(frame, cloud=cloud)
        segments, parts = segment_regions(frame, table, cloud=cloud)
        model = load_object(obj)
        scored = [(s, size_fit(s, model)) for s in segments]
        # parts of one object that depth discontinuities cut apart: a pair close in 3-D whose union fits better;
        # and objects touching another one: the parts of a merged region, and their pairs
        for group in parts:
            scored += [(s, size_fit(s, model)) for s in group]
        for group in [segments, *parts]:
            near = [(a, b) for i, a in enumerate(group) for b in group[i + 1 :] if gap(a, b) < JOIN_GAP]
            for a, b in near:
                joined = join(a, b, table)
                scored.append((joined, size_fit(joined, model)))
        ranked = sorted(scored, key=lambda sf: -sf[1])
        top = ranked[0][1] if ranked else 0.0
        good = [(s, f) for s, f in ranked if f >= max(MIN_FIT, 0.5 * top)][: self.max_candidates]
        if not good:
            seen = ", ".join(f"{s.height * 100:.0f} cm tall ({f:.2f})" for s, f in ranked[:5]) or "nothing"
            raise PerceptionError(
                f"'{obj}' is not in view: no region above the table fits its size "
                f"({shape_extents(model).round(3).tolist()} m); regions seen: {seen}"
            )
        return Detection(obj, good, table)


BUILTIN = {"geometric": GeometricDetector}


def detectors() -> dict[str, type]:
    """Every detection backend: the built-in ones and those registered under ``qdgrasp.detectors``."""
    found = dict(BUILTIN)
    for ep in entry_points(group="qdgrasp.detectors"):
        found.setdefault(ep.name, ep)
    return found


def load_detector(name: str = "geometric", weights: str | Path | None = None, **options) -> Detector:
    """Build backend ``name``; a learned one reads its weights from the local path ``weights`` (never a download)."""
    found = detectors()
    if name not in found:
        raise NotFoundError(f"unknown detector '{name}'; available: {', '.join(sorted(found))}")
    if weights is not None and not Path(weights).exists():
        raise PerceptionError(
            f"detector '{name}': no weights at {weights}; qdgrasp never downloads weights, put the file there first"
        )
    cls = found[name]
    cls = cls.load() if hasattr(cls, "load") else cls
    return cls(weights=Path(weights) if weights is not None else None, **options)
