"""A web monitor of a run: the tree with each node's status and failure reason, the camera frame with the detected
region and the pose hypotheses, the candidate trajectories and the planned one, the per-stage times and the task
report, in a browser. Live (``qdgrasp run --monitor``: ``WebMonitor``, another monitor of the executive) or for a
finished run (``qdgrasp monitor RUN``: ``load_run``), with a time slider in both. Standard library only: an
``http.server`` in a thread, one hand-written page (``web/index.html``) that polls the JSON API below.

==========================================  =======================================================================
``GET /``                                   the page
``GET /api/run``                            the run: live or not, its tasks (tree, tick count, result), report.json
``GET /api/task/<i>?tick=N``                task i at tick N (default the last; 0 is before the first tick): every
                                            uid's status and last active status, failure reasons (the nodes'
                                            feedback), per-stage seconds so far, the image and planning state
``GET /api/task/<i>/image/<k>.png``         image k of task i (a camera frame drawn, or a saved plan plot)
==========================================  =======================================================================

Statuses are BT.CPP's codes per ``_uid`` of the monitor XML (``qdgrasp.skills.monitor.status``): 0 idle, 1 running,
2 success, 3 failure. The tick thread only records the status transitions, the feedback that changed and which
blackboard objects are new; drawing frames and computing paths happens in a worker thread, serving in the server's.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import re
import threading
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np
import py_trees

from qdgrasp.errors import ConfigError, QDGraspError
from qdgrasp.skills.monitor.btlog import load_tree, steps, task_logs, tree_record
from qdgrasp.skills.monitor.status import RUNNING, TreeStatuses
from qdgrasp.skills.tree.log import read_log
from qdgrasp.skills.tree.render import Uid, monitor_xml
from qdgrasp.skills.tree.spec import TreeSpec

_log = logging.getLogger("qdgrasp.monitor")
PAGE = Path(__file__).with_name("web") / "index.html"
DEFAULT_PORT = 8765
MAX_IMAGES = 100  # per task: a frame is drawn when a look reads one and when its estimate is made
MAX_CANDIDATES = 10  # candidate paths sent to the page


# ---- the record: what the page shows, live or from a run folder ----------------------------------------------------


def tree_nodes(xml: str, uids: list[Uid]) -> list[dict]:
    """The monitor XML's elements as the page draws them, depth first: uid, parent uid (0 for the root), depth,
    label (the behaviour or control node type), name, and whether it is a leaf."""
    root = ET.fromstring(xml)
    trees = {t.get("_fullpath", ""): t for t in root.findall("BehaviorTree")}
    main = trees.get("")
    if main is None:
        raise ConfigError("the monitor XML has no main <BehaviorTree _fullpath=''>")
    out: list[dict] = []

    def walk(element: ET.Element, parent: int, depth: int) -> None:
        for child in element:
            if not isinstance(child.tag, str) or child.get("_uid") is None:
                continue
            uid = int(child.get("_uid"))
            body = trees.get(child.get("_fullpath", "")) if child.tag == "SubTree" else None
            out.append(
                {
                    "uid": uid,
                    "parent": parent,
                    "depth": depth,
                    "label": child.get("ID") or child.tag,
                    "name": uids[uid - 1].name if uid <= len(uids) else child.get("name", ""),
                    "leaf": child.tag in ("Action", "Condition"),
                }
            )
            walk(body if body is not None else child, uid, depth + 1)

    walk(main, 0, 0)
    if sorted(n["uid"] for n in out) != [u.uid for u in uids]:
        raise ConfigError("the monitor XML's _uids do not match the tree's uids")
    return out


@dataclass
class Step:
    """One tick (or the halt after the last one): its wall time, the status transitions, the feedback that changed."""

    time: float
    changes: list[tuple[int, int]]
    feedback: dict[int, str]


@dataclass
class _Cursor:
    """The replayed state of a task at ``tick``: what ``Task.state`` continues from."""

    tick: int
    now: float
    status: dict[int, int]
    last: dict[int, int]
    feedback: dict[int, str] = field(default_factory=dict)
    running: dict[int, float] = field(default_factory=dict)  # leaf uid -> time it started RUNNING
    stages: dict[str, float] = field(default_factory=dict)

    @classmethod
    def start(cls, task: Task) -> _Cursor:
        idle = {node["uid"]: 0 for node in task.nodes}
        return cls(0, task.start, idle, dict(idle))


@dataclass
class Task:
    """One tree of a run, as recorded: the steps, the images and the planning state, each keyed by the tick (the
    index into ``steps`` + 1) from which it holds."""

    name: str
    tree: str
    nodes: list[dict]
    start: float
    steps: list[Step] = field(default_factory=list)
    images: list[tuple[int, str, bytes]] = field(default_factory=list)  # (tick, "camera" | "plan", PNG)
    planning: list[tuple[int, dict]] = field(default_factory=list)  # (tick, {"candidates", "choice", "paths"...})
    result: dict | None = None
    _cursor: _Cursor | None = field(default=None, repr=False)

    def state(self, tick: int | None = None) -> dict:
        """Everything at ``tick`` (clamped to 0..len(steps); None: the last). Steps are replayed from the state last
        asked for when it is not later (the page asks for the newest tick, again and again, while a run goes on)."""
        n = len(self.steps)
        tick = n if tick is None else max(0, min(int(tick), n))
        cursor = self._cursor if self._cursor is not None and self._cursor.tick <= tick else _Cursor.start(self)
        labels = {node["uid"]: node["label"] for node in self.nodes if node["leaf"]}
        for step in self.steps[cursor.tick : tick]:
            cursor.now = step.time
            for uid, code in step.changes:
                if uid in labels:  # a leaf's time RUNNING: the per-stage breakdown, as the executive reports it
                    if code == RUNNING:
                        cursor.running.setdefault(uid, cursor.now)
                    elif uid in cursor.running:
                        kind = labels[uid]
                        cursor.stages[kind] = cursor.stages.get(kind, 0.0) + cursor.now - cursor.running.pop(uid)
                cursor.status[uid] = code
                if code:
                    cursor.last[uid] = code
            cursor.feedback.update(step.feedback)
        cursor.tick = tick
        self._cursor = cursor
        now, stages = cursor.now, dict(cursor.stages)
        for uid, since in cursor.running.items():
            stages[labels[uid]] = stages.get(labels[uid], 0.0) + now - since
        image = {kind: None for kind in ("camera", "plan")}
        for k, (at, kind, _) in enumerate(self.images):
            if at <= tick:
                image[kind] = k
        planning = next((p for at, p in reversed(self.planning) if at <= tick), None)
        return {
            "tick": tick,
            "ticks": n,
            "elapsed": round(now - self.start, 3),
            "status": dict(cursor.status),
            "last": dict(cursor.last),
            "feedback": {uid: text for uid, text in cursor.feedback.items() if text},
            "stages": {k: round(v, 3) for k, v in stages.items()},
            "image": image,
            "planning": planning,
            "result": self.result if tick == n else None,
        }

    def summary(self, index: int) -> dict:
        return {
            "index": index,
            "name": self.name,
            "tree": self.tree,
            "nodes": self.nodes,
            "ticks": len(self.steps),
            "result": self.result,
        }


class Record:
    """The tasks of one run, shared by the thread that records and the server's threads."""

    def __init__(self, source: str, live: bool):
        self.source, self.live = source, live
        self.tasks: list[Task] = []
        self.report: dict | None = None
        self.done = not live
        self.lock = threading.Lock()

    def run(self) -> dict:
        with self.lock:
            tasks = [task.summary(i) for i, task in enumerate(self.tasks)]
            return {"source": self.source, "live": self.live, "done": self.done, "tasks": tasks, "report": self.report}

    def task(self, index: int) -> Task:
        with self.lock:
            if not 0 <= index < len(self.tasks):
                raise KeyError(f"no task {index} (the run has {len(self.tasks)})")
            return self.tasks[index]


