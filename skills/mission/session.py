"""Everything a mission opens, and closes again: the world (in this process or a sim-server child), the driver, the
camera, and the objects at their poses. Random object poses are ones the platform's repertoire can reach."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qdgrasp.errors import QDGraspError
from qdgrasp.objects import load_object
from qdgrasp.platforms import Platform, load_platform
from qdgrasp.skills.context import SkillContext
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
from qdgrasp.skills.grasp.feasible import adapt_to_hypotheses, feasible_at
from qdgrasp.skills.grasp.repertoire import find_repertoire
from qdgrasp.skills.grasp.scene import OBJECT, collision_scene
from qdgrasp.skills.mission.schema import Conveyor, Mission
from qdgrasp.skills.mission.stop import StopRequest

REACH_X, REACH_Y = 0.12, 0.15  # m around the repertoire's training pose where random poses are drawn
MIN_FEASIBLE = 5  # repertoire trajectories that must be feasible at a random pose for it to count as reachable
LIFTED = 0.03  # m above its placed height: held, by a sim-server's poses (grasp trees lift by 0.1 m or more)


@dataclass
class Session:
    """What a mission opened; a context manager: leaving it, however (an exception, a signal, a timeout), halts the
    robot, stops the driver's streaming, closes the worlds and ends the sim-server child, in that order."""

    platform: Platform
    context: SkillContext | None
    objects: dict[str, np.ndarray]  # name -> T_W_O placed (ground truth at start)
    world: object | None = None  # the simulated world in this process (kind sim: the robot's and the camera's)
    server: object | None = None
    scene: object | None = None  # a sim-server's object poses as it publishes them (ground truth behind one)
    _closers: list = field(default_factory=list)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close everything opened, last first; idempotent."""
        while self._closers:
            close = self._closers.pop()
            with contextlib.suppress(Exception):  # best effort: one failure must not keep the others open
                close()

    def object_pose(self, name: str) -> np.ndarray | None:
        """Simulation ground truth: the object's pose now (None without a simulation to ask)."""
        if self.scene is not None:
            return self.scene.pose(name)
        if self.world is None or self.server is not None:
            return None
        return self.world.object_pose(name)

    def object_held(self, name: str) -> bool | None:
        """Simulation ground truth: in this process, the object touches the robot and not the table; behind a
        sim-server (its poses only), the object is ``LIFTED`` above where it was placed. None without a simulation."""
        if self.scene is not None:
            T, start = self.scene.pose(name), self.objects.get(name)
            return None if T is None or start is None else bool(T[2, 3] > start[2, 3] + LIFTED)
        w = self.world
        if w is None or self.server is not None:
            return None
        body = w.object_body(name)
        return bool(w.contacts(w.robot, body)) and not w.contacts(body, w.table)


def reachable_pose(
    platform: Platform,
    obj_name: str,
    rng: np.random.Generator,
    tries: int = 60,
    stop: StopRequest | None = None,
    then: Sequence[Sequence[float]] = (),
    face: int | None = None,
) -> np.ndarray:
    """A random resting pose near the repertoire's training pose at which some of its trajectories are feasible;
    ``then``: world xy offsets (m) at which the object, moved by them, must be reachable too (a conveyor's line that
    stays in the robot's reach); ``face``: the object on that stable face, reachable by that face's repertoire."""
    from qdgrasp.objects import rest_pose

    rep = find_repertoire(platform, obj_name, face)
    obj = load_object(obj_name)
    stance = rep.meta.get("stance", "mesh")
    filt = FeasibilityFilter(platform, collision_scene(platform, 0.0, obj_name, rep.T_W_Osim), object_body=OBJECT)
    for _ in range(tries):
        if stop is not None:
            stop.check(f"the search for a pose of {obj_name}")
        xy = rep.T_W_Osim[:2, 3] + rng.uniform([-REACH_X, -REACH_Y], [REACH_X, REACH_Y])
        base_yaw = np.arctan2(rep.T_W_Osim[1, 0], rep.T_W_Osim[0, 0])
        T = rest_pose(obj, xy=tuple(xy), yaw=float(base_yaw + rng.uniform(-np.pi, np.pi)), stance=stance, face=face)
        # as Adapt does: the pose's symmetric twin nearest the training pose (a box on face 1 may lie on the twin
        # of the side it was trained on)
        at = (adapt_to_hypotheses(rep, P[None]) for P in _moved(T, then))
        if all(sum(v.feasible for v in feasible_at(filt, rep, A)[0]) >= MIN_FEASIBLE for A in at):
            return T
    also = f" (and after moves by {[list(np.round(d, 3)) for d in then]} m)" if len(then) else ""
    raise QDGraspError(f"no reachable pose for {obj_name}{also} found in {tries} tries around the training pose")


