"""Gripper synergies: named postures of the actuated gripper joints, expanded to mimic joints.

Like ManiSkill's named controller modes: the rest of the system asks for ``"close"`` or ``"thumb_index"``, never for
joint values, so a new hand only needs a new platform.yaml. What a synergy's targets mean is the gripper kind's
(``gripper.kind``, a name of ``registry.GRIPPER_KINDS``): a ``synergy`` hand lists joint values, a ``parallel``
gripper may give a ``width``; a plugin's kind may read its own keys.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms.config import Gripper as GripperConfig
from qdgrasp.platforms.config import Parallel
from qdgrasp.platforms.description import Mimic


class GripperKind:
    """What a gripper kind decides: its options' model and how a synergy's targets map to the actuated joints."""

    #: the pydantic model of ``gripper.options`` (None: the kind takes none)
    Options: ClassVar[type[BaseModel] | None] = None
    #: whether a platform of this kind must give options
    needs_options: ClassVar[bool] = False

    def __init__(self, options: BaseModel | None, actuated: list[str]):
        self.options = options
        self.actuated = actuated

    def keys(self) -> set[str]:
        """Target keys a synergy may use besides the actuated joints."""
        return set()

    def problem(self, targets: Mapping[str, float]) -> str | None:
        """Why ``targets`` (one phase of a synergy) cannot be meant, or None."""
        return None

    def targets(self, targets: Mapping[str, float]) -> dict[str, float]:
        """Actuated joint values of one synergy phase; unlisted joints stay at 0."""
        return {j: float(targets.get(j, 0.0)) for j in self.actuated}


class SynergyKind(GripperKind):
    """A multi-finger hand: each synergy names actuated joint values."""


class ParallelKind(GripperKind):
    """Two fingers: a synergy gives joint values, or ``width`` (m), every actuated joint at width x joint_per_width."""

    Options = Parallel
    needs_options = True

    def keys(self) -> set[str]:
        return {"width"}

    def problem(self, targets: Mapping[str, float]) -> str | None:
        return "expected 'width' alone or joint values, not both" if "width" in targets and len(targets) > 1 else None

    def targets(self, targets: Mapping[str, float]) -> dict[str, float]:
        if "width" in targets:
            return dict.fromkeys(self.actuated, targets["width"] * self.options.joint_per_width)
        return super().targets(targets)


class GripperModel:
    def __init__(self, cfg: GripperConfig, mimics: Mapping[str, Mimic]):
        from qdgrasp.platforms.registry import GRIPPER_KINDS

        self.cfg = cfg
        self.kind = cfg.kind
        self.actuated = list(cfg.joints)
        self.behaviour: GripperKind = GRIPPER_KINDS.get(cfg.kind)(cfg.kind_options, self.actuated)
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
        return self.behaviour.targets(getattr(self.cfg.synergies[synergy], phase))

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
