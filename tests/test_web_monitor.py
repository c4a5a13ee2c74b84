"""The web monitor: its JSON API over a live tree and over a finished run's logs (the same states both ways), and the
page in a real headless browser (Debian's chromium and chromium-driver, through selenium) while a short simulated
mission runs: the tree's nodes, a node's colour changing, the camera frame. A screenshot is kept under the test's
tmp dir and copied to $QDGRASP_ARTEFACTS when that is set."""

from __future__ import annotations

import json
import os
import shutil
import textwrap
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import py_trees
import pytest

from qdgrasp.errors import ConfigError, QDGraspError
from qdgrasp.skills.mission import Executive, Mission
from qdgrasp.skills.monitor.btlog import save_tree
from qdgrasp.skills.monitor.status import FAILURE, IDLE, RUNNING, SUCCESS
from qdgrasp.skills.monitor.web import Server, WebMonitor, latest_run, load_run, parse_endpoint, tree_nodes
from qdgrasp.skills.tree import TickLogger, build, load_tree
from qdgrasp.skills.tree.render import monitor_xml

CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")

TREE = """
tree:
  sequence:
    name: root
    memory: true
    children:
      - behaviour: Wait
        name: first
        inputs: {seconds: 0.05}
      - selector:
          name: either
          memory: true
          children:
            - behaviour: Fail
              name: broken
              inputs: {code: grasp_failed, message: closed on nothing}
            - behaviour: Wait
              name: second
              inputs: {seconds: 0.05}
      - behaviour: Fail
        name: last
        inputs: {code: no_plan, message: no path}
"""


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=10) as reply:
            return reply.status, reply.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def _json(url: str):
    status, body = _get(url)
    return status, json.loads(body)


def _tick_through(tmp_path: Path, monitors=()) -> tuple:
    """The test tree ticked to its end at 100 Hz with the monitors attached and a tick log written, as the executive
    does; returns (spec, tree, log path)."""
    (tmp_path / "t.yaml").write_text(textwrap.dedent(TREE))
    spec = load_tree(tmp_path / "t.yaml")
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(build(spec))
    tree.setup()
    save_tree(spec, tmp_path / "task1_tree.json")
    for m in monitors:
        m.attach(tree, spec)
    log = tmp_path / "task1_ticks.jsonl"
    with TickLogger(log).attach(tree):
        for _ in range(200):
            tree.tick()
            if tree.root.status in (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE):
                break
            time.sleep(0.01)
    for m in monitors:
        m.detach(tree)
    return spec, tree, log


@pytest.fixture
def live(tmp_path):
    with WebMonitor(port=0) as monitor:
        spec, _, _ = _tick_through(tmp_path, [monitor])
        yield monitor, spec, tmp_path


def _uid(nodes: list[dict], name: str) -> str:
    return str(next(n["uid"] for n in nodes if n["name"] == name))


def test_the_api_shows_the_tree_its_statuses_over_time_and_why_nodes_failed(live):
    monitor, spec, _ = live
    status, run = _json(monitor.url + "api/run")
    assert status == 200 and run["live"] is True
    (task,) = run["tasks"]
    _, uids = monitor_xml(spec)
    assert [n["uid"] for n in task["nodes"]] == [u.uid for u in uids]
    labels = {n["name"]: n["label"] for n in task["nodes"]}
    assert labels["root"] == "Sequence" and labels["broken"] == "Fail" and labels["either"] == "Fallback"
    parents = {n["name"]: n["parent"] for n in task["nodes"]}
    assert parents["broken"] == int(_uid(task["nodes"], "either"))
    nodes = task["nodes"]

    _, start = _json(monitor.url + "api/task/0?tick=0")
    assert set(start["status"].values()) == {IDLE} and start["tick"] == 0
    _, first = _json(monitor.url + "api/task/0?tick=1")
    assert first["status"][_uid(nodes, "first")] == RUNNING and first["status"][_uid(nodes, "root")] == RUNNING
    _, end = _json(monitor.url + "api/task/0")
    assert end["tick"] == end["ticks"] == task["ticks"] > 3
    assert end["status"][_uid(nodes, "root")] == FAILURE
    assert end["status"][_uid(nodes, "second")] == SUCCESS or end["last"][_uid(nodes, "second")] == SUCCESS
    assert end["last"][_uid(nodes, "broken")] == FAILURE
    assert "closed on nothing" in end["feedback"][_uid(nodes, "broken")]
    assert "no path" in end["feedback"][_uid(nodes, "last")]
    assert set(end["stages"]) == {"Wait"} and end["stages"]["Wait"] >= 0.1  # Fail never runs: it fails at once
    _, again = _json(monitor.url + "api/run")
    assert again["tasks"][0]["result"]["status"] == "FAILURE" and again["tasks"][0]["result"]["reason"] == "no_plan"


