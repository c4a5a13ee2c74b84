"""The mission executive: a mission YAML (platform, world, tasks) run as behaviour trees, with logs and a report.

The names load on first use, so that ``qdgrasp.skills.mission.stop`` can be imported (and its signal handling
installed) before the heavy imports behind the executive."""

from __future__ import annotations

import importlib

_NAMES = {
    "Executive": "executive",
    "MissionReport": "executive",
    "TaskResult": "executive",
    "Mission": "schema",
    "check_mission": "check",
    "load_mission": "schema",
}
__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_NAMES[name]}"), name)
