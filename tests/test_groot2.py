"""Groot2 live monitoring and the .btlog file log, checked with a ZMQ client that speaks the protocol as Groot2 does
(BT.CPP's ``groot2_protocol.h``: a REQ socket, 6-byte request headers, 22-byte reply headers) on loopback, random
ports. The trees are YAML trees of builtin behaviours, ticked for real."""

from __future__ import annotations

import random
import socket
import struct
import sys
import textwrap
import threading
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import py_trees
import pytest

zmq = pytest.importorskip("zmq", reason="the monitor extra (pyzmq) is not installed: pip install 'qdgrasp[monitor]'")
msgpack = pytest.importorskip("msgpack", reason="the monitor extra (msgpack) is not installed")

from qdgrasp.errors import ConfigError, QDGraspError  # noqa: E402
from qdgrasp.skills.monitor import btlog  # noqa: E402
from qdgrasp.skills.monitor.groot2 import Groot2Publisher, parse_endpoint  # noqa: E402
from qdgrasp.skills.tree import TickLogger, build, builtin_tree_dir, load_tree  # noqa: E402
from qdgrasp.skills.tree.render import export_xml, monitor_xml  # noqa: E402

TREE = """
    description: monitor test
    params:
      object: {type: str, default: mug}
    subtrees:
      pause:
        params:
          seconds: {type: float, default: 0.05}
          done: {type: key, default: "{paused}"}
        tree:
          sequence:
            memory: true
            children:
              - behaviour: SetBlackboard
                inputs: {value: "${seconds}"}
                outputs: {key: "{local}"}
              - behaviour: Wait
                inputs: {seconds: "${seconds}"}
              - behaviour: SetBlackboard
                inputs: {value: true}
                outputs: {key: "${done}"}
    tree:
      sequence:
        name: main
        memory: true
        children:
          - behaviour: SetBlackboard
            inputs: {value: "${object}"}
            outputs: {key: "{target}"}
          - subtree: pause
            name: rest
            params: {seconds: 0.05, done: "{rested}"}
          - guard:
              name: gate
              condition: {key: "{rested}", equals: true}
              child: {behaviour: Wait, inputs: {seconds: 0.03}}
          - selector:
              memory: true
              children:
                - guard:
                    name: closed
                    condition: {key: "{missing}", exists: true}
                    child: {behaviour: Log, inputs: {message: never}}
                - behaviour: Log
                  name: fallback
                  inputs: {message: "the closed guard failed"}
"""
IDLE, RUNNING, SUCCESS, FAILURE = 0, 1, 2, 3


class Client:
    """Groot2's side: a REQ socket, one request at a time, a random unique id per request."""

    def __init__(self, port: int):
        self.context = zmq.Context()
        self.socket = self.context.socket(zmq.REQ)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.setsockopt(zmq.RCVTIMEO, 3000)
        self.socket.setsockopt(zmq.SNDTIMEO, 3000)
        self.socket.connect(f"tcp://127.0.0.1:{port}")

    def raw(self, *parts: bytes) -> list[bytes]:
        self.socket.send_multipart(list(parts))
        return self.socket.recv_multipart()

    def request(self, kind: str, payload: bytes | None = None) -> tuple[bytes, list[bytes]]:
        """(tree UUID, reply parts after the header); checks the header echoes the request."""
        unique = random.getrandbits(32)
        header = struct.pack("<BBI", 2, ord(kind), unique)  # protocol, type, id: as SerializeHeader writes them
        reply = self.raw(header, *([payload] if payload is not None else []))
        assert reply[0] != b"error", reply
        assert len(reply[0]) == 22 and reply[0][:6] == header
        return reply[0][6:], reply[1:]

    def close(self) -> None:
        self.context.destroy(linger=0)


def statuses(buffer: bytes) -> dict[int, int]:
    assert len(buffer) % 3 == 0
    return {uid: status for uid, status in struct.iter_unpack("<HB", buffer)}


def names_by_uid(xml: str) -> dict[int, str]:
    """uid -> qualified node name, from the XML alone (a subtree body's names under its BehaviorTree _fullpath)."""
    out = {}
    for bt in ET.fromstring(xml).findall("BehaviorTree"):
        prefix = bt.get("_fullpath") + "/" if bt.get("_fullpath") else ""
        for element in bt.iter():
            if element.get("_uid") is not None:
                out[int(element.get("_uid"))] = prefix + element.get("name")
    return out


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "monitored.yaml"
    path.write_text(textwrap.dedent(TREE))
    return load_tree(path)


