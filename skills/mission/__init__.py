"""The mission executive: a mission YAML (platform, world, tasks) run as behaviour trees, with logs and a report."""

from qdgrasp.skills.mission.check import check_mission
from qdgrasp.skills.mission.executive import Executive, MissionReport, TaskResult
from qdgrasp.skills.mission.schema import Mission, load_mission

__all__ = ["Executive", "Mission", "MissionReport", "TaskResult", "check_mission", "load_mission"]