def candidates_info(candidates: Any, choice: Any = None) -> dict:
    """The candidate list (``Filter``'s output, live objects or the tick log's JSON) as the page lists it."""
    items = [c for c in candidates if isinstance(c, dict) and "index" in c] if isinstance(candidates, list) else []
    return {
        "candidates": [int(c["index"]) for c in items],
        "tried": [int(c["index"]) for c in items if c.get("tried")],
        "choice": int(choice) if isinstance(choice, int | np.integer) and not isinstance(choice, bool) else None,
    }


# ---- a finished run ------------------------------------------------------------------------------------------------


def load_run(run: str | os.PathLike) -> Record:
    """A run folder (``runs/<mission>-...``) or one ``taskN_ticks.jsonl`` as a Record: the tick logs, the tree records
    beside them, report.json, the saved camera frames (at the tick the estimate that drew them appeared) and plan
    plots (at the tick their trajectory was chosen)."""
    run = Path(run)
    if not run.exists():
        raise ConfigError("no such run folder or tick log", file=str(run))
    folder = run if run.is_dir() else run.parent
    record = Record(str(run), live=False)
    report_path = folder / "report.json"
    if report_path.exists():
        try:
            record.report = json.loads(report_path.read_text())
        except ValueError as exc:
            raise ConfigError(f"not JSON: {exc}", file=str(report_path)) from None
    results = {Path(r.get("log", "")).name: r for r in (record.report or {}).get("results", [])}
    frames = sorted(folder.glob("frame_*.png"))
    for log in task_logs(run):
        xml, uids = load_tree(tree_record(log))
        records = read_log(log)
        by_name: dict[str, list[int]] = {}
        for u in uids:
            if not u.part:
                by_name.setdefault(u.name, []).append(u.uid)
        result = results.get(log.name)
        task = Task(
            result["task"] if result else log.name.split("_")[0],
            result["tree"] if result else ET.fromstring(xml).get("main_tree_to_execute", ""),
            tree_nodes(xml, uids),
            records[0].get("time", 0.0) if records else 0.0,
            result=result,
        )
        blackboard: dict[str, Any] = {}
        estimated = None
        for tick, (line, changes) in enumerate(steps(records, uids), start=1):
            feedback = {uid: n.get("feedback", "") for n in line["nodes"] for uid in by_name.get(n["name"], [])}
            task.steps.append(Step(line.get("time", task.start), changes, feedback))
            changed = line.get("blackboard", {})
            blackboard.update(changed)
            if estimated is None and any(k.endswith("/estimate") for k in changed):
                estimated = tick
            if any(k.endswith(("/candidates", "/choice")) for k in changed):
                info = candidates_info(_ending(blackboard, "/candidates"), _ending(blackboard, "/choice"))
                task.planning.append((tick, info))
                plot = folder / f"plan_trajectory_{info['choice']}.png"
                if info["choice"] is not None and plot.exists() and not any(i[2] == plot for i in task.images):
                    task.images.append((tick, "plan", plot))
        if estimated is not None:
            task.images += [(estimated, "camera", png) for png in frames]
        task.images = [(t, kind, Path(p).read_bytes()) for t, kind, p in sorted(task.images, key=lambda i: i[0])]
        record.tasks.append(task)
    return record