def make_tree(spec) -> py_trees.trees.BehaviourTree:
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(build(spec))
    tree.setup()
    return tree


def run(tree, each_tick=lambda: None, seconds: float = 10.0) -> None:
    """Tick until the root finishes (bounded), calling ``each_tick`` after every tick."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        tree.tick()
        each_tick()
        if tree.root.status in (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE):
            return
        time.sleep(0.005)
    raise AssertionError("the tree did not finish")


@pytest.fixture
def served(spec):
    tree = make_tree(spec)
    publisher = Groot2Publisher(tree, spec, port=0)
    client = Client(publisher.port)
    yield tree, publisher, client
    client.close()
    publisher.close()


# ---- the protocol --------------------------------------------------------------------------------------------------


def test_tree_xml_has_a_uid_per_status(served, spec):
    tree, _publisher, client = served
    uuid, (xml,) = client.request("T")
    root = ET.fromstring(xml)
    assert root.tag == "root" and root.get("BTCPP_format") == "4"
    assert [bt.get("_fullpath") for bt in root.findall("BehaviorTree")] == ["", "rest"]  # main tree, then instance
    assert root.find("TreeNodesModel/Action[@ID='Wait']/input_port").get("name") == "seconds"
    assert root.find("TreeNodesModel/SubTree[@ID='pause']") is not None
    uids = [int(e.get("_uid")) for e in root.iter() if e.get("_uid") is not None]
    assert sorted(uids) == list(range(1, len(uids) + 1))
    uuid2, (buffer,) = client.request("S")
    assert uuid2 == uuid  # one tree, one UUID
    assert sorted(statuses(buffer)) == sorted(uids)
    assert set(statuses(buffer).values()) == {IDLE}  # nothing ticked yet
    # every py_trees node is one uid; the two guards add their CheckBlackboard condition
    names = names_by_uid(xml.decode())
    assert set(names.values()) == {n.name for n in tree.root.iterate()} | {"gate_condition", "closed_condition"}
    sub = root.find(".//SubTree")
    assert sub.get("_fullpath") == "rest" and root.find("BehaviorTree[@_fullpath='rest']/Sequence") is not None
    assert int(root.find("BehaviorTree[@_fullpath='rest']/Sequence").get("_uid")) == int(sub.get("_uid")) + 1


def test_statuses_follow_the_run(served):
    tree, publisher, client = served
    _, (xml,) = client.request("T")
    uid = {name: u for u, name in names_by_uid(xml.decode()).items()}
    seen: dict[str, list[int]] = {name: [] for name in uid}

    def poll() -> None:
        _, (buffer,) = client.request("S")
        for name, status in ((n, statuses(buffer)[u]) for n, u in uid.items()):
            if not seen[name] or seen[name][-1] != status:
                seen[name].append(status)

    run(tree, poll)
    assert seen["main"] == [RUNNING, SUCCESS]
    assert seen["rest/Wait"][:2] == [RUNNING, SUCCESS]  # the subtree's Wait ran over several ticks
    assert RUNNING in seen["rest"] and seen["rest"][-1] == SUCCESS
    assert seen["gate_condition"][-1] == SUCCESS and seen["gate"][-1] == SUCCESS
    assert seen["closed_condition"][-1] == FAILURE and seen["Log"] == [IDLE]  # the child never ran
    assert seen["fallback"][-1] == SUCCESS

    tree.root.stop(py_trees.common.Status.INVALID)  # a halt: every node back to IDLE, Groot2 sees "10 + last"
    publisher.detach(tree)
    _, (buffer,) = client.request("S")
    final = statuses(buffer)
    assert final[uid["main"]] == 10 + SUCCESS and final[uid["closed_condition"]] == 10 + FAILURE
    assert final[uid["Log"]] == IDLE  # never active: plain IDLE


def test_blackboards(served):
    tree, _publisher, client = served
    run(tree)
    _, (payload,) = client.request("B", b"monitored;rest;nobody")
    dump = msgpack.unpackb(payload)
    assert set(dump) == {"monitored", "rest"}  # unknown names are skipped, as BT.CPP does
    assert dump["monitored"]["target"] == "mug" and dump["monitored"]["rested"] is True
    assert dump["rest"] == {"local": 0.05}  # the instance's own namespace, keys relative to it
    assert "rest/local" not in dump["monitored"]


def test_malformed_and_unknown_requests_get_errors(served):
    _tree, publisher, client = served
    assert client.raw(b"\x02T\x00\x00\x00") == [b"error", b"wrong request header"]  # 5 bytes
    assert client.raw(b"") == [b"error", b"wrong request header"]
    reply = client.raw(struct.pack("<BBI", 1, ord("T"), 7))
    assert reply[0] == b"error" and b"protocol 1" in reply[1]
    assert client.raw(struct.pack("<BBI", 2, ord("Z"), 7)) == [b"error", b"Request not recognized"]
    assert client.raw(struct.pack("<BBI", 2, ord("B"), 7)) == [b"error", b"must be 2 parts message"]
    reply = client.raw(struct.pack("<BBI", 2, ord("I"), 7), b'{"uid": 1}')
    assert reply[0] == b"error" and b"not supported" in reply[1]
    _, (hooks,) = client.request("D")
    assert hooks == b"[]"
    assert client.request("A")[1] == []
    _, (xml,) = client.request("T")  # still serving
    assert xml.startswith(b"<?xml")
    assert publisher.connected


def test_clients_that_vanish_or_misbehave_do_not_wedge_the_server(served):
    _tree, publisher, client = served
    header = struct.pack("<BBI", 2, ord("T"), 1)
    # a REQ that asks and leaves at once
    gone = zmq.Context()
    s = gone.socket(zmq.REQ)
    s.setsockopt(zmq.LINGER, 1000)
    s.connect(f"tcp://127.0.0.1:{publisher.port}")
    s.send(header)
    gone.destroy(linger=1000)
    # a REQ that asks and never reads, still connected
    mute = zmq.Context()
    m = mute.socket(zmq.REQ)
    m.connect(f"tcp://127.0.0.1:{publisher.port}")
    m.send(header)
    # DEALERs that flood tree requests and never read the replies, far past the send high-water mark (the replies
    # must be dropped, not waited on), one with a REQ's envelope, one without
    flood = mute.socket(zmq.DEALER)
    bare = mute.socket(zmq.DEALER)
    for dealer in (flood, bare):
        dealer.setsockopt(zmq.SNDHWM, 0)
        dealer.setsockopt(zmq.RCVHWM, 1)
        dealer.connect(f"tcp://127.0.0.1:{publisher.port}")
    for _ in range(3000):
        flood.send_multipart([b"", header])
        bare.send(header)
    # a TCP peer that sends garbage
    raw = socket.create_connection(("127.0.0.1", publisher.port), timeout=2)
    raw.sendall(b"GET / HTTP/1.0\r\n\r\n" * 10)
    raw.close()
    try:
        for _ in range(3):
            uuid, (xml,) = client.request("T")  # served through all of it (a 3 s receive timeout)
            assert xml.startswith(b"<?xml")
        late = Client(publisher.port)
        assert late.request("S")[0] == uuid
        late.close()
    finally:
        mute.destroy(linger=0)


def test_a_new_tree_gets_a_new_uuid(served, spec):
    tree, publisher, client = served
    uuid, _ = client.request("S")
    other = make_tree(spec)
    publisher.attach(other, spec)
    uuid2, (_buffer,) = client.request("S")
    assert uuid2 != uuid
    run(other)
    tree.tick()  # the old tree no longer feeds the publisher
    _, (after,) = client.request("S")
    assert statuses(after)[1] == SUCCESS


def test_recording_transitions(served):
    tree, _publisher, client = served
    _, (start,) = client.request("r", b"start")
    assert abs(int(start) / 1e6 - time.time()) < 60
    run(tree)
    _, (records,) = client.request("t")
    assert len(records) % 9 == 0 and records
    moves = [
        (int.from_bytes(records[i : i + 6], "little"), *struct.unpack_from("<HB", records, i + 6))
        for i in range(0, len(records), 9)
    ]
    assert (1, RUNNING) in [(u, s) for _, u, s in moves] and moves[-1][2] in (SUCCESS, FAILURE)
    assert [t for t, _, _ in moves] == sorted(t for t, _, _ in moves)
    assert client.request("t")[1] == [b""]  # taken


def test_grasp_tree_is_served_with_every_node(served):
    _, publisher, client = served
    spec = load_tree(builtin_tree_dir() / "grasp.yaml", {"object": "mug"})
    publisher.attach(py_trees.trees.BehaviourTree(build(spec)), spec)
    _, (xml,) = client.request("T")
    _, (buffer,) = client.request("S")
    names = names_by_uid(xml.decode())
    assert set(names.values()) == {n.name for n in spec.walk()} and sorted(statuses(buffer)) == sorted(names)


def test_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "zmq", None)
    with pytest.raises(QDGraspError, match=r"qdgrasp\[monitor\]"):
        Groot2Publisher(port=0)


def test_endpoints():
    assert parse_endpoint("1667") == ("127.0.0.1", 1667)
    assert parse_endpoint("0.0.0.0:1700") == ("0.0.0.0", 1700)
    with pytest.raises(QDGraspError, match="HOST:PORT"):
        parse_endpoint("nope")


# ---- py_trees' own BT.CPP XML parser -------------------------------------------------------------------------------


def _succeed(self) -> py_trees.common.Status:
    return py_trees.common.Status.SUCCESS


def _standins(xml: str) -> dict:
    """py_trees' parser builds only PortsMixin classes: one stand-in per tag, every attribute seen a port."""
    from py_trees.ports import PortInformation, PortsMixin

    attributes: dict[str, set[str]] = {}
    for bt in ET.fromstring(xml).findall("BehaviorTree"):
        for element in bt.iter():
            if element.tag not in ("BehaviorTree", "SubTree") and not callable(element.tag):  # callable: a comment
                attributes.setdefault(element.tag, set()).update(set(element.attrib) - {"name"})
    registry = {}
    for tag, names in attributes.items():
        ports = {n: PortInformation(data_type=str, required=False) for n in names}
        base = {
            "Sequence": py_trees.composites.Sequence,
            "ReactiveSequence": py_trees.composites.Sequence,
            "Fallback": py_trees.composites.Selector,
            "ReactiveFallback": py_trees.composites.Selector,
            "Parallel": py_trees.composites.Parallel,
        }.get(tag)

        def init(self, name, behaviour_class_name=None, children=None, child=None, _base=base, **kwargs):
            if _base is None and child is not None:
                py_trees.decorators.Decorator.__init__(self, name=name, child=child)
            elif _base is py_trees.composites.Parallel:
                _base.__init__(self, name=name, policy=py_trees.common.ParallelPolicy.SuccessOnAll(), children=children)
            elif _base is not None:
                _base.__init__(self, name=name, memory=True, children=children)
            else:
                py_trees.behaviour.Behaviour.__init__(self, name=name)

        decorator = tag in ("RetryUntilSuccessful", "Timeout", "Inverter")
        parent = base or (py_trees.decorators.Decorator if decorator else py_trees.behaviour.Behaviour)
        registry[tag] = type(
            tag,
            (PortsMixin, parent),
            {"INPUT_PORTS": ports, "OUTPUT_PORTS": {}, "__init__": init, "update": _succeed},
            register=False,
        )
    return registry


