"""Gripper synergies: named postures of the actuated gripper joints, expanded to mimic joints.

Like ManiSkill's named controller modes: the rest of the system asks for ``"close"`` or ``"thumb_index"``, never for
joint values, so a new hand only needs a new platform.yaml.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms.config import Gripper as GripperConfig
from qdgrasp.platforms.description import Mimic


class GripperModel:
    def __init__(self, cfg: GripperConfig, mimics: Mapping[str, Mimic]):
        self.cfg = cfg
        self.kind = cfg.kind
        self.actuated = list(cfg.joints)
        self.mimics = {j: m for j, m in mimics.items() if m.source in self.actuated}
        self.joints = self.actuated + list(self.mimics)

    @property
    def synergy_names(self) -> list[str]:
        return list(self.cfg.synergies)

    @property
    def default_synergy(self) -> str:
        return self.cfg.default_synergy or self.synergy_names[0]

    def actuated_targets(self, synergy: str, phase: str) -> dict[str, float]:
        """Actuated joint values of ``synergy`` at ``phase`` ('preshape' or 'close'); unlisted joints stay at 0."""
        if synergy not in self.cfg.synergies:
            raise NotFoundError(f"unknown synergy '{synergy}'; this gripper has {self.synergy_names}")
        if phase not in ("preshape", "close"):
            raise ValueError(f"phase must be 'preshape' or 'close', got {phase!r}")
        targets = getattr(self.cfg.synergies[synergy], phase)
        if "width" in targets:
            value = targets["width"] * self.cfg.parallel.joint_per_width
            return dict.fromkeys(self.actuated, value)
        return {j: float(targets.get(j, 0.0)) for j in self.actuated}

    def expand(self, actuated: Mapping[str, float]) -> dict[str, float]:
        """Add the mimic joints that follow the actuated ones (value = multiplier * source + offset)."""
        full = dict(actuated)
        for j, m in self.mimics.items():
            full[j] = m.multiplier * actuated[m.source] + m.offset
        return full

    def posture(self, synergy: str, closing: float = 0.0) -> dict[str, float]:
        """All gripper joints, interpolated from the pre-shape (``closing=0``) to the closing target (1)."""
        s = float(np.clip(closing, 0.0, 1.0))
        pre = self.actuated_targets(synergy, "preshape")
        end = self.actuated_targets(synergy, "close")
        return self.expand({j: (1 - s) * pre[j] + s * end[j] for j in self.actuated})
