"""Both ends of each joint-level protocol: the driver's client and the robot side's server.

A client receives joint states and sends joint targets; a server receives targets and sends states. The same
classes run in the drivers and in ``qdgrasp sim-server``, so a test of one against the other tests the real bytes.

- ``drake_panda`` (LCM): drake's lcmt_panda_command / lcmt_panda_status, position control.
- ``joint`` (LCM): qdgrasp_lcm.lcmt_joint_command / lcmt_joint_status.
- ``sih`` (CAN): the SIH hand frames of ``sih_can``.

Protocols are names of ``registry.PROTOCOLS``: another package adds one (its config model and both ends, each a
``Link``) through the ``qdgrasp.transports`` entry-point group, and ``open_link`` opens it like these.

Every client checks that its statuses come from one robot (``source.StatusGuard``, latched on connect) and says
what is wrong with its link in ``trouble()``; every socket is opened host-only unless allowed (``network``).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms.config import CanTransport, LcmTransport
from qdgrasp.platforms.registry import PROTOCOLS, load_ref
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_command, lcmt_panda_status
from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_command, lcmt_joint_fault, lcmt_joint_status
from qdgrasp.platforms.transports.network import can_bus_kwargs, seal_can_socket
from qdgrasp.platforms.transports.source import StatusGuard

MODE_IDLE, MODE_MOVE, MODE_FAULT = 1, 2, 4
#: a receive thread this far behind (s) counts as stuck: ages are judged on what it handled (see ``Link.silence``)
RECEIVER_LAG_LIMIT = 1.0
#: the robot side holds the arm when no command came for this long (s): the sim-server's watchdog; a driver whose
#: own command stream paused this long has let the arm stop, and must not resume the trajectory further on
COMMAND_TIMEOUT = 0.1
_DRAKE_FAULT_MODES = {0: "other", 3: "guiding", 4: "reflex", 5: "user stopped", 6: "automatic error recovery"}


@dataclass
class JointSample:
    """A received joint state (client side) or joint target (server side), stamped with time.monotonic()."""

    q: np.ndarray
    dq: np.ndarray
    stamp: float
    healthy: bool = True
    message: str = ""


def _utime() -> int:
    return int(time.time() * 1e6)


class Link:
    """What both ends of every protocol share: the latest sample, the one-robot guard, ``trouble()``. A subclass
    is built as ``cls(config, n, lower, upper)`` and adds ``send(q, dq)`` (client) or ``publish(q, dq, q_des, dq_des,
    moving, healthy, **_)`` (server), ``close()`` and a ``where`` string naming its endpoint."""

    #: statuses per second a robot of this protocol sends at most (clients: a second publisher doubles it)
    STATUS_RATE = 1000.0
    #: kept by the receive thread: the last moment every message that had arrived was handled
    caught_up: float

    def __init__(self, n: int):
        self.n = n
        self.latest: JointSample | None = None
        self.rejected: Counter[str] = Counter()
        self.guard: StatusGuard | None = None  # clients only: one robot per status stream (``guard_with``)
        self._accepting = threading.Lock()  # a status is admitted whole, before or after the guard is installed
        self._report: tuple[str, float] | None = None  # the robot's last fault report and when it came
        t0 = time.monotonic()
        #: servers: the robot's own clock, s since it started (a simulator sets its simulated clock)
        self.clock: Callable[[], float] = lambda: time.monotonic() - t0

    def _robot_utime(self) -> int:
        """The robot's own clock (us since it started, like libfranka's robot time): distinct per robot."""
        return int(self.clock() * 1e6) + 1

    @property
    def fault(self) -> str | None:
        """Why this link's status stream was refused for good (a second source); None while it is one robot."""
        return None if self.guard is None else self.guard.fault

    @property
    def came_back(self) -> str:
        """How the robot side showed it had come back (a restart): the silence and its clock's step."""
        return "" if self.guard is None else self.guard.came_back

    @property
    def epoch(self) -> int:
        """Counts the sources latched: it changes when the robot side comes back after silence (a restart)."""
        return 0 if self.guard is None else self.guard.epoch

    def guard_with(self, guard: StatusGuard) -> None:
        """Judge every status from now on by ``guard``, and forget what came before it (the receive thread runs
        from construction: a status it admitted unguarded would be a state no guard saw, and the guard's first
        status would then count as a restart of the robot side)."""
        with self._accepting:
            self.guard, self.latest, self._report = guard, None, None

    def _accept(self, sample: JointSample, robot_time: float | None = None) -> bool:
        if sample.q.shape != (self.n,) or not np.all(np.isfinite(sample.q)):
            return False
        with self._accepting:
            if self.guard is not None and self.guard.check(robot_time, sample.q, sample.stamp) is not None:
                return False
            if not sample.healthy:
                self._report = (sample.message, sample.stamp)
            self.latest = sample
        return True

    def silence(self, now: float) -> float:
        """How long the robot is known to have been silent: the newest status's age at the last moment the receive
        thread had handled everything that had arrived. A receive thread kept from running (the GIL, the OS) knows
        nothing newer, so its backlog is no silence of the robot; one stuck beyond ``RECEIVER_LAG_LIMIT`` is judged
        on what it handled (then the process itself cannot see the robot)."""
        stamp = self.latest.stamp
        upto = now if now - self.caught_up > RECEIVER_LAG_LIMIT else min(now, self.caught_up)
        return max(0.0, upto - stamp)

    def trouble(self, now: float, timeout: float, starved: bool = False) -> str:
        """'' while the status is fresh, from one robot and healthy; else why not. ``starved``: this process was
        not scheduled for a while, so an old status says nothing about the robot yet (ages are not judged)."""
        if self.fault is not None:
            return self.fault
        a = self.latest
        if a is None or (not starved and self.silence(now) > timeout):
            age = "none" if a is None else f"{self.silence(now) * 1e3:.0f} ms old"
            return f"status lost ({age}, limit {timeout * 1e3:.0f} ms)"
        if not a.healthy:
            return a.message
        if self._report is not None and now - self._report[1] <= min(timeout, 1.0):
            return self._report[0]  # one fault report counts for a status timeout, even if the next says healthy
        return ""