@pytest.mark.parametrize("form", ["export", "monitor"])
def test_xml_loads_in_py_trees_parser(tmp_path, spec, form):
    from py_trees.parsers.behaviour_tree_xml import parse_behaviour_tree_xml

    xml = export_xml(spec) if form == "export" else monitor_xml(spec)[0]
    path = tmp_path / "tree.xml"
    path.write_text(xml)
    root = parse_behaviour_tree_xml(str(path), node_registry=_standins(xml))
    ours = list(build(spec).iterate())
    nodes = list(root.iterate())
    # same shape, with one more node per guard (its condition), and no SubTree pass-through (py_trees inlines it)
    subtrees = sum(1 for n in ours if type(n).__name__ == "Subtree")
    assert len(nodes) == len(ours) + 2 - subtrees
    tags = [e.tag for bt in ET.fromstring(xml).findall("BehaviorTree") for e in bt.iter() if e.get("name")]
    assert Counter(type(n).__name__ for n in nodes) == Counter(t for t in tags if t != "SubTree")
    assert type(root).__name__ == "Sequence" and len(root.children) == 4


# ---- the file log --------------------------------------------------------------------------------------------------


def recorded_run(spec, folder: Path, publisher: Groot2Publisher | None = None) -> Path:
    tree = make_tree(spec)
    if publisher is not None:
        publisher.attach(tree, spec)
    btlog.save_tree(spec, folder / "task1_tree.json")
    with TickLogger(folder / "task1_ticks.jsonl").attach(tree):
        run(tree)
    return folder / "task1_ticks.jsonl"


