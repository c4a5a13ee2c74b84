"""The robot driver interface every platform's ``driver.py`` class implements.

Safety checks belong here, in the base class, so that no platform can forget them (LeRobot's lesson).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from qdgrasp.platforms.platform import Platform


@dataclass
class RobotState:
    """What a driver measures: arm joint positions and velocities, gripper joints, and health."""

    q: np.ndarray
    dq: np.ndarray
    gripper: dict[str, float] = field(default_factory=dict)
    stamp: float = 0.0
    healthy: bool = True
    message: str = ""


class Driver(abc.ABC):
    """Connects to one robot (arm + gripper) described by a ``Platform``."""

    def __init__(self, platform: Platform):
        self.platform = platform

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the transports and wait for the first state."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the robot and release the transports."""

    @abc.abstractmethod
    def read_state(self) -> RobotState:
        """The latest measured state."""

    def __enter__(self) -> Driver:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