def _moved(T: np.ndarray, offsets: Sequence[Sequence[float]]) -> Iterator[np.ndarray]:
    """``T``, then ``T`` translated by each world xy offset."""
    yield T
    for d in offsets:
        P = T.copy()
        P[:2, 3] += np.asarray(d, float)
        yield P


def mission_endpoints(platform: Platform, world) -> Platform:
    """The endpoints of the mission's driver, and of its sim-server: private ones for a sim-server (so that it never
    meets another robot), with the mission's ``lcm_url``/``can_*`` on top. One platform for both sides."""
    timeout = world.status_timeout
    if world.kind == "sim-server":
        from qdgrasp.sim.process import SHARED_HOST_STATUS_TIMEOUT, private_endpoints

        platform = private_endpoints(platform)
        timeout = timeout or SHARED_HOST_STATUS_TIMEOUT
    return platform.with_endpoints(
        lcm_url=world.lcm_url,
        can_channel=world.can_channel,
        can_interface=world.can_interface,
        allow_network=world.allow_network or None,  # the links refuse a ttl > 0 unless allowed
        status_timeout=timeout,
    )


def robot_world(platform: Platform, camera: str) -> dict:
    """A ``world: robot`` section pointed at ``platform``'s endpoints, those a sim-server started with it serves,
    with frames from the ``lcm`` camera source: the hardware configuration, the robot side simulated on this machine
    (so its statuses are allowed ``SHARED_HOST_STATUS_TIMEOUT``, as for ``world: sim-server``)."""
    from qdgrasp.sim.process import SHARED_HOST_STATUS_TIMEOUT

    world = {
        "kind": "robot",
        "camera": camera,
        "camera_source": {"kind": "lcm"},
        "status_timeout": SHARED_HOST_STATUS_TIMEOUT,
    }
    for t in platform.config.driver.transports.values():
        if t.kind == "lcm":
            world["lcm_url"] = t.url
        else:
            world["can_channel"], world["can_interface"] = t.channel, t.interface
    return world


def open_session(
    mission: Mission,
    gui: bool = False,
    seed: int = 0,
    artefacts: Path | None = None,
    detector=None,
    stop: StopRequest | None = None,
) -> Session:
    """Open the mission's world, robot and camera; use as ``with open_session(...) as session``. A failure or a stop
    request (``stop``, checked between the steps: MissionStopped) part-way closes what was opened before raising."""
    stop = stop or StopRequest()
    stop.check("session setup")
    platform = load_platform(mission.platform)
    w = mission.world
    camera = w.camera or next(iter(platform.config.cameras), None)
    if camera is None:
        raise QDGraspError(f"platform '{platform.name}' has no camera: perception needs one (platform.yaml cameras)")
    if camera not in platform.config.cameras:
        raise QDGraspError(
            f"mission world.camera '{camera}': platform '{platform.name}' has cameras {sorted(platform.config.cameras)}"
        )
    source = camera_source_kind(mission)  # checked before anything connects: a robot held by a session that cannot see
    session = Session(platform, None, {})
    try:
        _open(session, mission, gui, seed, artefacts, detector, stop, camera, source)
    except BaseException:
        session.close()
        raise
    return session


def camera_source_kind(mission: Mission) -> str:
    """Where the mission's frames come from: its ``world.camera_source``, else the world's own camera (rendered in
    this process for ``sim``, the sim-server's live cameras over LCM for ``sim-server``); a robot must say."""
    w = mission.world
    if w.camera_source is not None:
        if w.camera_source.kind == "sim" and w.kind != "sim":
            raise QDGraspError(
                f"world.camera_source 'sim' renders this process's simulation: world kind {w.kind!r} has none"
            )
        return w.camera_source.kind
    if w.kind == "robot":
        raise QDGraspError(
            "world kind 'robot' needs world.camera_source: lcm (a camera process publishing drake lcmt_image_array), "
            "realsense (a RealSense on this host) or recorded (a run's frames)"
        )
    return "sim" if w.kind == "sim" else "lcm"