# -- LCM ------------------------------------------------------------------------------------------------------------
class _LcmLink(Link):
    def __init__(self, cfg: LcmTransport, n: int, lower=None, upper=None):
        super().__init__(n)
        self.cfg = cfg
        self.bus = LcmBus(cfg.url, cfg.allow_network)
        self.rejected = self.bus.rejected
        self.where = f"{self.bus.url} {cfg.status_channel}"

    @property
    def caught_up(self) -> float:
        return self.bus.caught_up

    def close(self) -> None:
        self.bus.close()


class DrakePandaClient(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int, lower=None, upper=None):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.status_channel, lcmt_panda_status, self._on_status)
        self.bus.start()

    def _on_status(self, m: lcmt_panda_status) -> bool:
        if m.num_joints != self.n:
            return False
        fault = _DRAKE_FAULT_MODES.get(m.robot_mode)
        return self._accept(
            JointSample(
                np.array(m.joint_position),
                np.array(m.joint_velocity),
                time.monotonic(),
                fault is None,
                f"robot mode: {fault}" if fault else "",
            ),
            m.robot_utime * 1e-6,
        )

    def send(self, q, dq) -> None:
        m = lcmt_panda_command()
        m.utime, m.num_joints = _utime(), self.n
        m.joint_position, m.joint_velocity, m.joint_torque = list(map(float, q)), list(map(float, dq)), [0.0] * self.n
        m.position_control_expected, m.velocity_control_expected, m.torque_control_expected = True, False, False
        self.bus.publish(self.cfg.command_channel, m)


class DrakePandaServer(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int, lower=None, upper=None):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.command_channel, lcmt_panda_command, self._on_command)
        self.bus.start()

    def _on_command(self, m: lcmt_panda_command) -> bool:
        if m.num_joints != self.n or not m.position_control_expected:
            return False
        return self._accept(JointSample(np.array(m.joint_position), np.array(m.joint_velocity), time.monotonic()))

    def publish(
        self, q, dq, q_des, dq_des, moving: bool, healthy: bool = True, success_rate: float = 1.0, stopping=False
    ) -> None:
        """``stopping``: the robot side is shutting down (published as drake's kUserStopped, a fault)."""
        m = lcmt_panda_status()
        m.utime, m.robot_utime = _utime(), self._robot_utime()
        m.num_joints = self.n
        m.joint_position, m.joint_velocity = list(map(float, q)), list(map(float, dq))
        m.joint_position_desired, m.joint_velocity_desired = list(map(float, q_des)), list(map(float, dq_des))
        zeros = [0.0] * self.n
        m.joint_acceleration_desired = m.joint_torque = m.joint_torque_desired = m.joint_torque_external = zeros
        m.control_command_success_rate = success_rate
        m.robot_mode = (
            (lcmt_panda_status.kMove if moving else lcmt_panda_status.kIdle)
            if healthy
            else (lcmt_panda_status.kUserStopped if stopping else lcmt_panda_status.kReflex)
        )
        m.position_control_enabled, m.velocity_control_enabled, m.torque_control_enabled = True, False, False
        self.bus.publish(self.cfg.status_channel, m)


