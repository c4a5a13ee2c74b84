"""The SIH hand's CAN frames (classic CAN, 8 data bytes), used by the driver and by the robot-side simulator.

Positions travel as one unsigned byte per actuated joint, the fraction of the joint's range (0 = lower limit,
255 = upper limit, about 6 mrad per step over the SIH's 1.571 rad): five joints fit one frame. Frame ids come from
platform.yaml (``node_ids``); the layout is documented in platforms/ur5_sih/README.md:

- command: bytes 0-4 targets (gripper.joints order), 5 speed (0-255 of max), 6 sequence, 7 checksum;
- status: bytes 0-4 measured positions, 5 flags (bit0 moving, bit1 grasping, bit2 fault), 6 sequence, 7 checksum;
- heartbeat: byte 0 state (0x05 operational, 0x04 stopped, 0x7F pre-operational).

The checksum is the XOR of bytes 0-6. A frame with another id, another length or a bad checksum is rejected.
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
