"""Evaluation of genomes in simulation: one persistent world per worker, the object resting at ``O_sim``.

``Evaluator`` is built from names only (platform, object, seed), so worker processes and Ray actors can rebuild it
without pickling worlds. An ``Evaluation`` is a function of the genome and of the episodes run in that world since
``episode.fresh()`` (restoreState leaves contact history in place): training evaluates chunks from a fresh world
(workers.py), so there a genome's result depends on its chunk only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qdgrasp.errors import ConfigError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.objects.faces import face_of
from qdgrasp.platforms import load_platform
from qdgrasp.sim.grasp_episode import GraspEpisode
from qdgrasp.sim.world import World
from qdgrasp.skills.grasp.train.genome import genome_space

ENERGY_REF = 400.0  # N m s: the energy that scores 0 in the quality's energy term


@dataclass
class Evaluation:
    """What one rollout yields; ``descriptor`` is None when the genome could not be executed (IK)."""

    success: bool
    reason: str
    descriptor: np.ndarray | None
    quality: float
    energy: float
    stability: float
    synergy: str
    closing_index: int
    tcp_poses: np.ndarray  # (M,4,4) world frame

    def compact(self) -> Evaluation:
        """Without the pose sequence unless it succeeded: what an archive of failures needs is small."""
        if self.success:
            return self
        return Evaluation(
            self.success,
            self.reason,
            self.descriptor,
            self.quality,
            self.energy,
            self.stability,
            self.synergy,
            self.closing_index,
            np.zeros((0, 4, 4)),
        )


def quality(energy: float, stability: float) -> float:
    """The published mix: 0.5 normalised energy (less is better) + 0.5 contact stability, in [0, 1]."""
    return 0.5 * max(0.0, 1.0 - energy / ENERGY_REF) + 0.5 * stability


def grasp_synergies(platform) -> tuple[str, ...]:
    """The synergies that close (an 'open' synergy whose target equals its pre-shape cannot grasp)."""
    g = platform.gripper
    closing = tuple(
        s
        for s in g.synergy_names
        if any(abs(g.actuated_targets(s, "preshape")[j] - g.actuated_targets(s, "close")[j]) > 1e-6 for j in g.actuated)
    )
    return closing or tuple(g.synergy_names)


def scene_of(rep) -> dict:
    """The Evaluator's scene arguments for the scene ``rep`` was trained in (its object pose and how the object was
    put down: a stance, or a stable face for ``stance: face``); files from before the pose was recorded: the
    platform's training pose."""
    meta = rep.meta
    stance = meta.get("stance", "mesh")
    return {
        "o_sim_xy": meta.get("object_xy"),
        "o_sim_yaw": meta.get("object_yaw"),
        "stance": "mesh" if stance == "face" else stance,
        "face": meta.get("face") if stance == "face" else None,
    }


