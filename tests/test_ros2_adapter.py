"""The ROS 2 adapter stays at the edge: importable without ROS, a clear error without rclpy, imported by nothing."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.ros2 import node

ROOT = Path(__file__).resolve().parents[1]


def test_requests_parse_path_and_seed():
    assert node.parse_request("missions/demo.yaml") == ("missions/demo.yaml", 0)
    assert node.parse_request("demo|seed=3") == ("demo", 3)
    with pytest.raises(QDGraspError, match="seed=N"):
        node.parse_request("demo|speed=3")
    with pytest.raises(QDGraspError, match="empty"):
        node.parse_request("  ")


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="ROS 2 is installed here")
def test_without_rclpy_the_node_names_what_is_missing(capsys):
    assert node.main() == 2
    assert "ROS 2 Jazzy" in capsys.readouterr().err


def test_nothing_else_imports_the_adapter():
    users = []
    for path in ROOT.rglob("*.py"):
        if ".venv" in path.parts or "ros2" in path.parts or path.name == Path(__file__).name:
            continue
        if re.search(r"(import|from)\s+(qdgrasp\.skills\.ros2|rclpy)", path.read_text(errors="ignore")):
            users.append(str(path.relative_to(ROOT)))
    assert users == []