def test_a_halted_task_shows_what_the_halt_left(tmp_path):
    (tmp_path / "t.yaml").write_text(textwrap.dedent(TREE))
    spec = load_tree(tmp_path / "t.yaml")
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(build(spec))
    tree.setup()
    with WebMonitor(port=0) as monitor:
        monitor.attach(tree, spec)
        tree.tick()
        tree.root.stop(py_trees.common.Status.INVALID)  # what the executive does on a stop or a timeout
        monitor.detach(tree)
        _, end = _json(monitor.url + "api/task/0")
        nodes = _json(monitor.url + "api/run")[1]["tasks"][0]["nodes"]
        assert end["ticks"] == 2, "the tick and the halt"
        assert end["status"][_uid(nodes, "first")] == IDLE and end["last"][_uid(nodes, "first")] == RUNNING
        result = _json(monitor.url + "api/run")[1]["tasks"][0]["result"]
        assert result["status"] == "STOPPED" and result["reason"] == "" and "halted" in result["message"]


def test_the_api_answers_bad_requests_with_an_error(live):
    monitor = live[0]
    assert _json(monitor.url + "api/task/0?tick=abc")[0] == 400
    status, body = _json(monitor.url + "api/task/7")
    assert status == 404 and "no task 7" in body["error"]
    assert _json(monitor.url + "api/task/0/image/0.png")[0] == 404
    assert _json(monitor.url + "api/nothing")[0] == 404
    assert _json(monitor.url + "api/task/0?tick=100000")[1]["tick"] == _json(monitor.url + "api/task/0")[1]["ticks"]
    status, page = _get(monitor.url)
    assert status == 200 and b'<svg id="tree"' in page


def test_a_finished_run_shows_the_same_states_as_the_live_view(live):
    monitor, _, folder = live
    offline = Server(load_run(folder), 0)
    try:
        _, run = _json(offline.url + "api/run")
        assert run["live"] is False and run["done"] is True
        ticks = run["tasks"][0]["ticks"]
        assert ticks == _json(monitor.url + "api/run")[1]["tasks"][0]["ticks"]
        forward = [_json(monitor.url + f"api/task/0?tick={tick}")[1] for tick in range(ticks + 1)]
        backward = [_json(offline.url + f"api/task/0?tick={tick}")[1] for tick in reversed(range(ticks + 1))][::-1]
        for tick, (a, b) in enumerate(zip(forward, backward, strict=True)):  # the other order: the replay restarts
            assert (a["status"], a["last"], a["feedback"]) == (b["status"], b["last"], b["feedback"]), tick
            assert a["stages"].keys() == b["stages"].keys(), tick
    finally:
        offline.close()


def test_bad_runs_and_endpoints_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="no such run"):
        load_run(tmp_path / "missing")
    with pytest.raises(ConfigError, match="no tick logs"):
        load_run(tmp_path)
    with pytest.raises(ConfigError, match="no run folder"):
        latest_run(tmp_path)
    (tmp_path / "task1_ticks.jsonl").write_text('{"tick": 1, "nodes": []}\n')
    with pytest.raises(ConfigError, match="tree record"):
        load_run(tmp_path)
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"report.json: not JSON"):
        load_run(tmp_path)
    assert parse_endpoint("9000") == ("127.0.0.1", 9000) and parse_endpoint("0.0.0.0:80") == ("0.0.0.0", 80)
    with pytest.raises(QDGraspError, match="HOST:PORT"):
        parse_endpoint("port")
    with WebMonitor(port=0) as taken, pytest.raises(QDGraspError, match="cannot listen"):
        WebMonitor(port=taken.server.port)


def test_the_server_listens_on_loopback_and_only_reads(live):
    monitor = live[0]
    assert monitor.server.httpd.server_address[0] == "127.0.0.1"
    before = _json(monitor.url + "api/task/0")[1]
    for method in ("POST", "PUT", "DELETE"):
        request = urllib.request.Request(monitor.url + "api/task/0", data=b"{}", method=method)
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(request, timeout=10)
        assert err.value.code == 501, method
    assert _json(monitor.url + "api/task/0")[1] == before


