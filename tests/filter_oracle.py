"""An independent reference for the feasibility filter, sharing none of its IK code, and the project's checks to
replay any joint path through.

``IndependentReference`` solves IK with placo's QP solver (not the project's compiled Levenberg-Marquardt), seeded
from its own random configurations, and searches a layered graph: at the first kept waypoint the solutions from
``seeds`` random starts (until twice ``width`` distinct ones); at each next one, from every node, placo warm-started
at it and, where that leaves fewer than two branches on a redundant arm, also with the last joint locked at the
node's value plus each of ``sweep`` (a sampled search over the redundant joint, the other joints solved by the QP).
An edge is kept when the joint jump is within the bound and the straight joint motion is collision-free (the
project's collision checker, every pair exact). It returns the joint path it found, so a disagreement can be
replayed. It is weaker than the filter on the UR5 (placo converges from ~5 % of random seeds on some targets, and
each solution has up to 2^6 equivalents 2 pi apart): a pair only the filter solves is a "reference miss", whose
filter path is still re-checked.

``replay`` is the judge: a path is valid when it is within the platform's joint limits, every joint jump is within
the bound, pinocchio's FK of the full robot model (not the filter's chain) reaches every kept waypoint within the
IK tolerances, and the filter's own collision check (exhaustive, contact with the object allowed from the closing
waypoint on) finds nothing along the motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import placo

from qdgrasp.skills.grasp.feasibility import FeasibilityFilter, compress


class IndependentReference:
    def __init__(
        self,
        filt: FeasibilityFilter,
        seeds: int = 64,
        width: int = 6,
        sweep=(-0.6, -0.3, 0.3, 0.6),
        steps: int = 80,
        seed: int = 12345,
    ):
        p = filt.platform
        self.filt, self.platform, self.n = filt, p, p.n_arm
        self.width, self.steps, self.sweep = width, steps, tuple(sweep) if p.n_arm > 6 else ()
        self.lower, self.upper = p.limits.lower, p.limits.upper
        self.tol_p = p.config.ik.params.position_tolerance
        self.tol_r = p.config.ik.params.orientation_tolerance
        self.robot = placo.RobotWrapper(str(p.description.urdf_path), placo.Flags.ignore_collisions)
        self.robot.set_T_world_fbase(np.eye(4))
        for j, lo, hi in zip(p.arm_joints, self.lower, self.upper, strict=True):
            self.robot.set_joint_limits(j, lo, hi)
        for j, v in p.gripper.posture(p.gripper.default_synergy, 0.0).items():
            self.robot.set_joint(j, v)
        self.idx = np.array([self.robot.get_joint_offset(j) for j in p.arm_joints])
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(False)
        for j in self.robot.joint_names():
            if j not in p.arm_joints:
                self.solver.mask_dof(j)
        self.tcp = p.config.arm.tcp
        self.offset = self.tcp.offset.matrix()
        self.offset_inv = np.linalg.inv(self.offset)
        self.T_B_W = np.linalg.inv(p.T_W_B)
        self.task = self.solver.add_frame_task(self.tcp.link, np.eye(4))
        self.task.configure("tcp", "soft", 1.0, 1.0)
        self.solver.add_regularization_task(1e-6)
        rng = np.random.default_rng(seed)  # half over the whole range, half within +-pi (wrapped joints)
        lo, hi = np.maximum(self.lower, -np.pi), np.minimum(self.upper, np.pi)
        self.starts = np.vstack(
            [
                rng.uniform(self.lower, self.upper, (seeds // 2, self.n)),
                rng.uniform(lo, hi, (seeds - seeds // 2, self.n)),
            ]
        )

    # -- IK (placo) -----------------------------------------------------------------------------------------------
    def _solve(self, T_W_tcp: np.ndarray, q0: np.ndarray, lock: int | None = None) -> np.ndarray | None:
        target = self.T_B_W @ T_W_tcp  # the TCP in the base frame; placo steers the link carrying it
        self.task.T_world_frame = target @ self.offset_inv
        state = self.robot.state.q
        state[self.idx] = np.clip(q0, self.lower, self.upper)
        self.robot.state.q = state
        self.robot.update_kinematics()
        name = self.platform.arm_joints[lock] if lock is not None else None
        if name:
            self.solver.mask_dof(name)
        try:
            for _ in range(self.steps):
                T = self.robot.get_T_world_frame(self.tcp.link) @ self.offset
                ep = np.linalg.norm(T[:3, 3] - target[:3, 3])
                er = np.arccos(np.clip((np.trace(T[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1))
                if ep < 0.5 * self.tol_p and er < 0.5 * self.tol_r:  # inside the project's tolerance, with margin
                    return self.robot.state.q[self.idx].copy()
                self.solver.solve(True)
                self.robot.update_kinematics()
        finally:
            if name:
                self.solver.unmask_dof(name)
        return None

    # -- graph search -----------------------------------------------------------------------------------------------
    def path(self, T: np.ndarray, closing: int, synergy: str, q_seed=None) -> tuple[np.ndarray | None, np.ndarray]:
        """The joint path (m, n) found through the kept waypoints (or None), and the kept waypoint indices."""
        f = self.filt
        idx, close = compress(T, closing, f.cfg)
        q_seed = self.platform.home if q_seed is None else q_seed
        nodes: list[np.ndarray] = []
        for s in [q_seed, *self.starts]:  # dense multi-start, until 2 x width distinct free solutions
            q = self._solve(T[idx[0]], s)
            if q is not None and self._free(None, q, close <= 0, synergy):
                nodes = self._distinct([*nodes, q], 2 * self.width)
                if len(nodes) == 2 * self.width:
                    break
        layers = [(np.array(nodes).reshape(-1, self.n), np.full(len(nodes), -1))]
        for k in range(1, len(idx)):
            Q, parents = [], []
            for sweep in ((None,), self.sweep):  # the sweep where warm starts leave fewer than 2 branches
                if sweep != (None,) and len(self._distinct_index(Q)) >= 2:
                    break
                for i, qp in enumerate(layers[-1][0]):
                    for d in sweep:
                        q0, lock = (qp, None) if d is None else (qp + np.eye(self.n)[-1] * d, self.n - 1)
                        q = self._solve(T[idx[k]], q0, lock)
                        if q is None or np.abs(q - qp).max() > f.cfg.max_joint_jump:
                            continue
                        if self._free(qp, q, k >= close, synergy):
                            Q.append(q)
                            parents.append(i)
            keep = self._distinct_index(Q)
            if not keep:
                return None, idx
            layers.append((np.array([Q[i] for i in keep]), np.array([parents[i] for i in keep])))
        if len(layers[-1][0]) == 0:
            return None, idx
        path, j = [], 0
        for Q, parent in reversed(layers):
            path.append(Q[j])
            j = parent[j]
        return np.array(path[::-1]), idx

    def _distinct_index(self, Q, width: int | None = None) -> list[int]:
        keep: list[int] = []
        for i, q in enumerate(Q):
            if len(keep) < (width or self.width) and all(np.abs(q - Q[j]).max() > 0.05 for j in keep):
                keep.append(i)
        return keep

    def _distinct(self, Q, width: int | None = None) -> list[np.ndarray]:
        return [Q[i] for i in self._distinct_index(Q, width)]

    def _free(self, qa, qb, allowed: bool, synergy: str) -> bool:
        f, c = self.filt, self.filt.checker
        c.set_gripper(f.preshape[synergy])
        if f.object_body is not None:
            c.allow_contact(f.object_body, f.gripper_links, allowed=allowed)
        try:
            if qa is None:
                return not c.in_collision(qb, exhaustive=True)
            n = max(1, int(np.ceil(np.abs(qb - qa).max() / f.cfg.motion_step)))
            return c.first_collision(qa + (qb - qa) * (np.arange(1, n + 1) / n)[:, None], exhaustive=True) < 0
        finally:
            if f.object_body is not None:
                c.allow_contact(f.object_body, f.gripper_links, allowed=False)


@dataclass
class Judge:
    """The project's checks, applied to any joint path (the filter's or the reference's)."""

    filt: FeasibilityFilter

    def __post_init__(self):
        p = self.filt.platform
        self.model = pin.buildModelFromUrdf(str(p.description.urdf_path))
        self.data = self.model.createData()
        self.q_ref = pin.neutral(self.model)
        for j, v in p.gripper.posture(p.gripper.default_synergy, 0.0).items():
            self.q_ref[self.model.joints[self.model.getJointId(j)].idx_q] = v
        self.arm = [self.model.joints[self.model.getJointId(j)].idx_q for j in p.arm_joints]
        self.frame = self.model.getFrameId(p.config.arm.tcp.link)
        self.offset = p.config.arm.tcp.offset.matrix()

    def fk(self, q: np.ndarray) -> np.ndarray:
        full = self.q_ref.copy()
        full[self.arm] = q
        pin.framesForwardKinematics(self.model, self.data, full)
        return self.filt.platform.T_W_B @ self.data.oMf[self.frame].homogeneous @ self.offset

    def replay(self, T: np.ndarray, closing: int, synergy: str, q: np.ndarray, waypoints: np.ndarray) -> str:
        """'' if the path is valid, else what fails."""
        f, p = self.filt, self.filt.platform
        idx, close = compress(T, closing, f.cfg)
        if q is None or len(q) != len(idx) or not np.array_equal(np.asarray(waypoints), idx):
            return "not a path through the kept waypoints"
        if not np.all(p.limits.contains(q, tol=1e-9)):
            return "outside the joint limits"
        if len(q) > 1 and np.abs(np.diff(q, axis=0)).max() > f.cfg.max_joint_jump + 1e-12:
            return f"joint jump {np.abs(np.diff(q, axis=0)).max():.3f} rad"
        params = p.config.ik.params
        for qk, w in zip(q, idx, strict=True):
            Tk = self.fk(qk)
            ep = np.linalg.norm(Tk[:3, 3] - T[w][:3, 3])
            er = np.arccos(np.clip((np.trace(Tk[:3, :3].T @ T[w][:3, :3]) - 1) / 2, -1, 1))
            if ep > 1.01 * params.position_tolerance or er > 1.01 * params.orientation_tolerance:
                return f"waypoint {w} missed by {ep * 1e3:.2f} mm / {np.degrees(er):.2f} deg"
        v = f._collisions(q, idx, close, synergy, exhaustive=True)
        return "" if v is None else v.reason


