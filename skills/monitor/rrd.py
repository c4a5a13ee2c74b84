"""Rerun recordings (``.rrd``) of a run: live, as a monitor of the mission executive (``qdgrasp run --rerun
out.rrd``: ``RerunRecorder``), or afterwards from the run's tick logs (``qdgrasp replay RUN --rerun out.rrd``:
``replay_to_rrd``). Needs the ``rerun`` extra (rerun-sdk).

Two timelines on every entity: ``tick`` (one sequence across the run's tasks) and ``time`` (wall clock). Entities:

==============================  =============================================================  =========  =======
entity                          what                                                           live       replay
==============================  =============================================================  =========  =======
``tree/<node path>``            the node's BT.CPP status (0 idle, 1 running, 2 success,        yes        yes
                                3 failure), logged when it changes
``robot/joints``                the arm's joint positions (rad), one series per joint          yes        no
``world/tcp``, ``world/tcp_path``  the TCP pose (forward kinematics) and the path it followed  yes        no
``world/camera``                the camera pose T_W_C and its pinhole model (K, size)          yes        no
``world/camera/rgb``, ``depth`` each new frame the tree reads (depth in metres)                yes        saved PNG
``world/detection``             the detected region's points (world frame)                     yes        no
``world/hypotheses/<i>``        the pose hypotheses, best first                                yes        from log
``world/plan``                  the planned TCP path (approach, reach, lift)                   yes        no
``world/truth/<object>``        the object's true pose (simulation with a live camera only)    yes        at end
``blackboard/<key>``            other 4x4 poses and numbers of the tick log                    no         yes
==============================  =============================================================  =========  =======

The recorder reads the blackboard after each tick and logs an object only when the key holds a new one; the
logging itself runs in a worker thread (see ``RerunRecorder``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import py_trees
from PIL import Image

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.monitor.btlog import load_tree, steps, task_logs, tree_record
from qdgrasp.skills.monitor.status import TreeStatuses
from qdgrasp.skills.tree.log import read_log
from qdgrasp.skills.tree.spec import TreeSpec

_log = logging.getLogger("qdgrasp.monitor")
APPLICATION = "qdgrasp"
PATH_EVERY = 10  # ticks between updates of the (growing) TCP path
BATCH = 25  # ticks of joint states and TCP poses sent in one call (Rerun's per-call cost is the GIL's, not ours)


def _rerun():
    try:
        import rerun
    except ImportError as exc:
        raise QDGraspError("Rerun recordings need rerun-sdk: pip install 'qdgrasp[rerun]'") from exc
    return rerun


def _entity(rr, prefix: str, name: str) -> str:
    return prefix + "/" + "/".join(rr.escape_entity_path_part(part) for part in name.strip("/").split("/"))


def _transform(rr, T: np.ndarray):
    T = np.asarray(T, float)
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


def _pose(rr, T: np.ndarray, axes: float = 0.08) -> tuple:
    """A pose drawn as its axes."""
    return _transform(rr, T), rr.TransformAxes3D(axes)


def _is_pose(value: Any) -> bool:
    try:
        T = np.asarray(value, float)
    except (TypeError, ValueError):
        return False
    return T.shape == (4, 4) and bool(np.all(np.isfinite(T))) and np.allclose(T[3], [0, 0, 0, 1])


class RerunRecorder:
    """Record every task of a run to one ``.rrd``: ``RerunRecorder(path)``, then ``attach(tree, spec)`` per tree
    (the executive does it), ``close()`` at the end. The robot, camera and world come from the tree's leaves'
    context (``SkillContext``); a tree without one records its statuses only.

    The tick thread only collects (the status changes, one joint-state read, references to the blackboard objects
    that are new); a worker thread does the forward kinematics and the logging. Rerun's calls release and retake
    the GIL, and each retake can wait a whole switch interval behind the behaviours' threads: in the tick thread
    that cost milliseconds per tick (bench/monitor.py --missions).
    """

    def __init__(self, path: str | os.PathLike):
        self.rr = _rerun()
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise QDGraspError(f"{self.path}: name a Rerun recording *.rrd")
        self.rec = self.rr.RecordingStream(APPLICATION)
        self.rec.save(str(self.path))
        self.tick = 0
        self.errors: list[str] = []  # what the worker could not log (the run goes on)
        self._statuses: TreeStatuses | None = None
        self._seen: dict[str, int] = {}  # blackboard key -> id() of the object last handed to the worker
        self._robot: tuple[Any, Any] = (None, None)  # (context, kinematics) of the attached tree
        self._path: list[np.ndarray] = []
        self._rows: list[tuple] = []  # (tick, time, q, T_W_TCP) not yet logged
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._work, name="rerun-recorder", daemon=True)
        self._worker.start()

    def attach(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec) -> None:
        self._statuses = TreeStatuses(tree, spec)
        self._statuses.attach()
        self._seen = {}
        context = next((n.context for n in tree.root.iterate() if getattr(n, "context", None)), None)
        platform = getattr(context, "platform", None)
        self._robot = (context, platform.kinematics() if platform is not None else None)
        tree.add_post_tick_handler(self._ticked)
        self._collect([(u, 0) for u in range(1, len(self._statuses.uids) + 1)], world=False)  # every node idle

    def detach(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is None or self._statuses.tree is not tree:
            return
        self._collect(self._statuses.detach(), world=True)
        if self._ticked in tree.post_tick_handlers:
            tree.post_tick_handlers.remove(self._ticked)
        self._statuses = None

    def close(self) -> None:
        """Log what is queued, then end the file."""
        if self._worker.is_alive():
            self._queue.put(None)
            self._worker.join()
        self.rec.flush()
        self.rec.disconnect()
        if self.errors:
            _log.warning("%s: %d items not recorded, the first: %s", self.path, len(self.errors), self.errors[0])

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the tick thread: collect ----------------------------------------------------------------------------------

    def _ticked(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is not None and self._statuses.tree is tree:
            self._collect(self._statuses.step(), world=self.tick % PATH_EVERY == 0)

    def _collect(self, changes: list[tuple[int, int]], world: bool) -> None:
        self.tick += 1
        context = self._robot[0]
        q = None
        driver = getattr(context, "driver", None)
        if driver is not None:
            try:
                q = np.array(driver.read_state().q, float)
            except Exception:  # a dead driver: the task's failure says why; the recording stops showing joints
                q = None
        new = []
        for key, value in list(py_trees.blackboard.Blackboard.storage.items()):
            if self._seen.get(key) != id(value):
                self._seen[key] = id(value)
                new.append((key, value))
        truth = {}
        scene = getattr(context, "world", None)
        if world and scene is not None and getattr(context, "live_camera", False):  # else a copy, not the truth
            truth = {name: scene.object_pose(name) for name in list(getattr(scene, "objects", {}))}
        self._queue.put((self.tick, time.time(), self._statuses.uids, changes, q, new, world, truth, self._robot))

    # ---- the worker: log -------------------------------------------------------------------------------------------

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._log(*item)
            except Exception as exc:  # one bad object must not end the recording
                self.errors.append(f"tick {item[0]}: {type(exc).__name__}: {exc}")
        try:
            self._flush_rows()
        except Exception as exc:
            self.errors.append(f"the last joint states: {type(exc).__name__}: {exc}")

    def _log(self, tick, stamp, uids, changes, q, new, world, truth, robot) -> None:
        rr, rec = self.rr, self.rec
        kinematics = robot[1]
        rec.set_time("tick", sequence=tick)
        rec.set_time("time", timestamp=stamp)
        for uid, status in changes:
            u = uids[uid - 1]
            rec.log(_entity(rr, "tree", u.name + ("_condition" if u.part else "")), rr.Scalars(status))
        if q is not None:
            self._rows.append((tick, stamp, q, kinematics.fk(q) if kinematics is not None else None))
        for key, value in new:
            self._object(key, value, kinematics)
        if world or len(self._rows) >= BATCH:
            self._flush_rows()
        if world and len(self._path) > 1:
            rec.log("world/tcp_path", rr.LineStrips3D([np.array(self._path)]))
        for name, T in truth.items():  # read in the tick thread: the world may be closed by now
            rec.log(_entity(rr, "world/truth", name), *_pose(rr, T))

    def _flush_rows(self) -> None:
        """The joint states and TCP poses since the last flush, as columns: one call per entity, not per tick."""
        rr, rows = self.rr, self._rows
        if not rows:
            return
        self._rows = []
        times = [
            rr.TimeColumn("tick", sequence=[r[0] for r in rows]),
            rr.TimeColumn("time", timestamp=[r[1] for r in rows]),
        ]
        q = np.array([r[2] for r in rows])
        joints = rr.Scalars.columns(scalars=q.reshape(-1)).partition([q.shape[1]] * len(q))
        self.rec.send_columns("robot/joints", times, joints)
        if all(r[3] is not None for r in rows):
            T = np.array([r[3] for r in rows])
            tcp = rr.Transform3D.columns(translation=T[:, :3, 3], mat3x3=T[:, :3, :3])
            self.rec.send_columns("world/tcp", times, tcp)
            if not self._path:
                self.rec.log("world/tcp", rr.TransformAxes3D(0.05), static=True)
            self._path += list(T[:, :3, 3])

    def _object(self, key: str, value: Any, kinematics) -> None:
        from qdgrasp.perception.detect import Detection
        from qdgrasp.perception.pose import PoseEstimate
        from qdgrasp.platforms.camera import Frame
        from qdgrasp.platforms.trajectory import JointTrajectory

        rr, rec = self.rr, self.rec
        if isinstance(value, Frame):
            h, w = value.depth.shape
            pinhole = rr.Pinhole(image_from_camera=np.asarray(value.K, float), width=w, height=h)
            rec.log("world/camera", _transform(rr, value.T_W_C), pinhole)
            if value.rgb is not None:
                rec.log("world/camera/rgb", rr.Image(np.asarray(value.rgb)))
            depth = np.nan_to_num(np.asarray(value.depth, np.float32), nan=0.0)
            rec.log("world/camera/depth", rr.DepthImage(depth, meter=1.0))
        elif isinstance(value, Detection):
            points = np.asarray(value.best.points, float)
            rec.log("world/detection", rr.Points3D(points, colors=[255, 160, 0], radii=0.002))
        elif isinstance(estimate := getattr(value, "estimate", value), PoseEstimate):  # a skill's record holding one
            self._hypotheses(estimate.poses)
        elif key.endswith("hypotheses") and isinstance(value, np.ndarray) and value.ndim == 3:
            self._hypotheses(value)
        elif kinematics is not None and (segments := _segments(value, JointTrajectory)):
            q = np.concatenate([segment.q for segment in segments])
            rec.log("world/plan", rr.LineStrips3D([kinematics.fk(q)[:, :3, 3]], colors=[0, 200, 255]))

    def _hypotheses(self, poses: np.ndarray) -> None:
        for i, T in enumerate(np.asarray(poses, float)):
            self.rec.log(f"world/hypotheses/{i}", *_pose(self.rr, T, 0.06 if i else 0.1))


def replay_to_rrd(run: str | os.PathLike, out: str | os.PathLike) -> int:
    """A finished run's tick logs (a run folder, or one ``taskN_ticks.jsonl``) as a recording: node statuses,
    4x4 poses and numbers from the blackboard changes, the saved camera frames, the true final poses of
    ``report.json``. Returns the number of ticks recorded."""
    rr = _rerun()
    run, out = Path(run), Path(out)
    if out.suffix != ".rrd":
        raise QDGraspError(f"{out}: name a Rerun recording *.rrd")
    folder = run if run.is_dir() else run.parent
    logs = task_logs(run)
    report = json.loads((folder / "report.json").read_text()) if (folder / "report.json").exists() else {}
    results = {Path(r.get("log", "")).name: r for r in report.get("results", [])}
    rec = rr.RecordingStream(APPLICATION)
    rec.save(str(out))
    tick = 0
    for log in logs:
        _, uids = load_tree(tree_record(log))
        last = 0.0
        for record, changes in steps(read_log(log), uids):
            tick += 1
            last = record.get("time", last)
            rec.set_time("tick", sequence=tick)
            rec.set_time("time", timestamp=last)
            for uid, status in changes:
                u = uids[uid - 1]
                rec.log(_entity(rr, "tree", u.name + ("_condition" if u.part else "")), rr.Scalars(status))
            for key, value in record.get("blackboard", {}).items():
                if key.endswith("hypotheses") and isinstance(value, list) and value and all(map(_is_pose, value)):
                    for i, T in enumerate(value):
                        rec.log(f"world/hypotheses/{i}", *_pose(rr, T, 0.06 if i else 0.1))
                elif _is_pose(value):
                    rec.log(_entity(rr, "blackboard", key), *_pose(rr, value))
                elif isinstance(value, int | float) and not isinstance(value, bool):
                    rec.log(_entity(rr, "blackboard", key), rr.Scalars(float(value)))
        for name, T in results.get(log.name, {}).get("final_poses", {}).items():
            rec.log(_entity(rr, "world/truth", name), *_pose(rr, T))
    for png in sorted(folder.glob("frame_*.png")):
        rec.log(
            _entity(rr, "world/camera/saved", png.stem),
            rr.Image(np.asarray(Image.open(png).convert("RGB"))),
            static=True,
        )
    rec.flush()
    rec.disconnect()
    return tick


def _segments(value: Any, kind: type) -> list:
    """The joint trajectories a plan is made of, in order: the ``kind`` fields of a dataclass (a skill's plan, e.g.
    the grasp skill's approach, reach, lift), so the monitor draws any skill's plan without importing the skill."""
    if not dataclasses.is_dataclass(value) or isinstance(value, type):
        return []
    return [v for f in dataclasses.fields(value) if isinstance(v := getattr(value, f.name), kind)]