def open_camera(platform: Platform, mission: Mission, camera: str, kind: str, world=None):
    """The mission's frame source of ``kind`` for the platform's camera ``camera`` (its intrinsics and ``T_W_C``),
    passing only fresh frames (``perception.freshness``: the camera's limits; a mission's ``stale`` for lcm)."""
    from qdgrasp.perception.freshness import fresh
    from qdgrasp.perception.lcm_camera import STALE, WAIT

    src, cam = mission.world.camera_source, platform.config.cameras[camera]
    frames = _frame_source(platform, mission, camera, kind, world)
    if kind == "lcm":
        return fresh(frames, cam, camera, max_age=src.stale if src else STALE, first_timeout=WAIT)
    return fresh(frames, cam, camera, rate=src.fps if kind == "realsense" else None)


def _frame_source(platform: Platform, mission: Mission, camera: str, kind: str, world):
    src, w = mission.world.camera_source, mission.world
    if kind == "sim":
        from qdgrasp.sim.camera import SimCamera

        return SimCamera(world, camera)
    if kind == "lcm":
        from qdgrasp.perception.lcm_camera import LcmCamera
        from qdgrasp.platforms.transports.images import image_url

        url = (src and src.url) or image_url(platform)
        stale = src.stale if src else 2.0
        return LcmCamera(
            platform, camera, url, channel_name=src and src.channel, stale=stale, allow_network=w.allow_network
        )
    if kind == "realsense":
        from qdgrasp.perception.realsense import RealSenseCamera

        cam = platform.config.cameras[camera]
        return RealSenseCamera(cam.pose(), serial=src.serial, width=cam.width, height=cam.height, fps=src.fps)
    from qdgrasp.perception.recorded import RecordedCamera

    if not src.path:
        raise QDGraspError("world.camera_source 'recorded' needs a path: the folder a run's frames were recorded to")
    return RecordedCamera(Path(src.path))


def _open(
    session: Session, mission: Mission, gui, seed, artefacts, detector, stop: StopRequest, camera, source
) -> None:
    from qdgrasp.objects import rest_pose
    from qdgrasp.sim.world import World

    platform, w, closers = session.platform, mission.world, session._closers
    rng = np.random.default_rng(seed)
    poses = {}
    for o in w.objects:
        if o.pose == "random":
            then = o.motion.offsets() if isinstance(o.motion, Conveyor) else ()
            poses[o.name] = reachable_pose(platform, o.name, rng, stop=stop, then=then, face=o.face)
        else:
            x, y, yaw = o.pose
            poses[o.name] = rest_pose(load_object(o.name), xy=(x, y), yaw=yaw, face=o.face)
    stop.check("session setup")
    if w.kind == "sim":
        from qdgrasp.sim.sim_driver import SimDriver

        world = World(platform, gui=gui, seed=seed)
        closers.append(world.close)
        for name, T in poses.items():
            world.add_object(name, T, key=name)
        world.step(120)
        poses = {name: world.object_pose(name) for name in poses}
        for o in w.objects:  # scripted object motion (moving-object scenarios), from the settled pose
            if o.motion is not None:
                world.drive_object(o.name, o.motion.path(rng))
        moving = any(o.motion is not None for o in w.objects)  # a moving object runs on the clock the camera sees
        driver = SimDriver(platform, world=world, realtime=gui or w.realtime or moving)
    else:
        platform = mission_endpoints(platform, w)
        world = None
        if w.kind == "sim-server":
            from qdgrasp.platforms.transports.images import SceneListener, scene_url
            from qdgrasp.sim.process import SimServerProcess

            server = SimServerProcess(platform, objects=poses, cameras=[camera] if source == "lcm" else None)
            closers.append(server.stop)
            session.server = server
            try:
                server.start(cancelled=stop.is_set)
            except QDGraspError:
                stop.check("the sim-server's start")
                raise
            if source == "lcm":
                session.scene = SceneListener(scene_url(platform))
                closers.append(session.scene.close)
        driver = platform.driver_class()(platform)
    session.platform, session.objects, session.world = platform, poses, world
    stop.check("session setup")
    closers.append(driver.close)  # closing cancels a motion and stops the streaming
    driver.connect()
    stop.check("the driver's connection")
    frames = open_camera(platform, mission, camera, source, world)
    closers.append(frames.close)
    context = SkillContext(platform, driver, frames, world=world, artefacts=artefacts)
    context.live_camera = source != "recorded"  # a recording does not show what the robot does now
    if detector is not None:
        context.detector = detector
    session.context = context
