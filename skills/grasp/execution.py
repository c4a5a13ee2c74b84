"""From a feasible adapted trajectory to motions a driver executes: the planned approach, the reach to the closing
waypoint, the gripper event, and the lift, each a time-parameterised joint trajectory within the platform's limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.platforms.collision import CollisionChecker
from qdgrasp.platforms.driver import Driver
from qdgrasp.platforms.trajectory import JointTrajectory
from qdgrasp.skills.grasp.feasibility import Verdict
from qdgrasp.skills.grasp.plan import plan_approach


@dataclass(frozen=True, eq=False)
class GraspPlan:
    """Plan's result: the motions of one grasp, and where the TCP is when the fingers close."""

    approach: JointTrajectory  # from the current configuration to the first waypoint (OMPL + toppra)
    reach: JointTrajectory  # first waypoint to the closing waypoint, smoothly through the waypoints
    lift: JointTrajectory  # closing waypoint to the end
    synergy: str
    events: list[tuple[str, str]]  # (after which segment, what): [("reach", "close <synergy>")]
    scene: CollisionChecker | None = None  # where the approach was planned: a re-plan of it uses the same scene
    grasp_tcp: np.ndarray | None = None  # T_W_tcp at the closing waypoint (FK of the reach's end): verify and carry

    @property
    def duration(self) -> float:
        return self.approach.duration + self.reach.duration + self.lift.duration


def make_plan(
    checker: CollisionChecker,
    verdict: Verdict,
    synergy: str,
    q_now: np.ndarray,
    scale: float = 0.3,
    **plan_kw,
) -> GraspPlan:
    """``verdict`` must be feasible: its joint path, split where the hand closes (``verdict.closing``)."""
    if not verdict.feasible:
        raise ValueError(f"cannot plan an infeasible trajectory: {verdict.reason}")
    limits = checker.platform.limits
    c = verdict.closing
    q = verdict.q
    approach = plan_approach(checker, q_now, q[0], limits, scale=scale, **plan_kw)
    reach = JointTrajectory.through(q[: c + 1], limits, scale)
    lift = JointTrajectory.through(q[c:], limits, scale)
    grasp_tcp = checker.platform.kinematics().fk(reach.q[-1])
    return GraspPlan(approach, reach, lift, synergy, [("reach", f"close {synergy}")], checker, grasp_tcp)


def deviation(traj: JointTrajectory, q_now: np.ndarray) -> float:
    """How far (rad, largest joint) the arm at ``q_now`` is from the start of ``traj``: the one measure behind
    bending a motion to start there (``start_from``) or planning it again (the limit is the behaviours' MAX_BEND)."""
    return float(np.abs(np.asarray(q_now, float) - traj.q[0]).max())


def start_from(traj: JointTrajectory, q_now: np.ndarray) -> JointTrajectory:
    """``traj`` bent to start at ``q_now``: the offset fades out over the motion, so the end is unchanged.

    For the small deviations contact leaves (the fingers closing push the wrist a few hundredths of a radian). The
    fade is a minimum-jerk shape, flat at both ends: the bend adds no velocity where the stream starts and stops.
    """
    offset = np.asarray(q_now, float) - traj.q[0]
    u = traj.t / traj.duration
    fade = 1.0 - (10 * u**3 - 15 * u**4 + 6 * u**5)
    dfade = -(30 * u**2 - 60 * u**3 + 30 * u**4) / traj.duration
    q = traj.q + fade[:, None] * offset
    dq = None if traj.dq is None else traj.dq + dfade[:, None] * offset
    return JointTrajectory(traj.t, q, dq)


def execute_plan(driver: Driver, plan: GraspPlan, close_duration: float = 0.8) -> None:
    """Approach, reach, close the synergy, lift: each motion blocking, each raising the driver's error on failure."""
    driver.command_gripper(plan.synergy, 0.0, duration=0.3)
    driver.execute(plan.approach)
    driver.execute(plan.reach)
    driver.command_gripper(plan.synergy, 1.0, duration=close_duration)
    driver.execute(plan.lift)