def fault_channel(status_channel: str) -> str:
    """Where a ``joint`` robot side says why it reports kFault (``lcmt_joint_fault``, optional, same utime)."""
    return f"{status_channel}_FAULT"


FAULT_TEXT = 200  # characters of a fault reason kept: a reason, not a log


class JointLcmClient(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int, lower=None, upper=None):
        super().__init__(cfg, n)
        self._reason: tuple[int, str] | None = None  # (utime, text) of the last fault reason heard
        self.bus.subscribe(cfg.status_channel, lcmt_joint_status, self._on_status)
        self.bus.subscribe(fault_channel(cfg.status_channel), lcmt_joint_fault, self._on_fault)
        self.bus.start()

    def _on_fault(self, m: lcmt_joint_fault) -> bool:
        self._reason = (m.utime, " ".join(m.reason.split())[:FAULT_TEXT])
        return True

    def _on_status(self, m: lcmt_joint_status) -> bool:
        if m.num_joints != self.n:
            return False
        healthy = m.mode != lcmt_joint_status.kFault
        why = "robot reports a fault"
        if not healthy and self._reason is not None and self._reason[0] == m.utime and self._reason[1]:
            why += f": {self._reason[1]}"  # sent just before this status, with its utime
        return self._accept(
            JointSample(np.array(m.position), np.array(m.velocity), time.monotonic(), healthy, "" if healthy else why),
            m.utime * 1e-6,
        )

    def send(self, q, dq) -> None:
        m = lcmt_joint_command()
        m.utime, m.num_joints = _utime(), self.n
        m.position, m.velocity = list(map(float, q)), list(map(float, dq))
        self.bus.publish(self.cfg.command_channel, m)


class JointLcmServer(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int, lower=None, upper=None):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.command_channel, lcmt_joint_command, self._on_command)
        self.bus.start()

    def _on_command(self, m: lcmt_joint_command) -> bool:
        if m.num_joints != self.n:
            return False
        return self._accept(JointSample(np.array(m.position), np.array(m.velocity), time.monotonic()))

    def publish(self, q, dq, q_des, dq_des, moving: bool, healthy: bool = True, reason: str = "", **_) -> None:
        """``reason``: why it is not healthy, sent just before the status on ``fault_channel``."""
        m = lcmt_joint_status()
        m.utime, m.num_joints = self._robot_utime(), self.n  # the robot's clock, as drake's robot_utime
        if not healthy and reason:
            f = lcmt_joint_fault()
            f.utime, f.reason = m.utime, reason[:FAULT_TEXT]
            self.bus.publish(fault_channel(self.cfg.status_channel), f)
        m.position, m.velocity, m.effort = list(map(float, q)), list(map(float, dq)), [0.0] * self.n
        m.mode = (MODE_MOVE if moving else MODE_IDLE) if healthy else MODE_FAULT
        self.bus.publish(self.cfg.status_channel, m)


