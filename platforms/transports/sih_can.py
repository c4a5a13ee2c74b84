"""The SIH hand's CAN frame specification (classic CAN, 8 data bytes, standard ids), and its codec, shared by the
driver and the robot-side simulator. This docstring is the specification; a platform names only its ids and bus.

Positions travel as one unsigned byte per actuated joint, the fraction of the joint's range:
``round(255 (q - lower) / (upper - lower))``, 0 = lower limit, 255 = upper limit, with ``lower`` and ``upper`` the
URDF's joint limits (about 6 mrad per step over the SIH's 1.571 rad ranges). Five joints fit one frame. Frame ids
come from platform.yaml (``driver.transports.hand.node_ids``; ur5_sih: 0x101, 0x181, 0x701):

=========  =========================  ====================================================================
frame      direction, rate            bytes
=========  =========================  ====================================================================
command    driver -> hand, 50 Hz      0-4: target of each actuated joint (``gripper.joints`` order);
                                      5: speed, 0-255 of the maximum; 6: sequence number; 7: checksum
status     hand -> driver, 100 Hz     0-4: measured positions, same scaling; 5: flags (bit 0 moving,
                                      bit 1 grasping, bit 2 fault); 6: last command's sequence; 7: checksum
heartbeat  hand -> driver, 10 Hz      0: state (0x05 operational, 0x04 stopped, 0x7F pre-operational)
=========  =========================  ====================================================================

The checksum is the XOR of bytes 0-6. A frame with another id, another length or a bad checksum is counted and
ignored. On a bench without SocketCAN, python-can's ``udp_multicast`` interface carries the same frames between
processes; on the robot, ``interface: socketcan`` and ``channel: can0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OPERATIONAL, STOPPED, PRE_OPERATIONAL = 0x05, 0x04, 0x7F
STATE_NAMES = {OPERATIONAL: "OPERATIONAL", STOPPED: "STOPPED", PRE_OPERATIONAL: "PRE-OPERATIONAL"}
FLAG_MOVING, FLAG_GRASPING, FLAG_FAULT = 0x01, 0x02, 0x04
N_JOINTS = 5


class FrameError(ValueError):
    """A CAN frame that does not decode (length, checksum)."""


@dataclass(frozen=True)
class Scaling:
    lower: np.ndarray
    upper: np.ndarray

    def encode(self, q) -> bytes:
        frac = (np.asarray(q, float) - self.lower) / (self.upper - self.lower)
        return bytes(np.clip(np.round(frac * 255), 0, 255).astype(np.uint8))

    def decode(self, data: bytes) -> np.ndarray:
        return self.lower + np.frombuffer(data, np.uint8).astype(float) / 255.0 * (self.upper - self.lower)


def _checksum(data: bytes) -> int:
    c = 0
    for b in data:
        c ^= b
    return c


def _seal(payload: bytes) -> bytes:
    return payload + bytes([_checksum(payload)])


def _open(data: bytes) -> bytes:
    if len(data) != 8:
        raise FrameError(f"expected 8 data bytes, got {len(data)}")
    if _checksum(data[:7]) != data[7]:
        raise FrameError("bad checksum")
    return data[:7]


def encode_command(scaling: Scaling, q, speed: float, seq: int) -> bytes:
    return _seal(scaling.encode(q) + bytes([int(np.clip(speed, 0, 1) * 255), seq & 0xFF]))


def decode_command(scaling: Scaling, data: bytes) -> tuple[np.ndarray, float, int]:
    p = _open(data)
    return scaling.decode(p[:N_JOINTS]), p[5] / 255.0, p[6]


def encode_status(scaling: Scaling, q, flags: int, seq: int) -> bytes:
    return _seal(scaling.encode(q) + bytes([flags & 0xFF, seq & 0xFF]))


def decode_status(scaling: Scaling, data: bytes) -> tuple[np.ndarray, int, int]:
    p = _open(data)
    return scaling.decode(p[:N_JOINTS]), p[5], p[6]
