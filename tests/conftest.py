"""Test setup: every per-platform test runs over every discovered platform, including one freshly created by
``qdgrasp platform new`` from the template, so a new platform is tested the moment it exists."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

SCAFFOLDED = "scaffolded_from_template"
# pytest-xdist workers inherit the environment: the first process creates the folder, the workers reuse it
_inherited = os.environ.get("QDGRASP_TEST_SCAFFOLD_DIR")
_scaffold_root = Path(_inherited or tempfile.mkdtemp(prefix="qdgrasp-platforms-"))
if not _inherited:
    atexit.register(shutil.rmtree, _scaffold_root, ignore_errors=True)
    os.environ["QDGRASP_TEST_SCAFFOLD_DIR"] = str(_scaffold_root)
    os.environ["QDGRASP_PLATFORM_PATH"] = os.pathsep.join(
        p for p in (str(_scaffold_root), os.environ.get("QDGRASP_PLATFORM_PATH", "")) if p
    )

from qdgrasp.platforms import available, load_platform  # noqa: E402
from qdgrasp.platforms.scaffold import new_platform  # noqa: E402
from qdgrasp.sim.process import SimServerProcess, private_endpoints  # noqa: E402

if not _inherited:
    new_platform(SCAFFOLDED, "template", _scaffold_root)
PLATFORMS = available()


@pytest.fixture(params=PLATFORMS)
def platform(request):
    return load_platform(request.param)


def platform_where(need: str, where=None) -> str:
    """The first discovered platform with what a test needs (``where(platform)``), else the test is skipped: tests
    that need some robot with a camera, a repertoire or a parallel gripper name none in particular."""
    for name in PLATFORMS:
        if where is None or where(load_platform(name)):
            return name
    pytest.skip(f"no discovered platform {need}")


def shipped_repertoire(obj: str) -> tuple[str, Path]:
    """The first discovered platform that ships a repertoire of ``obj``, and the file (skip if none does)."""
    name = platform_where(f"ships a repertoire of {obj}", lambda p: (p.folder / "repertoires" / f"{obj}.npz").is_file())
    return name, load_platform(name).folder / "repertoires" / f"{obj}.npz"


def needs_platform(name: str):
    """For a test about one platform's own files or numbers (fr3's datasheet limits): skipped where it is absent."""
    return pytest.mark.skipif(name not in PLATFORMS, reason=f"platform '{name}' is not discovered")


@pytest.fixture
def endpoints(platform):
    """``platform`` on private endpoints (a random LCM port and CAN group, loopback only)."""
    return private_endpoints(platform)


@pytest.fixture
def server(endpoints):
    """A sim-server child speaking ``endpoints``' wire protocols, killed after the test."""
    srv = SimServerProcess(endpoints).start()
    yield srv
    srv.kill()


@pytest.fixture(scope="session")
def scaffold_root() -> Path:
    return _scaffold_root


# Tests whose simulated robot also renders its cameras (a sim-server with its camera process): on 2 cores two of them
# at once starve each other's robot side beyond the drivers' 150 ms status limit, so they share one xdist worker
# (pyproject's `--dist loadgroup`); every other test spreads over the workers as before.
LIVE_CAMERAS = ("test_robot_world.py", "test_camera_stream.py", "test_missions.py::test_the_mission_runs_through")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(key in item.nodeid for key in LIVE_CAMERAS):
            item.add_marker(pytest.mark.xdist_group("live_cameras"))
    # The long tests first (a stable sort: the order within each kind stays), so that on 2 workers none of them
    # starts last and leaves the other worker idle at the end: the suite's wall time is its longest worker's.
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
