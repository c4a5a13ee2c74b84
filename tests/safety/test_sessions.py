"""Issue 12, item 4 (sessions never leak) and item 9 (refusals: run directories, `qdgrasp run` arguments, one
failure code for a stale driver). Real processes: `qdgrasp run` and `qdgrasp sim-server` as children of the test,
the FR3's real LCM driver, loopback-only private endpoints; every wait is bounded.

Leaked processes are found by an environment tag that every process started by a test inherits (a /proc scan):
that finds a sim-server even after its parent died and init adopted it."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_repertoire

from qdgrasp.errors import ConfigError, QDGraspError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.skills.cli import main
from qdgrasp.skills.mission import Executive, Mission
from qdgrasp.skills.mission.stop import StopRequest

POSE = [0.55, 0.0, 0.0]  # a fixed mug pose in reach (no search for a random one: faster setup)
WAIT = 180.0  # s: the longest any test waits for a mission process to reach a moment or to end (a loaded machine)


def _tagged(tag: str) -> list[int]:
    """Pids of the live processes whose environment carries QDGRASP_TEST_TAG=tag (zombies have none)."""
    found, needle = [], f"QDGRASP_TEST_TAG={tag}".encode()
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            with contextlib.suppress(OSError):
                if needle in (d / "environ").read_bytes().split(b"\0"):
                    found.append(int(d.name))
    return found


def _sim_servers(tag: str) -> list[int]:
    out = []
    for pid in _tagged(tag):
        with contextlib.suppress(OSError):
            if b"qdgrasp.sim.process" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"):
                out.append(pid)
    return out


def _gone(tag: str, timeout: float = 20.0) -> list[int]:
    """Wait (bounded) for every tagged process to end; returns the ones still alive."""
    deadline = time.monotonic() + timeout
    while (alive := _tagged(tag)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return alive


def _kill_all(tag: str) -> None:
    for pid in _tagged(tag):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


@pytest.fixture
def tag():
    value = uuid.uuid4().hex
    yield value
    _kill_all(value)


def _env(tag: str) -> dict:
    return {**os.environ, "QDGRASP_TEST_TAG": tag}


def _platform() -> str:
    """The platform of these sessions: the first that ships a mug repertoire (POSE is reachable for it)."""
    return shipped_repertoire("mug")[0]


def _mission_dict(kind: str = "sim-server", tree: str = "grasp", params=None, **world) -> dict:
    return {
        "platform": _platform(),
        "world": {"kind": kind, "objects": [{"name": "mug", "pose": POSE}], **world},
        "tasks": [{"tree": tree, "params": {"object": "mug"} if params is None else params, "timeout": 150}],
    }


# -- item 4: every exit closes the session -----------------------------------------------------------------------
def test_the_sim_server_child_dies_with_its_parent(tag, tmp_path):
    """Reproduction: SIGKILL of the process that started a sim-server left the server running, adopted by init."""
    script = (
        "import time\n"
        "from qdgrasp.platforms import load_platform\n"
        "from qdgrasp.sim.process import SimServerProcess, private_endpoints\n"
        f"s = SimServerProcess(private_endpoints(load_platform({_platform()!r}))).start()\n"
        "print(s.pid, flush=True)\n"
        "time.sleep(300)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=_env(tag))
    try:
        line = parent.stdout.readline()  # bounded by the server's own start timeout (60 s)
        server = int(line)
        assert _sim_servers(tag) == [server]
        parent.kill()
        parent.wait(10)
        assert _gone(tag) == [], "the sim-server outlived its parent"
    finally:
        parent.kill()
        parent.wait(10)


def test_an_unknown_camera_fails_before_anything_starts_and_the_report_says_why(tag, tmp_path, monkeypatch):
    """Reproduction: an unknown camera raised after the sim-server and the driver were up, and both stayed."""
    monkeypatch.setenv("QDGRASP_TEST_TAG", tag)  # the sim-server, if one were started, would carry the tag
    mission = Mission.model_validate(_mission_dict(camera="no_such_camera"))
    ex = Executive(mission, "camera", runs=tmp_path, progress=lambda *_: None)
    with pytest.raises(QDGraspError, match=r"no_such_camera.*front_45"):
        ex.run()
    assert _gone(tag, timeout=5.0) == []
    report = json.loads((ex.run_dir / "report.json").read_text())
    assert report["ok"] is False and "no_such_camera" in report["stopped"]


def test_world_robot_without_a_camera_source_leaves_no_driver_streaming(tmp_path):
    """Reproduction: with `world: robot` the FR3 driver connected, then the camera check failed, and the driver kept
    streaming hold commands at 250 Hz (which defeats the robot's own watchdog). A robot world without a camera source
    is now refused before anything connects."""
    endpoints = private_endpoints(load_platform(_platform()))
    url = endpoints.config.driver.transports["arm"].url
    server = SimServerProcess(endpoints).start()
    try:
        mission = Mission.model_validate(_mission_dict(kind="robot", lcm_url=url))
        with pytest.raises(QDGraspError, match=r"world\.camera_source"):
            Executive(mission, "robot", runs=tmp_path, progress=lambda *_: None).run()
        channel = endpoints.config.driver.transports["arm"].command_channel
        bus = LcmBus(url)
        heard = []
        bus.lc.subscribe(channel, lambda _c, data: heard.append(data))
        bus.start()
        time.sleep(1.0)
        bus.close()
        assert heard == [], f"{len(heard)} commands on {channel} after the session failed"
    finally:
        server.stop()


def test_a_mission_lcm_url_is_where_the_sim_server_runs_too(tag, tmp_path, monkeypatch):
    """Reproduction: `world.lcm_url` with `sim-server` started the simulator on the platform's production URL while
    the driver used the mission's: the driver never heard it."""
    monkeypatch.setenv("QDGRASP_TEST_TAG", tag)
    url = private_endpoints(load_platform(_platform())).config.driver.transports["arm"].url
    stop = StopRequest()
    mission = Mission.model_validate(_mission_dict(lcm_url=url))
    ex = Executive(mission, "url", runs=tmp_path, progress=lambda *_: None, stop=stop)
    seen = {}

    def stop_once_connected():  # the session is up once the driver is connected: record, then stop the mission
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline and ex.stop.is_set() is False:
            s = ex.session
            if s is not None and s.context is not None:
                seen["server"] = [t.url for t in s.server.platform.config.driver.transports.values()]
                seen["driver"] = [t.url for t in s.context.platform.config.driver.transports.values()]
                seen["q"] = s.context.driver.read_state().q
                ex.halt()
                return
            time.sleep(0.02)

    watcher = threading.Thread(target=stop_once_connected, daemon=True)
    watcher.start()
    report = ex.run()
    watcher.join(10)
    assert seen, f"the session never came up: {report.stopped or report.results}"
    assert seen["server"] == seen["driver"] == [url, url]
    assert np.all(np.isfinite(seen["q"]))
    assert report.stopped.startswith("halted") and not report.ok
    assert _gone(tag, timeout=20.0) == []


def _run_process(tag: str, folder: Path, mission: dict) -> tuple[subprocess.Popen, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "m.yaml"
    path.write_text(json.dumps(mission))  # JSON is YAML
    runs = folder / "runs"
    cmd = [sys.executable, "-m", "qdgrasp.skills.cli", "run", str(path), "--runs", str(runs)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(tag))
    return proc, runs


def _until(proc: subprocess.Popen, runs: Path, tag: str, when, period: float) -> bool:
    """Wait (bounded) for ``when(proc, runs, tag)``; False if the process ended first."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        if when(proc, runs, tag):
            return True
        time.sleep(period)
    pytest.fail(f"the mission reached no such moment within {WAIT} s")


def _importing_scipy(pid: int) -> bool:
    """The process is inside trimesh's import (trimesh imports scipy in `try: ... except BaseException`)."""
    with contextlib.suppress(OSError):
        return "/scipy/" in Path(f"/proc/{pid}/maps").read_text()
    return False


def _executing(runs: Path) -> bool:
    """The tick log's last line shows the arm moving (Execute RUNNING with a motion's progress)."""
    for log in runs.glob("*/task1_ticks.jsonl"):
        with contextlib.suppress(OSError, IndexError, json.JSONDecodeError), log.open("rb") as f:
            f.seek(max(0, log.stat().st_size - 8192))
            last = json.loads(f.read().decode(errors="replace").strip().splitlines()[-1])
            return any(
                n["kind"] == "Execute" and n["status"] == "RUNNING" and "%" in n["feedback"] for n in last["nodes"]
            )
    return False


MOMENTS = {
    # moment: (signal, when to send it, how often to look, s)
    "imports": (signal.SIGINT, lambda proc, runs, tag: _importing_scipy(proc.pid), 0.002),
    "setup": (signal.SIGTERM, lambda proc, runs, tag: bool(_sim_servers(tag)), 0.01),
    "motion": (signal.SIGINT, lambda proc, runs, tag: _executing(runs), 0.05),
}


@pytest.mark.slow
@pytest.mark.parametrize("moment", list(MOMENTS))
def test_a_signal_at_any_moment_stops_the_mission_leaks_nothing_and_reports_why(tag, tmp_path, moment):
    """`qdgrasp run` on a sim-server world, signalled during its imports (reproduction: the Ctrl-C was swallowed by
    trimesh's import and the mission then moved the arm), during the session's setup (reproduction: SIGTERM orphaned
    the sim-server) and during a motion."""
    sig, when, period = MOMENTS[moment]
    for attempt in range(3):  # a mission may end before the moment for its own reasons (a false watchdog trip)
        proc, runs = _run_process(tag, tmp_path / str(attempt), _mission_dict())
        try:
            reached = _until(proc, runs, tag, when, period)
            if reached:
                proc.send_signal(sig)
            out, _ = proc.communicate(timeout=WAIT)
        finally:
            proc.kill()
            proc.wait(10)
        if reached:
            break
        print(f"attempt {attempt + 1}: the mission ended (rc {proc.returncode}) before '{moment}':\n{out[-1500:]}")
    else:
        pytest.fail(f"three missions ended before the moment '{moment}'")
    assert proc.returncode == 128 + sig, out[-3000:]
    assert _gone(tag) == [], "a process of the mission outlived it"
    (report_file,) = runs.glob("*/report.json")
    report = json.loads(report_file.read_text())
    assert report["ok"] is False
    assert report["stopped"].startswith(sig.name), report["stopped"]
    if moment == "motion":
        (task,) = report["results"]
        assert task["status"] == "HALTED" and sig.name in task["message"]
        assert task["moving_after_stop"] is False
    else:
        assert report["results"] == [], "a stop before any motion must mean no motion"
        assert "before any motion" in report["stopped"]


# -- item 9: refusals ---------------------------------------------------------------------------------------------
def test_two_missions_in_the_same_second_with_the_same_seed_get_their_own_run_directories(tmp_path):
    """Reproduction: both wrote runs/<name>-<time>-s<seed>/ (interleaved tick logs, one report lost)."""
    mission = Mission.model_validate(_mission_dict(kind="sim"))
    reports = []
    for _ in range(3):  # stopped before the session opens: three runs well within one second
        stop = StopRequest()
        stop.set("halted")
        reports.append(Executive(mission, "same", seed=7, runs=tmp_path, progress=lambda *_: None, stop=stop).run())
    dirs = {r.run_dir for r in reports}
    assert len(dirs) == 3, dirs
    for r in reports:
        assert json.loads((Path(r.run_dir) / "report.json").read_text())["stopped"].startswith("halted")


def test_run_refuses_a_negative_seed_and_an_unwritable_runs_folder(tmp_path, capsys):
    assert main(["run", "demo", "--seed", "-1", "--runs", str(tmp_path)]) == 2
    assert "seed must be an integer >= 0 (got -1)" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main(["run", "demo", "--runs", str(blocker / "runs")]) == 2
    err = capsys.readouterr().err
    assert "runs folder" in err and "a_file" in err
    with pytest.raises(ConfigError, match="seed"):
        Executive(Mission.model_validate(_mission_dict(kind="sim")), seed=True)


STALE_TREE = """
tree:
  sequence:
    memory: true
    children:
      - behaviour: Wait
        inputs: {seconds: 1.5}
      - behaviour: ReturnHome
        inputs: {open: false}
"""


@pytest.mark.slow
def test_a_stale_robot_state_is_driver_fault_whichever_leaf_reads_it(tag, tmp_path, monkeypatch):
    """Reproduction: a stale state read at the start of a leaf (before its motion) was the generic `error`, the same
    state mid-motion `driver_fault`: the trees' retries must see one code."""
    monkeypatch.setenv("QDGRASP_TEST_TAG", tag)
    tree = tmp_path / "stale.yaml"
    tree.write_text(STALE_TREE)
    mission = Mission.model_validate(_mission_dict(tree=str(tree), params={}))
    ex = Executive(mission, "stale", runs=tmp_path, progress=lambda *_: None)

    def kill_the_robot_side():  # as soon as the session is up; ReturnHome reads the state 1.5 s later
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            s = ex.session
            if s is not None and s.context is not None:
                s.server.kill()
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_the_robot_side, daemon=True)
    killer.start()
    report = ex.run()
    killer.join(10)
    (result,) = report.results
    assert result.status == "FAILURE"
    assert result.reason == "driver_fault", (result.reason, result.message)
    assert "old" in result.message or "lost" in result.message


EXECUTE_TREE = """
tree:
  behaviour: Execute
  inputs: {plan: "{plan}"}
"""


@pytest.mark.slow
def test_executes_fallback_plans_in_the_scene_plan_used(tmp_path):
    """Reproduction: when the arm was elsewhere, Execute re-planned the approach in a scene without the object and
    without the synergy's pre-shape (it could sweep the hand through the object). The plan now carries Plan's scene
    (`SkillContext.grasp_scene`), and the fallback's motion is collision-free in it."""
    import py_trees
    from py_trees.common import Status

    from qdgrasp.objects import load_object, rest_pose
    from qdgrasp.platforms.trajectory import JointTrajectory
    from qdgrasp.sim.sim_driver import SimDriver
    from qdgrasp.sim.world import World
    from qdgrasp.skills.context import SkillContext
    from qdgrasp.skills.grasp.adapt import adapt
    from qdgrasp.skills.grasp.behaviours import MAX_BEND
    from qdgrasp.skills.grasp.execution import make_plan
    from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
    from qdgrasp.skills.grasp.repertoire import mission_repertoire
    from qdgrasp.skills.grasp.scene import mission_scene
    from qdgrasp.skills.tree import build, load_tree

    platform = load_platform(_platform())
    mug = load_object("mug")
    T = rest_pose(mug, xy=tuple(POSE[:2]), yaw=POSE[2])
    world = World(platform)
    world.add_object("mug", T, key="mug")
    driver = SimDriver(platform, world=world, realtime=True)  # the motion spans wall time: the ticks sample it
    driver.connect()
    try:
        ctx = SkillContext(platform, driver, camera=None, world=world)
        rep = mission_repertoire(ctx, "mug")
        filt = FeasibilityFilter(platform, mission_scene(ctx, "mug", T), object_body="object")
        q_now = driver.read_state().q
        verdicts = filt.filter_batch(
            [adapt(t.tcp_poses, rep.T_W_Osim, T) for t in rep.trajectories],
            [t.closing_index for t in rep.trajectories],
            [t.synergy for t in rep.trajectories],
            q_seed=q_now,
        )
        k = next(i for i, v in enumerate(verdicts) if v.feasible)
        t = rep.trajectories[k]
        plan = make_plan(mission_scene(ctx, "mug", T, t.synergy), verdicts[k], t.synergy, q_now)
        # the carried scene has the mug: the hand moved into the mug's middle collides there, not in a bare scene
        kin = platform.kinematics()
        T_in = kin.fk(verdicts[k].q[0])
        T_in[:3, 3] = T[:3, :3] @ mug.mesh.centroid + T[:3, 3]
        ik = kin.ik(T_in, verdicts[k].q[0])
        assert ik.success
        assert plan.scene.in_collision(ik.q) and not mission_scene(ctx).in_collision(ik.q)
        # the arm elsewhere: Execute's fallback plans the approach; every configuration it passes is collision-free
        lim = platform.limits
        away = q_now.copy()
        away[0] += 3 * MAX_BEND
        driver.execute(JointTrajectory.linear(q_now, away, lim.velocity, lim.acceleration, 0.3))
        path = tmp_path / "execute.yaml"
        path.write_text(EXECUTE_TREE)
        py_trees.blackboard.Blackboard.clear()
        py_trees.blackboard.Blackboard.set("/plan", plan)
        tree = py_trees.trees.BehaviourTree(build(load_tree(path), ctx))
        tree.setup(context=ctx)
        visited = []
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            tree.tick()
            visited.append(driver.read_state().q)
            if tree.root.status in (Status.SUCCESS, Status.FAILURE):
                break
            time.sleep(0.01)
        assert tree.root.status == Status.SUCCESS, py_trees.blackboard.Blackboard.storage.get("/failure")
        assert len(visited) > 10
        assert not any(plan.scene.in_collision(q) for q in visited), "the approach swept the hand through the mug"
    finally:
        driver.close()
        world.close()