def test_btlog_from_a_tick_log(tmp_path, spec):
    with Groot2Publisher(port=0) as publisher:
        log = recorded_run(spec, tmp_path, publisher)
        live = statuses(publisher._view.buffer)
    count = btlog.write_btlog(log, tmp_path / "run.btlog")
    data = (tmp_path / "run.btlog").read_bytes()
    assert data[:18] == b"BTCPP4-FileLogger2" and data[18] == 1
    (size,) = struct.unpack_from("<i", data, 19)
    assert (len(data) - 23 - size - 8) == 9 * count
    xml, first, moves = btlog.read_btlog(tmp_path / "run.btlog")
    assert xml == monitor_xml(spec)[0] and len(moves) == count
    records = [line for line in log.read_text().splitlines() if line]
    import json

    assert first == round(1e6 * json.loads(records[0])["time"])
    assert [t for t, _, _ in moves] == sorted(t for t, _, _ in moves)
    assert moves[0] == (0, 1, RUNNING)
    last = {}
    for _, uid, status in moves:
        last[uid] = status
    # the log replayed ends where the live publisher ended (live idle is "10 + last"; a file log records IDLE)
    assert {u: s for u, s in live.items() if s} == {u: s for u, s in last.items() if s}


def test_replay_cli_writes_btlog(tmp_path, spec, capsys):
    from qdgrasp.skills.cli import main

    recorded_run(spec, tmp_path)
    assert main(["replay", str(tmp_path), "--btlog", str(tmp_path / "out.btlog")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert btlog.read_btlog(tmp_path / "out.btlog")[2]
    assert main(["replay", str(tmp_path), "--btlog", str(tmp_path / "out.txt")]) == 2  # must be .btlog
    (tmp_path / "bad.btlog").write_bytes(b"BTCPP4-FileLogger2\x01\xff\xff\x00\x00")
    with pytest.raises(ConfigError, match="truncated"):
        btlog.read_btlog(tmp_path / "bad.btlog")


def test_run_groot_option(capsys):
    from qdgrasp.skills.cli import _monitors, build_parser

    assert build_parser().parse_args(["run", "demo"]).groot is None
    assert build_parser().parse_args(["run", "demo", "--groot"]).groot == "1667"
    args = build_parser().parse_args(["run", "demo", "--groot", "127.0.0.1:0"])
    (publisher,) = _monitors(args)
    try:
        assert f"127.0.0.1:{publisher.port}" in capsys.readouterr().out
        client = Client(publisher.port)
        assert client.raw(struct.pack("<BBI", 2, ord("S"), 1))[0] == b"error"  # no tree until a task starts
        client.close()
    finally:
        publisher.close()


@pytest.mark.slow
def test_a_mission_is_served_live_and_converts_to_a_btlog(tmp_path):
    """The demo mission (real grasp tree, simulation) with the publisher as the executive's monitor and a client
    polling as Groot2 does; then its run folder as a .btlog."""
    from qdgrasp.skills.mission import Executive, load_mission

    mission, path = load_mission("demo")
    seen: dict[str, set[int]] = {}
    stop = threading.Event()

    def poll(port: int) -> None:
        client, uuid, names = Client(port), None, {}
        try:
            while not stop.is_set():
                try:
                    reply = client.raw(struct.pack("<BBI", 2, ord("S"), 1))
                    if reply[0] != b"error" and reply[0][6:] != uuid:  # a new tree: fetch its XML, as Groot2 does
                        uuid, (xml,) = client.request("T")
                        names = names_by_uid(xml.decode())
                        continue
                except zmq.Again:  # no reply in 3 s (a long computation holding the GIL): a new socket, as Groot2
                    client.close()
                    client = Client(port)
                    continue
                if reply[0] != b"error":
                    for uid, status in statuses(reply[1]).items():
                        seen.setdefault(names[uid], set()).add(status)
                time.sleep(0.05)
        finally:
            client.close()

    with Groot2Publisher(port=0) as publisher:
        poller = threading.Thread(target=poll, args=(publisher.port,), daemon=True)
        poller.start()
        ex = Executive(
            mission, path.stem, folder=path.parent, runs=tmp_path, progress=lambda *_: None, monitors=[publisher]
        )
        report = ex.run()
        time.sleep(0.2)  # one more poll of the final states
        stop.set()
        poller.join(timeout=5)
    assert report.ok, report.table()
    assert SUCCESS in seen["grasp"] and RUNNING in seen["grasp"]
    assert {RUNNING, SUCCESS} & seen["perceive/Detect"] and SUCCESS in seen["VerifyGrasp"]
    written = btlog.convert(Path(report.run_dir), tmp_path / "demo.btlog")
    assert [p.name for p, _ in written] == ["demo.btlog"]
    xml, _, moves = btlog.read_btlog(tmp_path / "demo.btlog")
    names = names_by_uid(xml)
    root = next(u for u, name in names.items() if name == "grasp")
    assert [status for _, uid, status in moves if uid == root][-1] == SUCCESS
