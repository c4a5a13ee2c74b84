"""The geometry of a held object: is it in the hand (VerifyGrasp), and where must the TCP go to set it down
(MoveObject). Plain functions of poses and joint readings; the behaviours only read the robot and act."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SEEN = 0.35  # depth agreement from which the camera's verdict on a grasp counts
RESTING = 0.03  # m: a region whose lowest point is closer to the table rests on it
ABOVE_TOP = 0.01  # m: a region whose top clears the object's largest extent by this (noise) cannot be standing
AT_HAND = 0.15  # m: how far from the TCP the centre of an object in the hand may be
SET_DOWN = 0.005  # m above the resting height the object is released at: set it down, do not press it in


def finger_shortfall(platform, synergy: str, gripper: dict[str, float]) -> float:
    """How far the actuated finger joints stopped short of ``synergy``'s closing target: the largest share of a
    joint's range (0: closed fully, on nothing)."""
    g = platform.gripper
    target = g.actuated_targets(synergy, "close")
    limits = platform.description.joint_limits
    lower, upper = (np.array([limits[j][i] for j in g.actuated]) for i in (0, 1))
    measured = np.array([gripper[j] for j in g.actuated])
    return float((np.abs(np.array([target[j] for j in g.actuated]) - measured) / np.maximum(upper - lower, 1e-6)).max())


def moved_with_hand(T_W_O: np.ndarray, T_tcp_grasp: np.ndarray, T_tcp_now: np.ndarray) -> np.ndarray:
    """Where an object grasped at ``T_W_O`` with the TCP at ``T_tcp_grasp`` is now, had it moved with the hand."""
    return T_tcp_now @ np.linalg.inv(T_tcp_grasp) @ np.asarray(T_W_O, float)


def judge_hold(
    shortfall: float, margin: float, seen: tuple[float, float] | None, hanging: bool | None = None
) -> tuple[bool, str]:
    """(held, why) from three witnesses: the fingers (blocked by at least ``margin`` of their range); when there is
    a look (``seen``: depth agreement of the object moved with the hand, and left where it rested), the camera, which
    decides when it is conclusive (either agreement reaches ``SEEN``); and, for fingers closed fully with the camera
    inconclusive (a handle hooked, the object swung or slid in the hand), whether a region of its colour hangs off
    the table at the hand (``hanging``: None when nobody looked)."""
    if seen is not None:
        in_hand, left = seen
        if in_hand >= SEEN or left >= SEEN:
            if in_hand > left:
                return True, f"holding: seen moving with the hand (agreement {in_hand:.2f})"
            return False, f"the object is still where it was (agreement {left:.2f})"
    look = f"; the camera inconclusive (in the hand {seen[0]:.2f}, left {seen[1]:.2f})" if seen else ""
    if shortfall < margin:
        if hanging:
            return True, f"holding: the fingers closed fully, and a region of its colour hangs at the hand{look}"
        return False, f"the fingers closed on nothing: the object slipped or was missed{look}"
    return True, f"holding (fingers stopped {shortfall:.0%} of their range short{look})"


def hanging_region(regions, table, tcp: np.ndarray, colour, tallest: float) -> bool:
    """Whether one of ``regions`` (segments above ``table``, the robot's pixels left out) is an object of ``colour``
    hanging at the hand: its lowest point ``RESTING`` above the table or more; its top higher than the object can
    stand (``tallest``, its largest extent, + ``ABOVE_TOP``: a resting object whose lower part is hidden does not
    count); its centre within ``AT_HAND`` of the TCP; of the colour's hue (``CHROMA_TOLERANCE``); and nothing under
    it (no other region within its footprint whose top meets its lowest point and which reaches further down: it
    does not stand on something; another piece of the same hanging object does not reach below it). Never for a
    near-grey colour: a sliver of grey finger the robot mask missed would pass for it."""
    from qdgrasp.perception.presence import CHROMA_TOLERANCE, chroma_distance

    if chroma_distance(colour, (1.0, 1.0, 1.0)) < 2 * CHROMA_TOLERANCE:
        return False
    low = [float(table.height(r.points).min()) for r in regions]
    box = [(r.points[:, :2].min(axis=0) - 0.01, r.points[:, :2].max(axis=0) + 0.01) for r in regions]

    def under(k: int, i: int) -> bool:  # region k's top meets region i's bottom, k reaches further down, they overlap
        (a0, a1), (b0, b1) = box[i], box[k]
        meets = abs(regions[k].height - low[i]) <= RESTING and low[k] < low[i] - RESTING
        return bool(meets and np.all(a0 <= b1) and np.all(b0 <= a1))

    return any(
        chroma_distance(r.colour, colour) < CHROMA_TOLERANCE
        and low[i] >= RESTING
        and r.height >= tallest + ABOVE_TOP
        and np.linalg.norm(r.centroid - tcp[:3, 3]) < AT_HAND
        and not any(under(k, i) for k in range(len(regions)) if k != i)
        for i, r in enumerate(regions)
    )


def place_pose(T_W_O: np.ndarray, place: Sequence[float]) -> np.ndarray:
    """The object's pose set down at ``place`` = [x, y] or [x, y, yaw] (yaw turns it about the world z axis from
    how it was grasped): the height and tilt it had on the table, ``SET_DOWN`` higher."""
    T_W_O = np.asarray(T_W_O, float)
    place = [float(v) for v in place]
    if len(place) not in (2, 3):
        raise ValueError(f"place must be [x, y] or [x, y, yaw]; found {place}")
    yaw = place[2] if len(place) > 2 else 0.0
    c, s = np.cos(yaw), np.sin(yaw)
    T = T_W_O.copy()
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T_W_O[:3, :3]
    T[:2, 3] = place[:2]
    T[2, 3] += SET_DOWN
    return T


def place_targets(
    T_W_O: np.ndarray, T_tcp_grasp: np.ndarray, place: Sequence[float], clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """TCP poses (above, at) the place pose, ``clearance`` m apart vertically, keeping the grasp's offset between
    the TCP and the object (grasped at ``T_W_O`` with the TCP at ``T_tcp_grasp``)."""
    T_O_tcp = np.linalg.inv(np.asarray(T_W_O, float)) @ T_tcp_grasp
    at = place_pose(T_W_O, place)
    above = at.copy()
    above[2, 3] += clearance
    return above @ T_O_tcp, at @ T_O_tcp