def _ending(blackboard: dict[str, Any], suffix: str) -> Any:
    return next((v for k, v in blackboard.items() if k.endswith(suffix)), None)


# ---- the live run: a monitor of the executive ----------------------------------------------------------------------


class WebMonitor:
    """Serve the page and record the trees the executive attaches: ``WebMonitor(port=0)`` (a free port), then
    ``attach(tree, spec)`` / ``detach(tree)`` per task, ``close()`` at the end (or a ``with`` block). ``url`` is where
    the page is. ``Server(load_run(RUN))`` serves a finished run the same way."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", source: str = "live"):
        self.record = Record(source, live=True)
        self.server = Server(self.record, port, host)
        self.url = self.server.url
        self._statuses: TreeStatuses | None = None
        self._nodes: list[tuple[int, Any]] = []  # (uid, py_trees node) of the attached tree
        self._feedback: dict[int, str] = {}
        self._seen: dict[str, int] = {}  # blackboard key -> id() of the object last handed to the worker
        self._task: Task | None = None
        self._kinematics = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._work, name="web-monitor", daemon=True)
        self._worker.start()

    def attach(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec) -> None:
        self._statuses = TreeStatuses(tree, spec)
        self._statuses.attach()
        self._nodes = [(i + 1, n) for i, n in enumerate(self._statuses.nodes) if n is not None]
        self._feedback, self._seen = {}, {}
        context = next((n.context for n in tree.root.iterate() if getattr(n, "context", None)), None)
        platform = getattr(context, "platform", None)
        self._kinematics = platform.kinematics() if platform is not None else None
        xml, uids = monitor_xml(spec)
        task = Task(f"{len(self.record.tasks) + 1}:{spec.id}", spec.id, tree_nodes(xml, uids), time.time())
        with self.record.lock:
            self.record.tasks.append(task)
        self._task = task
        self._started = time.perf_counter()
        tree.add_post_tick_handler(self._ticked)

    def detach(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is None or self._statuses.tree is not tree:
            return
        self._record(self._statuses.detach(), halt=True)
        if self._ticked in tree.post_tick_handlers:
            tree.post_tick_handlers.remove(self._ticked)
        root = tree.root.status.name
        failure = py_trees.blackboard.Blackboard.storage.get("/failure") if root == "FAILURE" else None
        stopped = root not in ("SUCCESS", "FAILURE")  # the executive halted it: a stop or its timeout
        message = "halted or timed out (the mission report says which)" if stopped else ""
        result = {
            "task": self._task.name,
            "tree": self._task.tree,
            "status": "STOPPED" if stopped else root,
            "reason": (failure or {}).get("code", ""),
            "message": (failure or {}).get("message", message),
            "seconds": round(time.perf_counter() - self._started, 3),
            "ticks": len(self._task.steps),
        }
        with self.record.lock:
            self._task.result = result
        self._statuses = None

    def close(self) -> None:
        """Finish the drawing queued, mark the run done, stop serving."""
        if self._worker.is_alive():
            self._queue.put(None)
            self._worker.join()
        self.record.done = True
        self.server.close()

    def __enter__(self) -> WebMonitor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the tick thread: record the transitions, hand new blackboard objects to the worker ----

    def _ticked(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is not None and self._statuses.tree is tree:
            self._record(self._statuses.step())

    def _record(self, changes: list[tuple[int, int]], halt: bool = False) -> None:
        """One step; after the last tick (``halt``) only if a halt changed something, as the tick log does."""
        feedback = {}
        for uid, node in self._nodes:
            if node.feedback_message != self._feedback.get(uid, ""):
                feedback[uid] = self._feedback[uid] = node.feedback_message
        if halt and not changes and not feedback:
            return
        task = self._task
        with self.record.lock:
            task.steps.append(Step(time.time(), changes, feedback))
        tick = len(task.steps)
        for key, value in list(py_trees.blackboard.Blackboard.storage.items()):
            if self._seen.get(key) != id(value):
                self._seen[key] = id(value)
                if key.endswith(_DRAWN):
                    self._queue.put((task, tick, key, value))

    # ---- the worker: draw frames, compute paths ----

    def _work(self) -> None:
        view: dict[str, Any] = {}
        while (item := self._queue.get()) is not None:
            task, tick, key, value = item
            try:
                if view.get("task") is not task:
                    view = {"task": task}
                name = key.rsplit("/", 1)[-1]
                if name in ("frame", "detection"):  # a new look: the last estimate was of another frame
                    view.pop("estimate", None)
                view[name] = value
                if name in ("frame", "detection", "estimate"):
                    png = _camera_png(view)
                    with self.record.lock:
                        if task.images and task.images[-1][:2] == (tick, "camera"):  # frame and detection: one tick
                            task.images.pop()
                        if png is not None and len(task.images) < MAX_IMAGES:
                            task.images.append((tick, "camera", png))
                else:
                    info = candidates_info(view.get("candidates"), view.get("choice"))
                    info["paths"] = _paths(view, info, self._kinematics)
                    with self.record.lock:
                        task.planning.append((tick, info))
            except Exception as exc:  # one object that cannot be drawn must not end the monitor
                _log.warning("web monitor: %s at tick %s not shown: %s: %s", key, tick, type(exc).__name__, exc)


_DRAWN = ("/frame", "/detection", "/estimate", "/adapted", "/candidates", "/choice", "/plan", "/pose")


def _camera_png(view: dict) -> bytes | None:
    """The newest frame, with the newest estimate drawn (``perception.draw.annotate_estimate``) when it was made
    from this frame, else with the detected region tinted."""
    import cv2

    from qdgrasp.platforms.camera import Frame

    frame = view.get("frame")
    if not isinstance(frame, Frame) or frame.rgb is None:
        return None
    estimate, detection = view.get("estimate"), view.get("detection")
    if estimate is not None and getattr(estimate.segment, "mask", np.zeros(0)).shape == frame.depth.shape:
        from qdgrasp.perception.draw import annotate_estimate

        img = annotate_estimate(frame, estimate)
    else:
        img = np.asarray(frame.rgb, np.uint8).copy()
        mask = getattr(getattr(detection, "best", None), "mask", None) if detection is not None else None
        if mask is not None and mask.shape == img.shape[:2]:
            img[mask] = (0.5 * img[mask] + [0, 90, 0]).astype(np.uint8)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]))
    return data.tobytes() if ok else None


def _paths(view: dict, info: dict, kinematics) -> dict:
    """TCP paths (lists of [x, y, z], m, world frame): the candidates adapted to the best pose hypothesis, the chosen
    one, and the planned motion (approach, reach, lift through the forward kinematics) once there is a plan."""
    out: dict[str, Any] = {"candidates": [], "planned": None, "object": None}
    adapted = view.get("adapted")
    tcp = adapted.get("tcp") if isinstance(adapted, dict) else None
    if tcp is not None and len(tcp):
        for i in info["candidates"][:MAX_CANDIDATES]:
            T = np.asarray(tcp[0][i], float)
            out["candidates"].append({"index": i, "path": np.round(T[:, :3, 3], 4).tolist()})
    pose = view.get("pose")
    if isinstance(pose, np.ndarray) and pose.shape == (4, 4):
        out["object"] = np.round(pose[:3, 3], 4).tolist()
    plan = view.get("plan")
    if plan is not None and kinematics is not None and hasattr(plan, "approach"):
        q = np.concatenate([segment.q for segment in (plan.approach, plan.reach, plan.lift)])
        out["planned"] = np.round(kinematics.fk(q)[:, :3, 3], 4).tolist()
    return out


# ---- the server ----------------------------------------------------------------------------------------------------


class Server:
    """The page and the JSON API over a Record, from a daemon thread: ``Server(record, port)``; ``port=0`` picks a
    free one; ``close()`` stops it."""

    def __init__(self, record: Record, port: int = DEFAULT_PORT, host: str = "127.0.0.1"):
        self.record = record
        handler = type("Handler", (_Handler,), {"record": record})
        try:
            self.httpd = ThreadingHTTPServer((host, port), handler)
        except OSError as exc:
            raise QDGraspError(f"web monitor: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        self.httpd.daemon_threads = True
        self.host, self.port = host, self.httpd.server_address[1]
        self.url = f"http://{host}:{self.port}/"
        self._thread = threading.Thread(target=self.httpd.serve_forever, name=f"web-{self.port}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join(timeout=5)


_TASK = re.compile(r"^/api/task/(\d+)$")
_IMAGE = re.compile(r"^/api/task/(\d+)/image/(\d+)\.png$")


class _Handler(BaseHTTPRequestHandler):
    record: Record

    def log_message(self, format: str, *args: Any) -> None:
        _log.debug("web monitor: " + format, *args)

    def do_GET(self) -> None:
        url = urlparse(self.path)
        try:
            if url.path in ("/", "/index.html"):
                return self._send(PAGE.read_bytes(), "text/html; charset=utf-8")
            if url.path == "/api/run":
                return self._json(self.record.run())
            if match := _TASK.match(url.path):
                query = parse_qs(url.query)
                tick = query.get("tick", [None])[0]
                if tick is not None and not tick.lstrip("-").isdigit():
                    return self._json({"error": f"tick must be an integer (got {tick!r})"}, HTTPStatus.BAD_REQUEST)
                task = self.record.task(int(match[1]))
                with self.record.lock:
                    state = task.state(None if tick is None else int(tick))
                return self._json(state)
            if match := _IMAGE.match(url.path):
                task = self.record.task(int(match[1]))
                with self.record.lock:
                    images = list(task.images)
                k = int(match[2])
                if k >= len(images):
                    raise KeyError(f"no image {k} (task {match[1]} has {len(images)})")
                return self._send(images[k][2], "image/png")
            return self._json({"error": f"no such page: {url.path}"}, HTTPStatus.NOT_FOUND)
        except KeyError as exc:
            return self._json({"error": exc.args[0]}, HTTPStatus.NOT_FOUND)
        except (BrokenPipeError, ConnectionResetError):  # the browser went away mid-reply
            return None

    def _json(self, data: Any, status: HTTPStatus = HTTPStatus.OK) -> None:
        self._send(json.dumps(data, default=str).encode(), "application/json", status)

    def _send(self, body: bytes, kind: str, status: HTTPStatus = HTTPStatus.OK) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")  # live, an image number's picture may still be redrawn
        self.end_headers()
        self.wfile.write(body)


def parse_endpoint(text: str | int | None, default: int = DEFAULT_PORT) -> tuple[str, int]:
    """``"8765"`` -> ("127.0.0.1", 8765); ``"0.0.0.0:8765"`` -> all interfaces. Loopback unless a host is given."""
    host, _, port = str(text if text is not None else default).rpartition(":")
    if not port.isdigit() or not 0 <= int(port) < 65536:
        raise QDGraspError(f"monitor {text!r}: expected PORT or HOST:PORT (a port below 65536)")
    return host or "127.0.0.1", int(port)


def latest_run(runs: Path) -> Path:
    """The newest run folder under ``runs`` (the one ``qdgrasp run`` made last)."""
    found = [p for p in runs.glob("*") if p.is_dir() and any(p.glob("task*_ticks.jsonl"))] if runs.is_dir() else []
    if not found:
        raise ConfigError("no run folder with tick logs here: name one, or run a mission first", file=str(runs))
    return max(found, key=lambda p: p.stat().st_mtime)
