"""The mission executive: open the mission's world, run each task's tree to its end (or its timeout), log every
tick, stop the robot safely on a halt, and report per task and in a summary table.

    report = Executive(load_mission("missions/demo.yaml")[0]).run()
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import py_trees
from py_trees.common import Status

from qdgrasp.errors import ConfigError, DriverError, QDGraspError
from qdgrasp.skills.mission.check import check_mission
from qdgrasp.skills.mission.deadline import Deadline
from qdgrasp.skills.mission.report import placement_error
from qdgrasp.skills.mission.report import table as report_table
from qdgrasp.skills.mission.schema import Mission, _resolve_tree
from qdgrasp.skills.mission.session import Session, open_session
from qdgrasp.skills.mission.stop import MissionStopped, StopRequest
from qdgrasp.skills.monitor.btlog import save_tree
from qdgrasp.skills.tree import TickLogger, build, load_tree

TICK_PERIOD = 0.02  # s between ticks: behaviours work in threads, the tree only polls them


@dataclass
class TaskResult:
    task: str
    tree: str
    status: str  # SUCCESS, FAILURE, TIMEOUT, HALTED
    reason: str  # the failure code, or ""
    message: str
    seconds: float
    ticks: int
    stages: dict[str, float] = field(default_factory=dict)  # behaviour kind -> seconds RUNNING
    held: bool | None = None  # simulation ground truth at the end: an object in the hand, off the table
    failures: list[dict] = field(default_factory=list)  # every reason recorded on the way (retried ones too)
    moved: float = 0.0  # rad: largest joint displacement between the task's start and end
    moving_after_stop: bool | None = None  # after a halt or timeout: was a motion still running? (must be False)
    tick_ms: float = 0.0  # mean time of one tree tick (the tree's own overhead: the work runs in threads)
    final_poses: dict[str, list] = field(default_factory=dict)  # simulation ground truth: objects' T_W_O at the end
    log: str = ""
    placement_error: float | None = None  # m: the placed object's distance from its target (sim truth)

    @property
    def ok(self) -> bool:
        return self.status == "SUCCESS"


@dataclass
class MissionReport:
    mission: str
    platform: str
    results: list[TaskResult]
    run_dir: str
    seconds: float
    setup_seconds: float = 0.0
    stopped: str = ""  # why the mission ended before its tasks did: a signal, a halt, an error ("" if it did not)
    signal: int | None = None  # the signal that stopped it, if one did

    @property
    def ok(self) -> bool:
        return not self.stopped and all(r.ok for r in self.results)

    def table(self) -> str:
        return report_table(self.results)


class Executive:
    """Runs a mission: ``run()`` returns a MissionReport (and writes runs/<mission>-<time>-s<seed>[-k]/).

    ``run()`` first checks the mission's names (objects, camera, repertoires: ``check_mission``, the one check, located
    by line in ``path``, the mission's file, when there is one) before the world opens. Every way out of ``run()``
    (the end, an error, SIGINT/SIGTERM, ``halt()``) closes the session and writes report.json with the reason; a stop
    requested before the first motion means no motion."""

    def __init__(
        self,
        mission: Mission,
        name: str = "mission",
        *,
        folder: Path | None = None,
        gui: bool = False,
        seed: int = 0,
        runs: Path | str = "runs",
        progress=print,
        detector=None,
        stop: StopRequest | None = None,
        monitors=(),
        path: Path | None = None,
    ):
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0 (got {seed!r})")
        self.mission, self.name, self.path = mission, name, path
        self.folder = folder or (path.parent if path is not None else Path.cwd())
        self.detector = detector  # another detection backend (qdgrasp.perception.detect.Detector)
        self.gui, self.seed, self.progress = gui, int(seed), progress
        self.runs = Path(runs)
        self.run_dir: Path | None = None  # made by run(), unique per run
        self.stop = stop or StopRequest()  # SIGINT, SIGTERM and halt() all set it
        self.session: Session | None = None
        self.monitors = list(monitors)  # live views (qdgrasp.skills.monitor): attach(tree, spec), detach(tree)

    def halt(self) -> None:
        """Stop the running task (its motion is cancelled) and the mission; safe from any thread."""
        self.stop.set("halted")

    def run(self) -> MissionReport:
        start = time.perf_counter()
        self.run_dir = make_run_dir(self.runs, f"{self.name}-{time.strftime('%Y%m%d-%H%M%S')}-s{self.seed}")
        installed = self.stop.install()
        results: list[TaskResult] = []
        stopped, setup = "", 0.0
        try:
            check_mission(self.mission, self.path)  # every unknown name at once, before the world opens
            self.progress(f"{self.name}: opening the {self.mission.world.kind} world for {self.mission.platform}")
            with open_session(
                self.mission,
                gui=self.gui,
                seed=self.seed,
                artefacts=self.run_dir,
                detector=self.detector,
                stop=self.stop,
            ) as self.session:
                setup = time.perf_counter() - start
                for o, T in self.session.objects.items():
                    self.progress(f"  {o} at x {T[0, 3]:.3f}, y {T[1, 3]:.3f} m")
                for i, task in enumerate(self.mission.tasks):
                    label = task.name or f"{i + 1}:{task.tree}"
                    result = self._run_task(label, task, i)
                    results.append(result)
                    why = f" ({result.reason}: {result.message})" if not result.ok else ""
                    self.progress(f"  task {label}: {result.status}{why} in {result.seconds:.1f} s")
                    if result.status == "HALTED" or (not result.ok and task.on_failure == "abort"):
                        break
            if self.stop.is_set():
                stopped = f"{self.stop.reason}: the mission was halted"
        except MissionStopped as exc:
            stopped = str(exc)
        except BaseException as exc:
            stopped = f"error: {exc}" if isinstance(exc, QDGraspError) else f"{type(exc).__name__}: {exc}"
            raise
        finally:
            if installed:
                self.stop.restore()
            report = MissionReport(
                self.name,
                self.mission.platform,
                results,
                str(self.run_dir),
                time.perf_counter() - start,
                setup,
                stopped,
                self.stop.signum,
            )
            (self.run_dir / "report.json").write_text(
                json.dumps({**asdict(report), "ok": report.ok}, indent=2, default=str)
            )
        return report

    def _run_task(self, label: str, task, index: int) -> TaskResult:
        spec = load_tree(_resolve_tree(task.tree, self.folder), task.params)
        root = build(spec, self.session.context)
        tree = py_trees.trees.BehaviourTree(root)
        py_trees.blackboard.Blackboard.clear()
        tree.setup(context=self.session.context)
        log_path = self.run_dir / f"task{index + 1}_ticks.jsonl"
        save_tree(spec, self.run_dir / f"task{index + 1}_tree.json")  # the uids a .btlog needs (monitor.btlog)
        for monitor in self.monitors:
            monitor.attach(tree, spec)
        start = time.perf_counter()
        deadline = Deadline(task.timeout)  # idle-machine seconds, stretched while the machine is busy
        driver = self.session.context.driver
        try:
            q_start = driver.read_state().q
        except DriverError:  # the tree still runs: its leaves fail with driver_fault, the code the retries act on
            q_start = None
        moving_after_stop = None
        stages: dict[str, float] = {}
        running: dict[str, float] = {}
        status, ticks, tick_time = "FAILURE", 0, 0.0
        with TickLogger(log_path).attach(tree) as logger:
            while True:
                # a stop is looked at before each tick: one requested before the first tick starts nothing
                if self.stop.is_set() or deadline.expired():
                    status = "HALTED" if self.stop.is_set() else "TIMEOUT"
                    root.stop(Status.INVALID)  # halts the running leaves: their cancel() stops the robot
                    driver.stop()
                    moving_after_stop = _still_moving(driver)
                    logger.record(tree)  # the halted states, outside any tick
                    break
                t_tick = time.perf_counter()
                tree.tick()
                tick_time += time.perf_counter() - t_tick
                ticks += 1
                _stage_times(root, running, stages)
                if root.status in (Status.SUCCESS, Status.FAILURE):
                    status = root.status.name
                    break
                time.sleep(TICK_PERIOD)
        for monitor in self.monitors:
            monitor.detach(tree)  # the final (halted) states
        failure = _blackboard("/failure") if status != "SUCCESS" else None
        failures = list(_blackboard("/failures") or [])
        try:
            moved = float(abs(driver.read_state().q - q_start).max())
        except Exception:  # a dead driver: the reason is already in the failure
            moved = float("nan")
        reason = {"TIMEOUT": "timeout", "HALTED": "halted"}.get(status, failure["code"] if failure else "")
        message = (failure or {}).get("message", "") if status == "FAILURE" else status.lower()
        if status == "HALTED":
            message = f"halted ({self.stop.reason})"
        truth = [self.session.object_held(o) for o in self.session.objects]
        held = None if not truth or None in truth else any(truth)
        poses = {o: self.session.object_pose(o) for o in self.session.objects}
        final = {o: np.round(T, 4).tolist() for o, T in poses.items() if T is not None}
        return TaskResult(
            label,
            task.tree,
            status,
            reason if status != "SUCCESS" else "",
            message if status != "SUCCESS" else "",
            time.perf_counter() - start,
            ticks,
            {k: round(v, 3) for k, v in stages.items()},
            held,
            failures,
            moved,
            moving_after_stop,
            1e3 * tick_time / max(ticks, 1),
            final,
            str(log_path),
            placement_error(task.params, final),
        )


def _stage_times(root, running: dict[str, float], stages: dict[str, float]) -> None:
    """Accumulate, per behaviour kind, the time its leaves spent RUNNING (the per-stage breakdown)."""
    now = time.perf_counter()
    for node in root.iterate():
        if node.children:
            continue
        kind = node.kind() if hasattr(node, "kind") else type(node).__name__
        key = node.name
        if node.status == Status.RUNNING and key not in running:
            running[key] = now
        elif node.status != Status.RUNNING and key in running:
            stages[kind] = stages.get(kind, 0.0) + now - running.pop(key)


def _still_moving(driver, wait: float = 1.0) -> bool:
    """After a stop: whether the driver still executes a motion ``wait`` seconds later."""
    deadline = time.perf_counter() + wait
    while driver.moving and time.perf_counter() < deadline:
        time.sleep(0.01)
    return driver.moving


def _blackboard(key: str):
    storage = py_trees.blackboard.Blackboard.storage
    return storage.get(key)


def make_run_dir(runs: Path, base: str) -> Path:
    """A new folder ``runs/base`` (``base-2``, ``base-3``... when taken: two missions started in the same second with
    the same seed never share one). ConfigError when ``runs`` cannot be written."""
    try:
        runs.mkdir(parents=True, exist_ok=True)
        for k in range(1, 1000):
            path = runs / (base if k == 1 else f"{base}-{k}")
            try:
                path.mkdir(exist_ok=False)
                return path
            except FileExistsError:
                continue
    except OSError as exc:
        raise ConfigError(f"runs folder {runs}: cannot create a run directory there ({exc.strerror or exc})") from None
    raise ConfigError(f"runs folder {runs}: 999 runs named {base} already")
