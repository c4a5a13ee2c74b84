"""Malformed platform files: each raises a ConfigError naming the file, the line and the field."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from qdgrasp.errors import ConfigError
from qdgrasp.platforms import load_platform

FR3 = Path(__file__).resolve().parents[1] / "platforms" / "fr3"

# (id, text in fr3/platform.yaml, replacement, expected field, expected words in the message)
CASES = [
    ("unknown_field", "name: fr3\n", "name: fr3\ncolour: red\n", "colour", "unknown field"),
    (
        "wrong_type",
        "  configurations:\n",
        "  default_acceleration: fast\n  configurations:\n",
        "arm.default_acceleration",
        "number",
    ),
    (
        "missing_urdf",
        "  urdf: fr3.urdf",
        "  urdf: no_such_robot.urdf",
        "robot.urdf",
        "not found",
    ),
    (
        "min_above_max",
        "panda_joint1: {lower: -2.7437, upper: 2.7437,",
        "panda_joint1: {lower: 1.0, upper: -1.0,",
        "arm.limits.panda_joint1",
        "below upper",
    ),
    ("unknown_ik_backend", "  backend: pinocchio", "  backend: trac_ik", "ik.backend", "pinocchio"),
    (
        "synergy_unknown_joint",
        "close: {preshape: {width: 0.08}, close: {width: 0.0}}",
        "close: {preshape: {width: 0.08}, close: {panda_finger_joint9: 0.0}}",
        "gripper",
        "panda_finger_joint9",
    ),
    (
        "missing_driver_class",
        "class: driver.py:FR3Driver",
        "class: driver.py:NoSuchDriver",
        "driver.class",
        "NoSuchDriver",
    ),
    ("missing_driver_file", "class: driver.py:FR3Driver", "class: nowhere.py:FR3Driver", "driver.class", "not found"),
    (
        "unknown_arm_joint",
        "joints: [panda_joint1, panda_joint2,",
        "joints: [panda_joint0, panda_joint2,",
        "arm.joints[0]",
        "panda_joint0",
    ),
    ("home_outside_limits", "home: [0.0, -0.785398,", "home: [3.0, -0.785398,", "arm.configurations.home[0]", "within"),
    ("unknown_tcp_link", "    link: panda_hand\n", "    link: panda_palm\n", "arm.tcp.link", "panda_palm"),
    (
        "yaml_syntax",
        "  base_links: [panda_link0]",
        "  base_links: [panda_link0",
        None,
        "flow sequence started at line 11",
    ),
    ("missing_required", "  kind: parallel\n", "", "gripper.kind", "missing"),
    (
        "non_unit_quaternion",
        "quat: [0.707107, -0.707107, 0.0, 0.0]",
        "quat: [1.0, 1.0, 0.0, 0.0]",
        "cameras.top.T_W_C",
        "unit norm",
    ),
    ("name_not_folder", "name: fr3\n", "name: fr4\n", "name", "folder name"),
    (
        "home_wrong_length",
        "home: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]",
        "home: [0.0, 1.0]",
        "arm.configurations.home",
        "found 2",
    ),
    (
        "synergy_outside_limits",
        "open:  {preshape: {width: 0.08}, close: {width: 0.08}}",
        "open:  {preshape: {width: 0.12}, close: {width: 0.08}}",
        "gripper.synergies.open.preshape",
        "within",
    ),
    ("unknown_transport_kind", "arm:  {kind: lcm,", "arm:  {kind: ros,", "driver.transports.arm", "lcm"),
]


@pytest.mark.skipif(not FR3.is_dir(), reason="the cases edit platforms/fr3/platform.yaml")
@pytest.mark.parametrize(("case", "old", "new", "field", "words"), CASES, ids=[c[0] for c in CASES])
def test_malformed_platform_file(tmp_path, case, old, new, field, words):
    folder = tmp_path / "fr3"
    shutil.copytree(FR3, folder, ignore=shutil.ignore_patterns("__pycache__"))
    path = folder / "platform.yaml"
    text = path.read_text()
    assert old in text, f"test case {case} is out of date with platforms/fr3/platform.yaml"
    changed = text.replace(old, new, 1)
    path.write_text(changed)
    start = changed.index(new) if new else changed.index("  joints: [panda_finger_joint1]")
    expected_line = changed[:start].count("\n") + 1 + (new[: len(new) - len(new.lstrip("\n"))].count("\n"))
    if new.startswith("name: fr3\n"):
        expected_line += 1  # the added line follows the unchanged 'name' line
    if case == "yaml_syntax":
        expected_line += 2  # the parser notices the unclosed '[' where the next key starts

    with pytest.raises(ConfigError) as info:
        load_platform(folder)
    err = info.value
    assert err.file == str(path)
    assert err.line is not None and abs(err.line - expected_line) <= 1, (err.line, expected_line, str(err))
    if field is not None:
        assert err.field is not None and err.field.startswith(field), str(err)
    assert words.lower() in str(err).lower(), str(err)
    assert f"{path}:{err.line}" in str(err)


def test_top_level_must_be_a_mapping(tmp_path):
    folder = tmp_path / "fr3"
    folder.mkdir()
    (folder / "platform.yaml").write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_platform(folder)
