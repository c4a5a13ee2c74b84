"""What the cross-process tests share about the simulated robot: it is another process on this machine."""

from __future__ import annotations

STALL_SIGNS = (
    "status lost",  # the robot side went quiet beyond the status timeout: the driver aborted the motion
    "after a silence",  # its status came back after a silence
    "held command changed",  # status came back while a motion was being checked: the driver now holds elsewhere
)


def robot_side_stalled(exc: BaseException | None) -> bool:
    """A motion aborted or refused because the robot side went quiet: on a loaded machine the simulated robot can
    stall; the driver's abort is right, and a retry is the test's business."""
    return exc is not None and any(sign in str(exc) for sign in STALL_SIGNS)
