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

The recorder reads the blackboard after each tick and logs an object only when the key holds a new one, so a tick
costs a status pass, one joint-state read and a few log calls; images go out only when a new frame arrives.
"""

from __future__ import annotations

import json
import os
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

APPLICATION = "qdgrasp"
PATH_EVERY = 10  # ticks between updates of the (growing) TCP path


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
    context (``SkillContext``); a tree without one records its statuses only."""

    def __init__(self, path: str | os.PathLike):
        self.rr = _rerun()
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise QDGraspError(f"{self.path}: name a Rerun recording *.rrd")
        self.rec = self.rr.RecordingStream(APPLICATION)
        self.rec.save(str(self.path))
        self.tick = 0
        self._statuses: TreeStatuses | None = None
        self._seen: dict[str, int] = {}  # blackboard key -> id() of the object last logged
        self._context = None
        self._kinematics = None
        self._path: list[np.ndarray] = []

    def attach(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec) -> None:
        self._statuses = TreeStatuses(tree, spec)
        self._statuses.attach()
        self._seen = {}
        self._context = next((n.context for n in tree.root.iterate() if getattr(n, "context", None)), None)
        platform = getattr(self._context, "platform", None)
        self._kinematics = platform.kinematics() if platform is not None else None
        tree.add_post_tick_handler(self._ticked)
        self._stamp()
        self._log_statuses([(u, 0) for u in range(1, len(self._statuses.uids) + 1)])  # every node starts idle

    def detach(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is None or self._statuses.tree is not tree:
            return
        self._stamp()
        self._log_statuses(self._statuses.detach())
        self._world()
        if self._ticked in tree.post_tick_handlers:
            tree.post_tick_handlers.remove(self._ticked)
        self._statuses = None

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- per tick --------------------------------------------------------------------------------------------------

    def _stamp(self) -> None:
        self.tick += 1
        self.rec.set_time("tick", sequence=self.tick)
        self.rec.set_time("time", timestamp=time.time())

    def _ticked(self, tree: py_trees.trees.BehaviourTree) -> None:
        if self._statuses is None or self._statuses.tree is not tree:
            return
        self._stamp()
        self._log_statuses(self._statuses.step())
        self._robot()
        self._blackboard()
        if self.tick % PATH_EVERY == 0:
            self._world()

    def _log_statuses(self, changes: list[tuple[int, int]]) -> None:
        uids = self._statuses.uids
        for uid, status in changes:
            u = uids[uid - 1]
            self.rec.log(_entity(self.rr, "tree", u.name + ("_condition" if u.part else "")), self.rr.Scalars(status))

    def _robot(self) -> None:
        driver = getattr(self._context, "driver", None)
        if driver is None:
            return
        try:
            q = np.asarray(driver.read_state().q, float)
        except Exception:  # a dead driver: the task's failure says why; the recording just stops showing joints
            return
        self.rec.log("robot/joints", self.rr.Scalars(q))
        if self._kinematics is not None:
            T = self._kinematics.fk(q)
            self.rec.log("world/tcp", *_pose(self.rr, T, 0.05))
            self._path.append(T[:3, 3].copy())

    def _world(self) -> None:
        if len(self._path) > 1:
            self.rec.log("world/tcp_path", self.rr.LineStrips3D([np.array(self._path)]))
        context = self._context
        world = getattr(context, "world", None)
        if world is None or not getattr(context, "live_camera", False):
            return  # behind a sim-server the world here is a copy: not the truth
        for name in list(getattr(world, "objects", {})):
            pose = world.object_pose(name)
            self.rec.log(_entity(self.rr, "world/truth", name), *_pose(self.rr, pose))

    def _blackboard(self) -> None:
        from qdgrasp.perception.camera import Frame
        from qdgrasp.perception.detect import Detection
        from qdgrasp.perception.pose import PoseEstimate
        from qdgrasp.skills.grasp.execution import GraspPlan

        for key, value in list(py_trees.blackboard.Blackboard.storage.items()):
            if self._seen.get(key) == id(value):
                continue
            self._seen[key] = id(value)
            if isinstance(value, Frame):
                self._frame(value)
            elif isinstance(value, Detection):
                points = np.asarray(value.best.points, float)
                self.rec.log("world/detection", self.rr.Points3D(points, colors=[255, 160, 0], radii=0.002))
            elif isinstance(value, PoseEstimate):
                self._hypotheses(value.poses)
            elif key.endswith("hypotheses") and isinstance(value, np.ndarray) and value.ndim == 3:
                self._hypotheses(value)
            elif isinstance(value, GraspPlan) and self._kinematics is not None:
                q = np.concatenate([segment.q for segment in (value.approach, value.reach, value.lift)])
                tcp = self._kinematics.fk(q)[:, :3, 3]
                self.rec.log("world/plan", self.rr.LineStrips3D([tcp], colors=[0, 200, 255]))

    def _frame(self, frame) -> None:
        h, w = frame.depth.shape
        pinhole = self.rr.Pinhole(image_from_camera=np.asarray(frame.K, float), width=w, height=h)
        self.rec.log("world/camera", _transform(self.rr, frame.T_W_C), pinhole)
        if frame.rgb is not None:
            self.rec.log("world/camera/rgb", self.rr.Image(np.asarray(frame.rgb)))
        depth = np.nan_to_num(np.asarray(frame.depth, np.float32), nan=0.0)
        self.rec.log("world/camera/depth", self.rr.DepthImage(depth, meter=1.0))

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
