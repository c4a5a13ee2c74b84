"""The ``qdgrasp platform`` commands, run the way a user runs them (a subprocess of the installed script)."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import PLATFORMS, needs_platform, shipped_repertoire

from qdgrasp.platforms import load_platform

QDGRASP = [sys.executable, "-m", "qdgrasp.skills.cli"]


def run(*args, env=None, check=True) -> subprocess.CompletedProcess:
    proc = subprocess.run([*QDGRASP, *args], capture_output=True, text=True, env=env, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr + proc.stdout
    return proc


def test_console_script_is_installed():
    assert shutil.which("qdgrasp") or (Path(sys.executable).parent / "qdgrasp").exists()


def test_list_shows_every_platform():
    out = run("platform", "list").stdout
    assert all(name in out for name in PLATFORMS) and "INVALID" not in out


def test_show_prints_limits_and_synergies(platform):
    out = run("platform", "show", platform.name).stdout
    last, lim = platform.arm_joints[-1], platform.limits
    assert last in out and f"[{lim.lower[-1]:+8.4f}, {lim.upper[-1]:+8.4f}]" in out
    assert all(f"synergy {s}:" in out for s in platform.gripper.synergy_names)
    channels = [getattr(t, "command_channel", None) for t in platform.config.driver.transports.values()]
    assert all(c in out for c in channels if c)


@needs_platform("fr3")
def test_show_prints_the_fr3_datasheet_limits():
    out = run("platform", "show", "fr3").stdout
    assert "panda_joint6" in out and "+0.5445" in out and "+4.5169" in out


def test_validate_with_report(platform):
    out = run("platform", "validate", platform.name, "--report", "--targets", "50").stdout
    assert f"{platform.name}: valid" in out and "IK on 50 random reachable targets" in out
    assert "collision at home (with table): collision-free" in out
    assert "1 valid, 0 invalid" in out


def test_unknown_platform_exits_nonzero_with_the_list():
    proc = run("platform", "show", "nonesuch", check=False)
    assert proc.returncode == 2
    assert "unknown platform 'nonesuch'" in proc.stderr and all(name in proc.stderr for name in PLATFORMS)


@pytest.mark.parametrize("source", ["template", *PLATFORMS])
def test_new_platform_validates_and_is_discovered(tmp_path, source):
    # the new folder goes to the first entry; the others keep every source discoverable
    env = {**os.environ, "QDGRASP_PLATFORM_PATH": os.pathsep.join((str(tmp_path), os.environ["QDGRASP_PLATFORM_PATH"]))}
    name = f"my_{source}"
    out = run("platform", "new", name, "--from", source, env=env).stdout
    assert f"created {tmp_path / name}" in out
    assert name in run("platform", "list", env=env).stdout
    assert f"{name}: valid" in run("platform", "validate", name, env=env).stdout
    p = load_platform(tmp_path / name)
    assert p.name == name
    kin = p.kinematics()
    assert kin.ik(kin.fk(p.home + 0.1)).success


def test_new_refuses_bad_or_taken_names(tmp_path):
    env = {**os.environ, "QDGRASP_PLATFORM_PATH": str(tmp_path)}
    for bad in (PLATFORMS[0], "Has-Caps", "template"):
        proc = run("platform", "new", bad, env=env, check=False)
        assert proc.returncode == 2, bad
        assert "error:" in proc.stderr
    proc = run("platform", "new", "x1", "--from", "nonesuch", env=env, check=False)
    assert proc.returncode == 2 and "unknown source platform" in proc.stderr
    assert not (tmp_path / "x1").exists()


def test_invalid_platform_fails_validation(tmp_path):
    env = {**os.environ, "QDGRASP_PLATFORM_PATH": str(tmp_path)}
    run("platform", "new", "broken", env=env)
    cfg = tmp_path / "broken" / "platform.yaml"
    cfg.write_text(cfg.read_text().replace("backend: pinocchio", "backend: magic"))
    proc = run("platform", "validate", env=env, check=False)
    assert proc.returncode == 1
    assert "broken: INVALID" in proc.stdout and "ik.backend" in proc.stdout
    assert "1 invalid" in proc.stdout and " valid, " in proc.stdout  # the others are still valid


def test_misspelled_key_shows_every_problem(tmp_path):
    """A typo in a key is two problems (the key unknown, the field missing): both are shown, with their lines."""
    env = {**os.environ, "QDGRASP_PLATFORM_PATH": str(tmp_path)}
    run("platform", "new", "typo", env=env)
    cfg = tmp_path / "typo" / "platform.yaml"
    text = cfg.read_text()
    assert "\ndriver:" in text
    cfg.write_text(text.replace("\ndriver:", "\ndrivr:"))
    line = text[: text.index("\ndriver:")].count("\n") + 2
    out = run("platform", "validate", "typo", env=env, check=False).stdout
    assert "field 'driver': required field is missing" in out
    assert f"platform.yaml:{line}: field 'drivr': unknown field" in out


def test_schema_export(tmp_path):
    out = tmp_path / "schema.json"
    run("platform", "schema", "--out", str(out))
    schema = json.loads(out.read_text())
    assert schema["additionalProperties"] is False
    assert {"robot", "arm", "gripper", "driver"} <= set(schema["required"])


HEAVY = ("torch", "pybullet", "ompl", "toppra", "matplotlib")
LIGHT_COMMANDS = {
    "help": ["--help"],
    "tree validate": ["tree", "validate", "pick_and_place", "--param", "object=mug", "--param", "place=[0.5,0.2]"],
    "tree render": ["tree", "render", "grasp", "--param", "object=mug", "--format", "dot"],
    "tree export-xml": ["tree", "export-xml", "grasp", "--param", "object=mug"],
}


@pytest.mark.parametrize("command", LIGHT_COMMANDS)
def test_light_commands_import_no_heavy_library(command):
    """`--help` and the tree commands stay fast: they check the behaviours' ports without importing what the
    behaviours compute with."""
    code = (
        "import json, sys\n"
        "from qdgrasp.skills.cli import main\n"
        "try:\n"
        f"    rc = main({LIGHT_COMMANDS[command]!r})\n"
        "except SystemExit as exc:\n"
        "    rc = exc.code\n"
        f"print(json.dumps([rc, sorted(m for m in {HEAVY!r} if m in sys.modules),"
        " 'qdgrasp.skills.grasp.behaviours' in sys.modules]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    rc, heavy, behaviours = json.loads(proc.stdout.splitlines()[-1])
    assert rc == 0, proc.stderr
    assert heavy == []
    assert behaviours == (command != "help")  # the tree's behaviours were looked up, their ports checked


def test_export_xml_gives_the_main_tree_its_parameters():
    xml = run("tree", "export-xml", "grasp", "--param", "object=mug", "--param", "attempts=7").stdout

    model = ET.fromstring(xml).find("TreeNodesModel/SubTree[@ID='grasp']")
    ports = {p.get("name"): p.get("default") for p in model}
    assert ports["object"] == "mug" and ports["attempts"] == "7"
    assert ports["looks"] == "3"  # the declared default where no --param was given


def test_replay_takes_a_run_folder_or_the_latest_run(tmp_path):
    """`qdgrasp replay runs` keeps working once there are several runs: the latest one, every task's log."""

    def tick_log(path: Path, value: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        record = {"tick": 1, "time": 0.0, "root": "SUCCESS", "nodes": [], "blackboard": {"/x": value}}
        path.write_text(json.dumps(record) + "\n")

    runs = tmp_path / "runs"
    tick_log(runs / "demo-20261216-100000-s0" / "task1_ticks.jsonl", 1)
    tick_log(runs / "demo-20261216-110000-s1" / "task1_ticks.jsonl", 2)
    tick_log(runs / "demo-20261216-110000-s1" / "task10_ticks.jsonl", 10)
    tick_log(runs / "demo-20261216-110000-s1" / "task2_ticks.jsonl", 3)
    old = runs / "demo-20261216-100000-s0"
    os.utime(old, (1e9, 1e9))  # the older run, whatever the file system's clock says
    out = run("replay", str(runs)).stdout
    assert "/x = 1\n" not in out
    assert out.index("/x = 2") < out.index("/x = 3") < out.index("/x = 10")  # task1, task2, task10
    assert "== " in out and "task2_ticks.jsonl" in out
    assert "/x = 1\n" in run("replay", str(old)).stdout
    proc = run("replay", str(tmp_path / "nowhere"), check=False)
    assert proc.returncode == 2 and "no such tick log or run folder" in proc.stderr


def test_ros2_node_without_rclpy_says_what_to_do():
    """`python -m qdgrasp.skills.ros2.node` outside a ROS 2 shell: one line saying what is missing, no traceback."""
    if importlib.util.find_spec("rclpy") is not None:
        pytest.skip("rclpy is installed here (a ROS 2 shell)")
    proc = subprocess.run(
        [sys.executable, "-m", "qdgrasp.skills.ros2.node"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("error: the ROS 2 adapter needs ROS 2 Jazzy's rclpy")


def test_nothing_overwrites_a_shipped_repertoire(tmp_path):
    """Outputs go to runs/ (or --out); a file a platform ships is replaced only with --force."""
    name, shipped = shipped_repertoire("mug")
    before = shipped.read_bytes()
    proc = run("train", "--platform", name, "--object", "mug", "--out", str(shipped), check=False)
    assert proc.returncode == 2 and f"ships with platform '{name}': pass --force" in proc.stderr
    proc = subprocess.run(
        [*QDGRASP, "repertoire", "plot", str(shipped)], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "runs" / "repertoires" / f"{name}_mug.png").stat().st_size > 0
    assert not shipped.with_suffix(".png").exists()
    assert shipped.read_bytes() == before


TYPOS = """\
platform: fr3
world:
  kind: sim
  camera: front45
  objects:
    - {name: mugg, pose: random}
    - {name: bowl, pose: random}
tasks:
  - tree: grasp
    params: {object: mugg}
"""


@needs_platform("fr3")  # its camera names
def test_mission_typos_are_found_at_once_before_the_simulation_opens(tmp_path):
    mission = tmp_path / "typos.yaml"
    mission.write_text(TYPOS)
    proc = run("run", str(mission), "--runs", str(tmp_path / "runs"), check=False)
    assert proc.returncode == 2
    err = proc.stderr
    assert f"{mission}:4: field 'world.camera': platform 'fr3' has no camera 'front45'; did you mean 'front_45'?" in err
    assert f"{mission}:6: field 'world.objects[0].name': unknown object 'mugg'; did you mean 'mug'?" in err
    assert f"{mission}:10: field 'tasks[0].params.object': 'mugg' is mug, which is not in the world" in err
    assert "opening the sim world" not in proc.stdout + err and "pybullet" not in proc.stdout + err


@needs_platform("fr3")
def test_the_executive_checks_names_too(tmp_path):
    """A Mission built in Python, not read from a file, is checked the same way before its world opens."""
    from qdgrasp.errors import ConfigError
    from qdgrasp.skills.mission import Executive, Mission

    mission = Mission.model_validate(
        {"platform": "fr3", "world": {"camera": "side"}, "tasks": [{"tree": "grasp", "params": {"object": "mug"}}]}
    )
    with pytest.raises(ConfigError, match=r"field 'world\.camera': platform 'fr3' has no camera 'side'"):
        Executive(mission, runs=tmp_path, progress=lambda *_: None).run()


@pytest.mark.parametrize("display", [None, ":97"])
def test_gui_without_a_display_fails_with_a_message(display):
    """No X server: a clear error and exit status 2, not pybullet ending the process (or a mission hanging)."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"} | ({"DISPLAY": display} if display else {})
    proc = run("sim-server", "--platform", PLATFORMS[0], "--gui", "--duration", "1", env=env, check=False)
    assert proc.returncode == 2
    assert "error: --gui" in proc.stderr and "leave out --gui" in proc.stderr


def test_replay_lines_stay_readable(tmp_path):
    """A blackboard value of thousands of characters (candidate lists) is cut on the timeline, with its size."""
    log = tmp_path / "task1_ticks.jsonl"
    big = [{"index": i, "verdict": "feasible", "q": [0.1] * 7} for i in range(200)]
    log.write_text(json.dumps({"tick": 1, "time": 0.0, "root": "RUNNING", "nodes": [], "blackboard": {"/c": big}}))
    out = run("replay", str(log)).stdout
    line = next(x for x in out.splitlines() if x.strip().startswith("/c ="))
    assert len(line) <= 200 and "(200 items, " in line
    assert json.loads(log.read_text())["blackboard"]["/c"] == big  # the log itself keeps everything


def test_the_report_table_shows_what_was_retried():
    """A task that needed a second grasp says so, even when it succeeded; the failure that ended one is not repeated."""
    from qdgrasp.skills.mission.executive import MissionReport, TaskResult

    ok = TaskResult("1:grasp", "grasp", "SUCCESS", "", "", 36.7, 900, held=True, failures=[{"code": "grasp_failed"}])
    failed = TaskResult("2:grasp", "grasp", "FAILURE", "no_plan", "", 3.0, 90, failures=[{"code": "no_plan"}] * 3)
    lines = MissionReport("m", "fr3", [ok, failed], "runs/m", 40.0).table().splitlines()
    assert lines[0].split() == ["task", "tree", "status", "reason", "retried", "time", "held", "(sim", "truth)"]
    assert lines[2].split() == ["1:grasp", "grasp", "SUCCESS", "-", "grasp_failed", "36.7", "s", "yes"]
    assert lines[3].split() == ["2:grasp", "grasp", "FAILURE", "no_plan", "no_plan", "x2", "3.0", "s", "-"]


def test_pick_and_place_reports_how_far_from_the_target_the_object_was_set_down():
    from qdgrasp.skills.mission.executive import MissionReport, TaskResult
    from qdgrasp.skills.mission.report import placement_error

    T = np.eye(4)
    T[:3, 3] = [0.53, 0.24, 0.0]
    final = {"mug": T.tolist()}
    error = placement_error({"object": "mug", "place": [0.5, 0.2]}, final)
    assert error == pytest.approx(0.05)
    assert placement_error({"object": "mug"}, final) is None  # a grasp task places nothing
    assert placement_error({"object": "mug", "place": [0.5, 0.2]}, {}) is None  # nothing to measure (a real robot)
    placed = TaskResult("1:pick_and_place", "pick_and_place", "SUCCESS", "", "", 50.0, 2000, placement_error=error)
    assert "5.0 cm from the target" in MissionReport("m", "fr3", [placed], "runs/m", 55.0).table()
