"""Is the named object in view at all? A calibrated decision on the best hypothesis, not a guess.

The presence score of a pose hypothesis on a region is its rendered-depth agreement (score.py) times the region's
size/colour fit (segment.py) to the power ``fit_exponent`` times the share of the region's points on the model's
surface (the ICP fitness) to the power ``fitness_exponent``: agreement alone does not separate (another object of a
similar shape agrees almost as well). The exponents and the threshold come from ``perception/presence.json``,
written by ``python bench/presence.py``: it builds scenes with the project's generator where the target is present
and where it is absent (another catalogue object asked for, the target removed, the camera turned away from it),
chooses the threshold on one set of seeds, and measures the false and lost detections on another.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from qdgrasp.errors import ConfigError, PerceptionError

CALIBRATION = Path(__file__).with_name("presence.json")


class AbsentError(PerceptionError):
    """The best hypothesis does not pass the presence threshold: the object is not in view."""


@lru_cache(maxsize=1)
def calibration(path: Path = CALIBRATION) -> dict:
    """The calibrated ``threshold`` and exponents (and the rates measured with them)."""
    try:
        data = json.loads(path.read_text())
        float(data["threshold"]), float(data["fit_exponent"]), float(data["fitness_exponent"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(
            f"{path}: expected JSON with numbers 'threshold', 'fit_exponent', 'fitness_exponent' ({exc})"
        ) from None
    return data


def presence_score(agreement: float, fit: float, fitness: float, exponents: tuple[float, float] | None = None) -> float:
    """agreement * fit ** a * fitness ** b, with (a, b) = ``exponents`` or the calibrated ones."""
    cal = calibration() if exponents is None else None
    a, b = (cal["fit_exponent"], cal["fitness_exponent"]) if exponents is None else exponents
    return float(agreement) * float(fit) ** float(a) * float(fitness) ** float(b)


def check_presence(name: str, agreement: float, fit: float, fitness: float) -> float:
    """The presence score; AbsentError if it is below the calibrated threshold."""
    cal = calibration()
    p = presence_score(agreement, fit, fitness)
    if p < cal["threshold"]:
        raise AbsentError(
            f"'{name}' is not in view: the best region's presence score {p:.2f} (agreement {agreement:.2f}, "
            f"size fit {fit:.2f}, fitness {fitness:.2f}) is below the threshold {cal['threshold']:.2f} "
            f"({CALIBRATION.name})"
        )
    return p