def compare(filt: FeasibilityFilter, trajectories, closing, synergies, sample, ref=None, verdicts=None) -> dict:
    """Run the filter on all pairs, the independent reference on ``sample``, and judge every path. Returns counts:
    pairs, agreement, false accepts (the filter's path fails the project's checks), false rejects (the reference's
    path passes them and the filter rejects), reference misses (the filter's valid path, the reference found none),
    reference errors (a reference path that fails replay). ``verdicts``: the filter's, if already computed."""
    ref = ref or IndependentReference(filt)
    judge = Judge(filt)
    if verdicts is None:
        verdicts = filt.filter_batch(trajectories, closing, synergies)
    out = {
        "pairs": len(sample),
        "agree": 0,
        "false_accepts": [],
        "false_rejects": [],
        "reference_misses": [],
        "reference_errors": [],
    }
    for i in sample:
        T, c, s, v = trajectories[i], closing[i], synergies[i], verdicts[i]
        if v.feasible:
            why = judge.replay(T, c, s, v.q, v.waypoints)
            if why:
                out["false_accepts"].append((int(i), why))
                continue
        q, idx = ref.path(T, c, s)
        ref_ok = q is not None
        if ref_ok:
            why = judge.replay(T, c, s, q, idx)
            if why:
                out["reference_errors"].append((int(i), why))
                ref_ok = False
        if ref_ok and not v.feasible:
            out["false_rejects"].append((int(i), v.reason))
        if v.feasible and not ref_ok:
            out["reference_misses"].append(int(i))
        out["agree"] += v.feasible == ref_ok
    return out