def test_the_commands(live, capsys):
    from qdgrasp.skills.cli import build_parser, main

    folder = live[2]
    assert build_parser().parse_args(["run", "demo", "--monitor"]).monitor == "8765"
    assert build_parser().parse_args(["run", "demo", "--monitor", "0.0.0.0:9000"]).monitor == "0.0.0.0:9000"
    assert main(["monitor", str(folder), "--port", "0", "--duration", "0.1"]) == 0
    assert f"{folder}: http://127.0.0.1:" in capsys.readouterr().out
    assert main(["monitor", "--runs", str(folder / "none"), "--port", "0", "--duration", "0.1"]) == 2
    assert "no run folder" in capsys.readouterr().err


def test_tree_nodes_follow_subtree_instances():
    spec = load_tree("grasp", {"object": "mug"})
    xml, uids = monitor_xml(spec)
    nodes = tree_nodes(xml, uids)
    by = {n["name"]: n for n in nodes}
    assert len(nodes) == len(uids)
    assert by["perceive/Detect"]["parent"] == by["perceive/sequence"]["uid"]
    assert by["perceive/sequence"]["parent"] == by["perceive"]["uid"] and by["perceive/Detect"]["leaf"]


# ---- in a browser --------------------------------------------------------------------------------------------------

PERCEIVE = """
tree:
  sequence:
    name: look
    memory: true
    children:
      - behaviour: Wait
        name: settle
        inputs: {seconds: 2.0}
      - behaviour: Detect
        inputs: {object: mug}
        outputs: {detection: "{detection}", frame: "{frame}"}
      - behaviour: EstimatePose
        inputs: {detection: "{detection}", frame: "{frame}"}
        outputs: {estimate: "{estimate}"}
      - behaviour: Wait
        inputs: {seconds: 2.0}
"""


@pytest.fixture
def browser():
    if not (CHROMIUM and CHROMEDRIVER):
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (pip install 'qdgrasp[test]')")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=CHROMEDRIVER))
    try:
        yield driver
    finally:
        driver.quit()


def _fills(driver) -> dict[str, str]:
    return driver.execute_script(
        "const out = {}; for (const g of document.querySelectorAll('#tree g.node'))"
        " out[g.dataset.name] = g.querySelector('rect').getAttribute('fill'); return out;"
    )


def test_the_page_follows_a_mission_in_a_browser(browser, tmp_path):
    (tmp_path / "look.yaml").write_text(textwrap.dedent(PERCEIVE))
    mission = Mission.model_validate(
        {
            "platform": "fr3",
            "world": {"kind": "sim", "camera": "front_45", "objects": [{"name": "mug", "pose": "random"}]},
            "tasks": [{"tree": "look.yaml", "timeout": 120}],
        }
    )
    with WebMonitor(port=0) as monitor:
        executive = Executive(
            mission, "web", folder=tmp_path, runs=tmp_path / "runs", progress=lambda *_: None, monitors=[monitor]
        )
        reports = []
        thread = threading.Thread(target=lambda: reports.append(executive.run()), daemon=True)
        thread.start()
        try:
            browser.get(monitor.url)
            seen: dict[str, set[str]] = {}
            deadline = time.monotonic() + 300
            while thread.is_alive() and time.monotonic() < deadline:
                for name, fill in _fills(browser).items():
                    seen.setdefault(name, set()).add(fill)
                time.sleep(0.1)
            thread.join(timeout=60)
            assert reports, "the mission did not end"
            (result,) = reports[0].results
            assert result.status in ("SUCCESS", "FAILURE"), result  # a perception failure is still a run to show
            time.sleep(1.0)  # the page's next poll shows the end
            names = set(_fills(browser))
            assert {"look", "settle", "Detect", "EstimatePose"} <= names
            # 2 s running (the page polls every 0.3 s), then done: amber, then green
            assert {"#ffc107", "#43a047"} <= seen["settle"], f"settle was drawn {seen['settle']}"
            assert "#ffc107" in seen["look"] and len(seen["Detect"]) >= 2, seen
            image = browser.execute_script(
                "const i = document.getElementById('frame'); return [i.hidden, i.naturalWidth, i.src];"
            )
            assert image[0] is False and image[1] >= 320, image
            assert result.status in browser.find_element("id", "report").text
        finally:
            _screenshot(browser, tmp_path / "web_monitor.png")  # kept when the test fails too
            executive.halt()
            thread.join(timeout=60)
    assert (tmp_path / "web_monitor.png").stat().st_size > 10_000


def _screenshot(browser, shot: Path) -> None:
    """The page as an artefact: under the test's tmp dir, and copied to $QDGRASP_ARTEFACTS when that is set."""
    browser.save_screenshot(str(shot))
    if os.environ.get("QDGRASP_ARTEFACTS"):
        target = Path(os.environ["QDGRASP_ARTEFACTS"])
        target.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, target / shot.name)