# -- CAN ------------------------------------------------------------------------------------------------------------
class _SihLink(Link):
    """Shared by both ends: a python-can bus and a reader thread that dispatches on the arbitration id."""

    STATUS_RATE = 100.0

    def __init__(self, cfg: CanTransport, n: int, lower, upper):
        if n != sih_can.N_JOINTS:
            raise ValueError(f"the sih protocol carries {sih_can.N_JOINTS} joints; the gripper has {n}")
        super().__init__(n)
        self.cfg = cfg
        self.scaling = sih_can.Scaling(np.asarray(lower, float), np.asarray(upper, float))
        kwargs = can_bus_kwargs(cfg.interface, cfg.bitrate, cfg.allow_network)
        self.bus = can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
        seal_can_socket(self.bus)
        self.ids = cfg.node_ids
        self.where = f"{cfg.interface} {cfg.channel} id 0x{self.ids['status']:x}"
        self.seq = 0
        self.heartbeat: tuple[int, float] | None = None
        self.caught_up = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name=f"can:{cfg.channel}", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            t = time.monotonic()
            try:
                msg = self.bus.recv(timeout=0.0)
                if msg is None:  # nothing pending at t: all that arrived before t is handled
                    self.caught_up = t
                    msg = self.bus.recv(timeout=0.02)
            except can.CanError:
                continue
            if msg is None or msg.is_error_frame:
                continue
            try:
                ok = self._on_frame(msg.arbitration_id, bytes(msg.data), msg.timestamp)
            except (sih_can.FrameError, ValueError):
                ok = False
            if ok is False:
                self.rejected[f"0x{msg.arbitration_id:x}"] += 1

    def _send(self, can_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        except can.CanError:
            self.rejected["send"] += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()


class SihCanClient(_SihLink):
    """The frames carry no robot clock: the bus's receive stamp of each frame (the kernel's, for udp_multicast)
    stands in for it, so a starved reader still sees the frames' true spacing."""

    def _on_frame(self, can_id: int, data: bytes, stamp: float):
        if can_id == self.ids["status"]:
            q, flags, _seq = sih_can.decode_status(self.scaling, data)
            fault = bool(flags & sih_can.FLAG_FAULT)
            return self._accept(
                JointSample(q, np.zeros(self.n), time.monotonic(), not fault, "hand reports a fault" if fault else ""),
                stamp,
            )
        if can_id == self.ids["heartbeat"] and len(data) == 1:
            self.heartbeat = (data[0], time.monotonic())
            return True
        if can_id == self.ids["command"]:
            return None  # our own commands echoed back by the bus: neither ours to take nor foreign
        return False

    def send(self, q, dq=None, speed: float = 0.5) -> None:
        self.seq = (self.seq + 1) & 0xFF
        self._send(self.ids["command"], sih_can.encode_command(self.scaling, q, speed, self.seq))

    def trouble(self, now: float, timeout: float, starved: bool = False) -> str:
        """Also the heartbeat: a hand whose heartbeat says STOPPED (or pre-operational) cannot be commanded."""
        why = super().trouble(now, timeout, starved)
        if not why and self.heartbeat is not None and self.heartbeat[0] != sih_can.OPERATIONAL:
            why = f"heartbeat says {sih_can.STATE_NAMES.get(self.heartbeat[0], hex(self.heartbeat[0]))}"
        return why


class SihCanServer(_SihLink):
    def _on_frame(self, can_id: int, data: bytes, _stamp: float):
        if can_id == self.ids["command"]:
            q, _speed, self.seq = sih_can.decode_command(self.scaling, data)
            return self._accept(JointSample(q, np.zeros(self.n), time.monotonic()))
        if can_id in (self.ids["status"], self.ids["heartbeat"]):
            return None
        return False

    def publish(self, q, dq, q_des, dq_des, moving: bool, healthy: bool = True, **_) -> None:
        flags = (sih_can.FLAG_MOVING if moving else 0) | (0 if healthy else sih_can.FLAG_FAULT)
        self._send(self.ids["status"], sih_can.encode_status(self.scaling, q, flags, self.seq))

    def publish_heartbeat(self, state: int = sih_can.OPERATIONAL) -> None:
        self._send(self.ids["heartbeat"], bytes([state]))


def open_link(cfg, n: int, lower=None, upper=None, server: bool = False, v_max=None):
    """The client (driver side) or server (robot side) end of ``cfg``'s protocol for ``n`` joints; ``v_max``
    (rad/s per joint) bounds the jump between two statuses that the client accepts from one robot."""
    spec = PROTOCOLS.get(cfg.protocol)
    ref = spec.server if server else spec.client
    if ref is None:
        raise NotFoundError(f"protocol '{cfg.protocol}' has no robot side (server) to simulate it")
    cls = load_ref(ref)
    link = cls(cfg, n, lower, upper)
    if not server:
        v = np.full(n, np.inf) if v_max is None else np.asarray(v_max, float)
        link.guard_with(StatusGuard(link.where, v, cls.STATUS_RATE, cfg.status_timeout))
    return link


def someone_publishing(cfg, seconds: float = 0.3) -> int:
    """Statuses heard on ``cfg``'s status channel (LCM) or status/heartbeat ids (CAN) within ``seconds``: another
    robot side already serving these endpoints, before a simulator starts on them. A plugin's transport kind
    (neither LCM nor CAN) is not listened to: 0."""
    if cfg.kind not in ("lcm", "can"):
        return 0
    deadline, heard = time.monotonic() + seconds, 0
    if cfg.kind == "lcm":
        bus = LcmBus(cfg.url, cfg.allow_network)
        bus.lc.subscribe(cfg.status_channel, lambda _ch, _data: None)
        try:
            while time.monotonic() < deadline:
                heard += bus.lc.handle_timeout(max(1, int((deadline - time.monotonic()) * 1e3)))
        finally:
            bus.close()
        return heard
    kwargs = can_bus_kwargs(cfg.interface, cfg.bitrate, cfg.allow_network)
    bus = can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
    seal_can_socket(bus)
    try:
        while time.monotonic() < deadline:
            msg = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            if msg is not None and msg.arbitration_id in (cfg.node_ids["status"], cfg.node_ids["heartbeat"]):
                heard += 1
    finally:
        bus.shutdown()
    return heard