def stratified(filt: FeasibilityFilter, trajectories, closing, synergies, verdicts, n: int, seed: int = 0) -> dict:
    """Error rates of the filter's verdicts on a whole grid from stratified samples, each stratum judged by what
    decides it: every pair the filter accepts carries its path, so a sample of ``n`` of them is replayed (a false
    accept is a path that fails the project's checks); a pair it rejects with a kept waypoint beyond the sound reach
    bound is certainly infeasible (counted, not sampled); of the other rejected pairs ``n`` get the independent
    reference (a false reject is a reference path that replays). The rates are the sampled fractions weighted by
    the strata sizes; ``agreement`` is 1 minus both."""
    rng = np.random.default_rng(seed)
    judge, ref = Judge(filt), IndependentReference(filt)
    N = len(verdicts)
    accepted = np.flatnonzero([v.feasible for v in verdicts])
    rejected = np.flatnonzero([not v.feasible for v in verdicts])
    beyond = np.array(
        [
            filt.kin.beyond_reach(trajectories[i][compress(trajectories[i], closing[i], filt.cfg)[0]]).any()
            for i in rejected
        ],
        bool,
    )
    certain, searched = rejected[beyond], rejected[~beyond]
    out = {
        "pairs": N,
        "accepted": len(accepted),
        "certainly_out_of_reach": len(certain),
        "rejected_other": len(searched),
    }
    sa = rng.choice(accepted, min(n, len(accepted)), replace=False)
    sr = rng.choice(searched, min(n, len(searched)), replace=False)
    fa = []
    for i in sa:
        why = judge.replay(trajectories[i], closing[i], synergies[i], verdicts[i].q, verdicts[i].waypoints)
        if why:
            fa.append((int(i), why))
    fr, errors = [], []
    for i in sr:
        q, idx = ref.path(trajectories[i], closing[i], synergies[i])
        if q is None:
            continue
        why = judge.replay(trajectories[i], closing[i], synergies[i], q, idx)
        (errors if why else fr).append((int(i), why or verdicts[i].reason))
    fa_rate = len(fa) / max(1, len(sa)) * len(accepted) / N
    fr_rate = len(fr) / max(1, len(sr)) * len(searched) / N
    out.update(
        accepted_sample=len(sa),
        false_accepts=fa,
        rejected_sample=len(sr),
        false_rejects=fr,
        reference_errors=errors,
        false_accept_rate=fa_rate,
        false_reject_rate=fr_rate,
        agreement=1.0 - fa_rate - fr_rate,
    )
    return out
