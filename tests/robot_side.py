"""What the cross-process tests share about the simulated robot: it is another process on this machine."""

from __future__ import annotations


def robot_side_stalled(exc: BaseException | None) -> bool:
    """A motion aborted because the robot side went quiet (status lost, or back after a silence): on a loaded machine
    the simulated robot can stall; the driver's abort is right, and a retry is the test's business."""
    return exc is not None and ("status lost" in str(exc) or "after a silence" in str(exc))