class Evaluator:
    def __init__(
        self,
        platform: str,
        obj: str,
        o_sim_xy=None,
        o_sim_yaw: float | None = None,
        stance: str = "mesh",
        encoding: str = "compact",
        face: int | None = None,
    ):
        self.platform = load_platform(platform)
        self.obj = load_object(obj)
        self.kin = self.platform.kinematics()
        self.world = World(self.platform)
        training = self.platform.config.training  # where this platform trains unless told otherwise
        self.o_sim_xy = tuple(map(float, training.object_xy if o_sim_xy is None else o_sim_xy))
        self.o_sim_yaw = float(training.object_yaw if o_sim_yaw is None else o_sim_yaw)
        T = rest_pose(self.obj, self.o_sim_xy, self.o_sim_yaw, self.world.table_height, stance, face)
        self.world.add_object(self.obj.name, T)
        self.world.step(240)  # settle, then this is O_sim
        self.T_W_Osim = self.world.object_pose(self.obj.name)
        self.face = face_of(self.obj, self.T_W_Osim)
        if face is not None and self.face != face:
            raise ConfigError(f"{obj} put on its face {face} rolled onto face {self.face} in the simulation")
        self.episode = GraspEpisode(self.world, self.obj.name)
        # a face's lift goes up in the world; stance scenes keep the object's z, as their repertoires were trained
        up_O = self.T_W_Osim[:3, :3].T @ [0.0, 0.0, 1.0] if face is not None else (0.0, 0.0, 1.0)
        self.space = genome_space(encoding, self.obj.bounds, grasp_synergies(self.platform), up_O)

    @classmethod
    def at_repertoire(cls, rep) -> Evaluator:
        """The scene a repertoire was trained in (``scene_of``)."""
        return cls(rep.platform, rep.object, **scene_of(rep))

    def waypoints_W(self, genome: np.ndarray) -> tuple[list[np.ndarray], str]:
        A, P, L, synergy = self.space.decode(genome)
        return [self.T_W_Osim @ A, self.T_W_Osim @ P, self.T_W_Osim @ L], synergy

    def evaluate(self, genome: np.ndarray) -> Evaluation:
        (A, P, L), synergy = self.waypoints_W(genome)
        qa = self.kin.ik(A)
        qp = self.kin.ik(P, qa.q) if qa.success else None
        ql = self.kin.ik(L, qp.q) if qp is not None and qp.success else None
        if ql is None or not ql.success:
            return Evaluation(False, "unreachable", None, 0.0, 0.0, 0.0, synergy, -1, np.zeros((0, 4, 4)))
        ep = self.episode.run(np.array([qa.q, qp.q, ql.q]), synergy)
        if ep.touch_position_O is None:
            return Evaluation(False, ep.reason, None, 0.0, ep.energy, 0.0, synergy, -1, np.zeros((0, 4, 4)))
        q = quality(ep.energy, ep.contact_stability) if ep.success else 0.0
        return Evaluation(
            ep.success,
            ep.reason,
            ep.touch_position_O,
            q,
            ep.energy,
            ep.contact_stability,
            synergy,
            ep.closing_index,
            ep.tcp_poses,
        )

    def replay(
        self, tcp_poses: np.ndarray, closing_index: int, synergy: str, object_offset: np.ndarray | None = None
    ) -> Evaluation:
        """Execute a recorded trajectory (TCP poses, world frame) again: IK along it, then the same episode.

        ``object_offset`` (4x4, object frame) perturbs where the object rests, for robustness scores
        (``robustness.py``).
        """
        q, path = self.platform.home, []
        for T in tcp_poses:
            r = self.kin.ik(T, q)
            if not r.success:
                return Evaluation(False, "unreachable", None, 0.0, 0.0, 0.0, synergy, -1, np.zeros((0, 4, 4)))
            q = r.q
            path.append(q)
        return self.execute(np.array(path), closing_index, synergy, object_offset)

    def execute(
        self, path: np.ndarray, closing_index: int, synergy: str, object_offset: np.ndarray | None = None
    ) -> Evaluation:
        """Run a joint path (one per waypoint, e.g. the feasibility filter's: what a mission executes) as the
        episode; ``object_offset`` as in ``replay``."""
        state = None
        if object_offset is not None:
            self.episode.reset()
            self.world.set_object_pose(self.obj.name, self.T_W_Osim @ object_offset)
            self.world.step(24)
            state = self.world.save()
        ep = self.episode.run(np.asarray(path, float), synergy, closing_index, start_state=state)
        if state is not None:
            import pybullet as pb

            pb.removeState(state, physicsClientId=self.world.client)
        q_score = quality(ep.energy, ep.contact_stability) if ep.success else 0.0
        return Evaluation(
            ep.success,
            ep.reason,
            ep.touch_position_O,
            q_score,
            ep.energy,
            ep.contact_stability,
            synergy,
            ep.closing_index,
            ep.tcp_poses,
        )

    def close(self) -> None:
        self.world.close()
