"""What the cross-process tests share about the simulated robot: it is another process on this machine."""

from __future__ import annotations

STALL_SIGNS = (
    "status lost",  # the robot side went quiet beyond the status timeout: the driver aborted the motion
    "after a silence",  # its status came back after a silence
    "held command changed",  # status came back while a motion was being checked: the driver now holds elsewhere
    "robot state is",  # read_state: the robot side's last state is older than the status timeout
)


def robot_side_stalled(exc: BaseException | None) -> bool:
    """A motion aborted or refused because the robot side went quiet: on a loaded machine the simulated robot can
    stall; the driver's abort is right, and a retry is the test's business."""
    return exc is not None and any(sign in str(exc) for sign in STALL_SIGNS)


def move_through_stalls(driver, goal, scale: float = 0.5, attempts: int = 3) -> None:
    """``driver``'s arm to ``goal`` in a straight joint move, again from where it is after a robot-side stall (up to
    ``attempts`` in all); any other failure is raised at once."""
    import time

    from qdgrasp.errors import DriverError
    from qdgrasp.platforms.trajectory import JointTrajectory

    lim = driver.platform.limits
    for attempt in range(attempts):
        try:
            q = driver.read_state().q
            driver.execute(JointTrajectory.linear(q, goal, lim.velocity, lim.acceleration, scale=scale))
            return
        except DriverError as exc:  # the simulated robot, another process here, stalled: the abort was right
            if attempt == attempts - 1 or not robot_side_stalled(exc):
                raise
            time.sleep(0.5)
