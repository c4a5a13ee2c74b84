"""Both ends of each joint-level protocol: the driver's client and the robot side's server.

A client receives joint states and sends joint targets; a server receives targets and sends states. The same
classes run in the drivers and in ``qdgrasp sim-server``, so a test of one against the other tests the real bytes.

- ``drake_panda`` (LCM): drake's lcmt_panda_command / lcmt_panda_status, position control.
- ``joint`` (LCM): qdgrasp_lcm.lcmt_joint_command / lcmt_joint_status.
- ``sih`` (CAN): the SIH hand frames of ``sih_can``.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass

import can
import numpy as np

from qdgrasp.platforms.config import CanTransport, LcmTransport
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_command, lcmt_panda_status
from qdgrasp.platforms.transports.lcmtypes.qdgrasp_lcm import lcmt_joint_command, lcmt_joint_status

MODE_IDLE, MODE_MOVE, MODE_FAULT = 1, 2, 4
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


class _Link:
    def __init__(self, n: int):
        self.n = n
        self.latest: JointSample | None = None
        self.rejected: Counter[str] = Counter()

    def _accept(self, sample: JointSample) -> bool:
        if sample.q.shape != (self.n,) or not np.all(np.isfinite(sample.q)):
            return False
        self.latest = sample
        return True


# -- LCM ------------------------------------------------------------------------------------------------------------
class _LcmLink(_Link):
    def __init__(self, cfg: LcmTransport, n: int):
        super().__init__(n)
        self.cfg = cfg
        self.bus = LcmBus(cfg.url)
        self.rejected = self.bus.rejected

    def close(self) -> None:
        self.bus.close()


class DrakePandaClient(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int):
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
            )
        )

    def send(self, q, dq) -> None:
        m = lcmt_panda_command()
        m.utime, m.num_joints = _utime(), self.n
        m.joint_position, m.joint_velocity, m.joint_torque = list(map(float, q)), list(map(float, dq)), [0.0] * self.n
        m.position_control_expected, m.velocity_control_expected, m.torque_control_expected = True, False, False
        self.bus.publish(self.cfg.command_channel, m)


class DrakePandaServer(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.command_channel, lcmt_panda_command, self._on_command)
        self.bus.start()

    def _on_command(self, m: lcmt_panda_command) -> bool:
        if m.num_joints != self.n or not m.position_control_expected:
            return False
        return self._accept(JointSample(np.array(m.joint_position), np.array(m.joint_velocity), time.monotonic()))

    def publish(self, q, dq, q_des, dq_des, moving: bool, healthy: bool = True, success_rate: float = 1.0) -> None:
        m = lcmt_panda_status()
        m.utime = m.robot_utime = _utime()
        m.num_joints = self.n
        m.joint_position, m.joint_velocity = list(map(float, q)), list(map(float, dq))
        m.joint_position_desired, m.joint_velocity_desired = list(map(float, q_des)), list(map(float, dq_des))
        zeros = [0.0] * self.n
        m.joint_acceleration_desired = m.joint_torque = m.joint_torque_desired = m.joint_torque_external = zeros
        m.control_command_success_rate = success_rate
        m.robot_mode = (
            (lcmt_panda_status.kMove if moving else lcmt_panda_status.kIdle) if healthy else lcmt_panda_status.kReflex
        )
        m.position_control_enabled, m.velocity_control_enabled, m.torque_control_enabled = True, False, False
        self.bus.publish(self.cfg.status_channel, m)


class JointLcmClient(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.status_channel, lcmt_joint_status, self._on_status)
        self.bus.start()

    def _on_status(self, m: lcmt_joint_status) -> bool:
        if m.num_joints != self.n:
            return False
        healthy = m.mode != lcmt_joint_status.kFault
        return self._accept(
            JointSample(
                np.array(m.position),
                np.array(m.velocity),
                time.monotonic(),
                healthy,
                "" if healthy else "robot reports a fault",
            )
        )

    def send(self, q, dq) -> None:
        m = lcmt_joint_command()
        m.utime, m.num_joints = _utime(), self.n
        m.position, m.velocity = list(map(float, q)), list(map(float, dq))
        self.bus.publish(self.cfg.command_channel, m)


class JointLcmServer(_LcmLink):
    def __init__(self, cfg: LcmTransport, n: int):
        super().__init__(cfg, n)
        self.bus.subscribe(cfg.command_channel, lcmt_joint_command, self._on_command)
        self.bus.start()

    def _on_command(self, m: lcmt_joint_command) -> bool:
        if m.num_joints != self.n:
            return False
        return self._accept(JointSample(np.array(m.position), np.array(m.velocity), time.monotonic()))

    def publish(self, q, dq, q_des, dq_des, moving: bool, healthy: bool = True, **_) -> None:
        m = lcmt_joint_status()
        m.utime, m.num_joints = _utime(), self.n
        m.position, m.velocity, m.effort = list(map(float, q)), list(map(float, dq)), [0.0] * self.n
        m.mode = (MODE_MOVE if moving else MODE_IDLE) if healthy else MODE_FAULT
        self.bus.publish(self.cfg.status_channel, m)


# -- CAN ------------------------------------------------------------------------------------------------------------
class _SihLink(_Link):
    """Shared by both ends: a python-can bus and a reader thread that dispatches on the arbitration id."""

    def __init__(self, cfg: CanTransport, n: int, lower, upper):
        if n != sih_can.N_JOINTS:
            raise ValueError(f"the sih protocol carries {sih_can.N_JOINTS} joints; the gripper has {n}")
        super().__init__(n)
        self.cfg = cfg
        self.scaling = sih_can.Scaling(np.asarray(lower, float), np.asarray(upper, float))
        kwargs = {} if cfg.interface in ("virtual", "udp_multicast") else {"bitrate": cfg.bitrate}
        self.bus = can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
        self.ids = cfg.node_ids
        self.seq = 0
        self.heartbeat: tuple[int, float] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, name=f"can:{cfg.channel}", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.02)
            except can.CanError:
                continue
            if msg is None or msg.is_error_frame:
                continue
            try:
                ok = self._on_frame(msg.arbitration_id, bytes(msg.data))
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
    def _on_frame(self, can_id: int, data: bytes):
        if can_id == self.ids["status"]:
            q, flags, _seq = sih_can.decode_status(self.scaling, data)
            fault = bool(flags & sih_can.FLAG_FAULT)
            return self._accept(
                JointSample(q, np.zeros(self.n), time.monotonic(), not fault, "hand reports a fault" if fault else "")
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


class SihCanServer(_SihLink):
    def _on_frame(self, can_id: int, data: bytes):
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


CLIENTS = {"drake_panda": DrakePandaClient, "joint": JointLcmClient, "sih": SihCanClient}
SERVERS = {"drake_panda": DrakePandaServer, "joint": JointLcmServer, "sih": SihCanServer}


def open_link(cfg, n: int, lower=None, upper=None, server: bool = False):
    """The client (driver side) or server (robot side) end of ``cfg``'s protocol for ``n`` joints."""
    cls = (SERVERS if server else CLIENTS)[cfg.protocol]
    return cls(cfg, n, lower, upper) if cfg.kind == "can" else cls(cfg, n)
