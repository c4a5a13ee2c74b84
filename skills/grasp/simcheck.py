"""A simulation check before execution: the top candidates replayed in a physics copy of the perceived scene.

The kinematic filter cannot see that a new arm configuration changes the contact dynamics, so a feasible grasp can
still push the object away or lose it on the lift. Before the real motion, each of the first ``top`` candidates is
run as a grasp episode (``sim.grasp_episode``) in a pybullet world of its own, without rendering: the table at the
perceived height, the object at the estimated pose (never the simulation's truth), the arm on the joint path the
filter found (seeded from the arm's current state), starting at the approach configuration (the way there is
Plan's). A short lift and hold keep it fast. Candidates are checked best first until one grasps; those that
failed are dropped. The estimate is all the check sees, so a grasp that holds only where the object is estimated
passes and can miss the real object; ``tolerance`` (MM, DEG; off by default: 5 episodes a candidate) makes the
grasp also hold with the object MM mm off and turned DEG degrees, at 4 poses around the estimate.
The world is built once per mission (``SkillContext.cache``).
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from qdgrasp.skills.grasp.behaviours import SkillLeaf
from qdgrasp.skills.grasp.flow import Candidates
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.tree import Failure, Port, register

if TYPE_CHECKING:
    from qdgrasp.skills.context import SkillContext

MODES = ("auto", "on", "off")  # auto: on in simulation worlds (the context has a World), off on a real robot
HOLD_S = 0.3  # the check's hold (training holds 1 s): long enough for a slipping object to drop
LIFT_M = 0.06  # the check's lift (training lifts 10-25 cm): twice the height that counts as lifted
LIFT_SPEED = 0.2  # m/s (training: 0.12)
SETTLE_STEPS = 24


@dataclass(frozen=True)
class Checked:
    index: int
    success: bool
    reason: str
    seconds: float  # wall time of the episode
    cpu_seconds: float


class PhysicsCopy:
    """A headless world with the platform, the table at ``table_height`` and one object; ``check`` runs a grasp."""

    def __init__(self, platform, obj: str, table_height: float):
        from qdgrasp.objects import load_object
        from qdgrasp.sim.grasp_episode import GraspEpisode
        from qdgrasp.sim.world import World

        self.obj = load_object(obj).name
        self.world = World(platform, table_height=table_height)
        self.world.add_object(self.obj, _park(table_height))
        self.episode = GraspEpisode(self.world, self.obj, hold=HOLD_S, lift_speed=LIFT_SPEED)
        self.kin = platform.kinematics()
        self._pose = None

    def place(self, T_W_O) -> None:
        """The object at ``T_W_O`` (settled for a few steps: a pose estimate a millimetre in the table would jump)."""
        self.world.reset_robot(self.world.platform.home)
        self.world.set_object_pose(self.obj, T_W_O)
        self.world.step(SETTLE_STEPS)
        self.episode.rebase()

    def check(self, index: int, verdict, synergy: str, around=()) -> Checked:
        """The grasp at the placed pose, then with the object at each of ``around`` (world poses) while it holds."""
        import pybullet as pb

        t0, c0 = time.perf_counter(), time.process_time()
        q = self._short_lift(verdict.q, verdict.closing)
        ep = self.episode.run(q, synergy, verdict.closing)
        reason = ep.reason
        for k, T in enumerate(around if ep.success else ()):
            self.episode.reset()
            self.world.set_object_pose(self.obj, T)
            self.world.step(SETTLE_STEPS)
            state = self.world.save()
            try:
                ep = self.episode.run(q, synergy, verdict.closing, start_state=state)
            finally:
                pb.removeState(state, physicsClientId=self.world.client)
            if not ep.success:
                reason = f"{ep.reason} with the object off the estimate (tolerance pose {k + 1} of {len(around)})"
                break
        return Checked(index, ep.success, reason, time.perf_counter() - t0, time.process_time() - c0)

    def _short_lift(self, q, closing: int):
        """The joint path up to the first lift row ``LIFT_M`` above the closing pose: a lift that holds that far
        holds (the training episode's success needs 3 cm)."""
        z0 = self.kin.fk(q[closing])[2, 3]
        for i in range(closing + 1, len(q)):
            if self.kin.fk(q[i])[2, 3] - z0 >= LIFT_M:
                return q[: i + 1]
        return q

    def close(self) -> None:
        self.world.close()


def tolerance_poses(T_W_O, mm: float, deg: float) -> list:
    """4 object poses around ``T_W_O``: moved ``mm`` along world +-x and +-y, each turned ``deg`` about the vertical
    (alternating sign); none when both are 0."""
    import numpy as np

    if mm == 0 and deg == 0:
        return []
    poses = []
    for dx, dy, sign in ((1, 0, 1), (-1, 0, -1), (0, 1, -1), (0, -1, 1)):
        a = np.radians(deg) * sign
        T = np.array(T_W_O, float)
        T[:3, :3] = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ T[:3, :3]
        T[:2, 3] += mm / 1000.0 * np.array([dx, dy])
        poses.append(T)
    return poses


def parse_tolerance(text: str) -> tuple[float, float]:
    try:
        mm, deg = (float(x) for x in str(text).split(","))
    except ValueError:
        raise Failure("bad_input", f"sim check tolerance must be 'MM,DEG' (e.g. 10,5); found {text!r}") from None
    if mm < 0 or deg < 0:
        raise Failure("bad_input", f"sim check tolerance must not be negative; found {text!r}")
    return mm, deg


def _park(table_height: float):
    import numpy as np

    T = np.eye(4)
    T[:3, 3] = [2.0, 2.0, table_height + 0.5]  # off the table until placed
    return T


def physics_copy(ctx: SkillContext, obj: str) -> PhysicsCopy:
    """The mission's physics copy for ``obj``: built on first use, closed when the mission's context goes."""
    copies = ctx.cache.setdefault("grasp.simcheck", {})
    if obj not in copies:
        copies[obj] = PhysicsCopy(ctx.platform, obj, ctx.table_height)
        weakref.finalize(ctx, copies[obj].close)
    return copies[obj]


def enabled(ctx: SkillContext, mode: str) -> bool:
    if mode not in MODES:
        raise Failure("bad_input", f"sim check mode must be one of {', '.join(MODES)}; found {mode!r}")
    return mode == "on" or (mode == "auto" and getattr(ctx, "world", None) is not None)


def check_candidates(
    copy: PhysicsCopy,
    rep: Repertoire,
    candidates: Candidates,
    top: int,
    progress=lambda _m: None,
    tolerance: tuple[float, float] = (0.0, 0.0),
) -> tuple[Candidates, list[Checked]]:
    """Candidates checked in ``copy`` (the object at the candidates' pose, and at ``tolerance_poses`` around it) in
    order until one grasps, at most ``top``; the candidates without those that failed (the one that grasped first,
    then those not checked), and the results."""
    copy.place(candidates.pose)
    around = tolerance_poses(candidates.pose, *tolerance)
    results: list[Checked] = []
    for c in candidates.items[:top]:
        r = copy.check(c.index, c.verdict, rep.trajectories[c.index].synergy, around)
        results.append(r)
        progress(f"sim check: trajectory {c.index} {'grasps' if r.success else r.reason} ({r.seconds:.2f} s)")
        if r.success:
            break
    failed = {r.index for r in results if not r.success}
    kept = tuple(c for c in candidates.items if c.index not in failed)
    return Candidates(candidates.object, candidates.pose, kept), results


@register("SimCheck")
class SimCheck(SkillLeaf):
    """Replay the top candidates in a physics copy of the perceived scene before the real motion; the ones that
    grasp go on (``checked``). Fails ``sim_check_failed`` when none of those checked grasps; a pass-through when
    off (``mode``: auto = on in simulation worlds)."""

    inputs: ClassVar = {
        "repertoire": Port(Repertoire, required=True),
        "candidates": Port(Candidates, required=True),
        "mode": Port(str, default="auto", doc="auto | on | off"),
        "top": Port(int, default=5, doc="candidates replayed, best first, until one grasps"),
        "tolerance": Port(str, default="0,0", doc="MM,DEG: must also grasp the object this far off (0,0: off)"),
    }
    outputs: ClassVar = {"checked": Port(Candidates, required=True)}

    def work(self, progress, cancelled):
        cands: Candidates = self.read("candidates")
        if not enabled(self.ctx, self.read("mode")):
            return {"checked": cands}
        rep: Repertoire = self.read("repertoire")
        copy = physics_copy(self.ctx, rep.object)
        top = max(1, int(self.read("top")))
        tolerance = parse_tolerance(self.read("tolerance"))
        kept, results = check_candidates(copy, rep, cands, top, progress, tolerance)
        if not any(r.success for r in results):
            why = ", ".join(f"{r.index}: {r.reason}" for r in results)
            raise Failure(
                "sim_check_failed", f"none of the first {len(results)} candidates grasps in simulation ({why})"
            )
        per = sum(r.seconds for r in results) / len(results)
        progress(f"sim check: {sum(r.success for r in results)} of {len(results)} grasp, {per:.2f} s each")
        return {"checked": kept}
