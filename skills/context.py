"""What every skill's behaviours act on: the platform, its driver, a camera, the collision scene, the detector.

The mission executive builds one ``SkillContext`` per mission (simulated or real robot) and hands it to every leaf;
it knows no skill. A skill keeps what it loads once per mission in ``cache`` (the grasp skill: its repertoires,
``qdgrasp.skills.grasp.repertoire.mission_repertoire``). Behaviours never read simulation ground truth: ``world`` is
there for the executive's reports and artefacts.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from qdgrasp.perception.detect import Detector, GeometricDetector
from qdgrasp.perception.self_filter import RobotSelfFilter
from qdgrasp.platforms import Platform
from qdgrasp.platforms.camera import Frame, FrameSource
from qdgrasp.platforms.driver import Driver


@dataclass
class SkillContext:
    platform: Platform
    driver: Driver
    camera: FrameSource
    table_height: float = 0.0
    detector: Detector = field(default_factory=GeometricDetector)
    world: Any = None  # the simulated World, when there is one (reports only)
    artefacts: Path | None = None  # where behaviours save frames and plots
    scale: float = 0.3  # fraction of the joint velocity/acceleration limits used by planned motions
    live_camera: bool = True  # False when the camera shows a copy of the scene that the robot's motion does not change
    lock: threading.Lock = field(default_factory=threading.Lock)  # one robot motion or camera read at a time
    cache: dict[str, Any] = field(default_factory=dict)  # a skill's per-mission data, keyed by the skill

    @cached_property
    def self_filter(self) -> RobotSelfFilter:
        return RobotSelfFilter(self.platform)

    def read_frame(self) -> Frame:
        """A camera frame for segmentation: the robot's own pixels marked (``Frame.robot``) from the joint state read
        with it, so no link is taken for an object; unmarked when the camera is not live (a recording shows the robot
        as it was). A driver that gives no state raises its DriverError: no frame is marked from a guess."""
        with self.lock:
            frame = self.camera.read()
            if not self.live_camera:
                return frame
            state = self.driver.read_state()
        return self.self_filter.apply(frame, state)

    def save(self, name: str) -> Path | None:
        """A path for an artefact, or None when the mission keeps none."""
        if self.artefacts is None:
            return None
        self.artefacts.mkdir(parents=True, exist_ok=True)
        return self.artefacts / name
