"""Robot collision checking with pinocchio + coal: self-collision (SRDF pairs removed) and environment bodies.

The immutable part (pinocchio model, robot geometry with its meshes, self-collision pairs) is parsed once per process
and shared (``Platform.shared_model``); each ``CollisionChecker`` copies the geometry list (the meshes stay shared:
microseconds, against 15-130 ms to parse the URDF) and adds its own data and environment (table, obstacles, object
meshes), like pinocchio's Model/Data split.
Boolean queries go through coal's naive broad-phase manager (bounding boxes first; the exact mesh test only for pairs
whose boxes overlap: ~10x faster than the exact test of every pair, as fast as coal's trees at ~20 geometries); it
honours the same pair list and the contacts switched off by ``allow_contact``. ``check`` tests every pair, to name
them.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from qdgrasp.errors import KinematicsError, NotFoundError


def _descends(model, j: int, ancestor: int) -> bool:
    while j > 0:
        j = model.parents[j]
        if j == ancestor:
            return True
    return False


@dataclass
class CollisionReport:
    in_collision: bool
    self_pairs: list[tuple[str, str]] = field(default_factory=list)
    environment_pairs: list[tuple[str, str]] = field(default_factory=list)

    @property
    def reason(self) -> str:
        parts = [f"self-collision {a}-{b}" for a, b in self.self_pairs]
        parts += [f"{a} hits {b}" for a, b in self.environment_pairs]
        return "; ".join(parts) or "collision-free"


_BVHS: dict[bytes, coal.BVHModelOBBRSS] = {}


def _bvh(vertices: np.ndarray, faces: np.ndarray) -> coal.BVHModelOBBRSS:
    """The mesh's bounding volume hierarchy, shared by every checker of the process (geometry is immutable; each
    checker has its own placement and collision data)."""
    key = hashlib.blake2b(vertices.tobytes() + b"|" + faces.tobytes() + str(vertices.shape).encode()).digest()
    if key not in _BVHS:
        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(faces), len(vertices))
        bvh.addVertices(vertices)
        bvh.addTriangles(faces)
        bvh.endModel()
        _BVHS[key] = bvh
    return _BVHS[key]


def _robot_geometry(platform) -> tuple[pin.Model, pin.GeometryModel]:
    urdf = str(platform.description.urdf_path)
    model = pin.buildModelFromUrdf(urdf)
    geom = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION)
    geom.addAllCollisionPairs()
    pin.removeCollisionPairsFromXML(model, geom, platform.description.srdf_xml, False)
    return model, geom


class CollisionChecker:
    def __init__(self, platform):
        self.platform = platform
        self.model, shared = platform.shared_model("collision", _robot_geometry)
        self.geom = shared.copy()  # this checker's own list of objects and pairs; meshes and model shared
        self.n_self_pairs = len(self.geom.collisionPairs)
        self._link_of = [self.model.frames[g.parentFrame].name for g in self.geom.geometryObjects]
        self.n_robot_geoms = self.geom.ngeoms
        self.bodies: dict[str, list[int]] = {}
        self._pairs_of: dict[tuple[str, frozenset[str]], list[int]] = {}  # (body, links) -> pair indices
        self._arm_idx = np.array([self.model.joints[self.model.getJointId(j)].idx_q for j in platform.arm_joints])
        self._q_ref = pin.neutral(self.model)
        self._gripper_idx = {j: self.model.joints[self.model.getJointId(j)].idx_q for j in platform.gripper.joints}
        self._posture: dict[str, float] | None = None  # the actuated joints' values last set
        self.set_gripper(platform.gripper.posture(platform.gripper.default_synergy, 0.0))
        self.T_B_W = np.linalg.inv(platform.T_W_B)
        self._clearance: dict[str, float] = {}  # environment body -> distance the arm keeps from it (keep_clear)
        self._rebuild_data()

    # -- environment --------------------------------------------------------------------------------------------
    def add_box(self, name: str, size, T_W: np.ndarray, ignore_links=()) -> None:
        """A box of full extents ``size`` (m) at pose ``T_W`` (world frame)."""
        self._add(name, coal.Box(*map(float, size)), T_W, ignore_links)

    def add_mesh(self, name: str, vertices: np.ndarray, faces: np.ndarray, T_W: np.ndarray, ignore_links=()) -> None:
        """A triangle mesh (object model) at pose ``T_W``; vertices in the mesh's own frame (m). Its BVH is built
        once per process and mesh (a 16k-face object: ~50 ms, once per behaviour activation before)."""
        self._add(name, _bvh(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int64)), T_W, ignore_links)

    def add_table(self, height: float = 0.0, size=(2.0, 2.0, 0.05), center_xy=(0.5, 0.0), name="table") -> None:
        """The support surface: its top at ``height``; the platform's base links rest on it and are not checked."""
        T = np.eye(4)
        T[:3, 3] = [center_xy[0], center_xy[1], height - size[2] / 2]
        self.add_box(name, size, T, ignore_links=self.platform.config.robot.base_links)

    def remove(self, name: str) -> None:
        if name not in self.bodies:
            raise NotFoundError(f"no environment body '{name}'; bodies: {sorted(self.bodies)}")
        self.geom.removeGeometryObject(name)
        del self.bodies[name]
        self._clearance.pop(name, None)
        self._rebuild_pairs()

    def move(self, name: str, T_W: np.ndarray) -> None:
        """Move an environment body without rebuilding the pairs (cheap)."""
        if name not in self.bodies:
            raise NotFoundError(f"no environment body '{name}'; bodies: {sorted(self.bodies)}")
        gid = self.geom.getGeometryId(name)
        self.geom.geometryObjects[gid].placement = pin.SE3(self.T_B_W @ T_W)
        self._rebuild_data()

    def _add(self, name, shape, T_W, ignore_links) -> None:
        if name in self.bodies or self.geom.existGeometryName(name):
            raise KinematicsError(f"an environment body named '{name}' already exists")
        T_W = np.asarray(T_W, dtype=float)
        if T_W.shape != (4, 4) or not np.all(np.isfinite(T_W)):
            raise KinematicsError(f"pose of '{name}' must be a finite 4x4 transform; found shape {T_W.shape}")
        obj = pin.GeometryObject(name, 0, 0, pin.SE3(self.T_B_W @ T_W), shape)
        self.geom.addGeometryObject(obj)
        self.bodies[name] = sorted(set(ignore_links))
        self._rebuild_pairs()

    def _rebuild_pairs(self) -> None:
        self._pairs_of.clear()
        pairs = list(self.geom.collisionPairs)[: self.n_self_pairs]
        self.geom.removeAllCollisionPairs()
        for p in pairs:
            self.geom.addCollisionPair(p)
        for name, ignored in self.bodies.items():
            gid = self.geom.getGeometryId(name)
            for r in range(self.n_robot_geoms):
                if self._link_of[r] not in ignored:
                    self.geom.addCollisionPair(pin.CollisionPair(r, gid))
        self._rebuild_data()

    def _rebuild_data(self) -> None:
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)
        self._broad_phase = pin.BroadPhaseManager_NaiveCollisionManager(self.model, self.geom, self.gdata)
        self._allowed: set[tuple[str, frozenset[str]]] = getattr(self, "_allowed", set())
        for body, links in self._allowed:
            self._toggle(body, links, active=False)
        if self._clearance:
            hand = self._hand
            for k, pair in enumerate(self.geom.collisionPairs):
                body = self._name(pair.second) if k >= self.n_self_pairs else None
                if body in self._clearance and self._link_of[pair.first] not in hand:
                    self.gdata.collisionRequests[k].security_margin = self._clearance[body]

    def wrist_and_hand_links(self) -> set[str]:
        """``gripper_links`` and every link rigidly attached to the last joint above them (the wrist flange, the
        palm): what must come close to the table to grasp a low object."""
        joint = self.model.frames[self.model.getFrameId(self.platform.config.arm.tcp.link)].parentJoint
        rigid = {
            self._link_of[k]
            for k, g in enumerate(self.geom.geometryObjects[: self.n_robot_geoms])
            if g.parentJoint == joint
        }
        return self.gripper_links() | rigid

    def keep_clear(self, body: str, metres: float) -> None:
        """Count the arm (every robot link but the wrist's and the hand's, ``wrist_and_hand_links``) as colliding
        with environment ``body`` when within ``metres`` of it. A path the model lets graze the table touches it
        on the arm that runs it: measured, a forearm 2 mm above the table in this model met it 6 mm deep in
        pybullet's execution (tracking error, collision shapes larger than the meshes); a real arm adds calibration
        error."""
        if body not in self.bodies:
            raise NotFoundError(f"no environment body '{body}'; bodies: {sorted(self.bodies)}")
        if not np.isfinite(metres) or metres < 0:
            raise KinematicsError(f"clearance from '{body}' must be a finite distance >= 0 m; found {metres}")
        self._hand = self.wrist_and_hand_links()
        self._clearance[body] = float(metres)
        self._rebuild_data()

    def allow_contact(self, body: str, links, allowed: bool = True) -> None:
        """Stop (or resume) checking ``links`` against environment ``body``: e.g. the fingers against the object
        once the grasp closes, where contact is the point."""
        key = (body, frozenset(links))
        if body not in self.bodies:
            raise NotFoundError(f"no environment body '{body}'; bodies: {sorted(self.bodies)}")
        self._toggle(body, key[1], active=not allowed)
        (self._allowed.add if allowed else self._allowed.discard)(key)

    def _toggle(self, body: str, links, active: bool) -> None:
        key = (body, frozenset(links))
        if key not in self._pairs_of:  # the pair list only changes with the bodies (_rebuild_pairs)
            gid = self.geom.getGeometryId(body)
            self._pairs_of[key] = [
                k
                for k, pair in enumerate(self.geom.collisionPairs)
                if pair.second == gid and self._link_of[pair.first] in links
            ]
        switch = self.gdata.activateCollisionPair if active else self.gdata.deactivateCollisionPair
        for k in self._pairs_of[key]:
            switch(k)

    def gripper_links(self) -> set[str]:
        """The TCP link and every link below it (the hand): the links allowed to touch a grasped object."""
        tcp = self.platform.config.arm.tcp.link
        model = self.model
        fid = model.getFrameId(tcp)
        joint = model.frames[fid].parentJoint
        below = {j for j in range(model.njoints) if j == joint or _descends(model, j, joint)}
        links = {tcp}
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint in below and f.parentJoint != joint:
                links.add(f.name)
        for k, g in enumerate(self.geom.geometryObjects[: self.n_robot_geoms]):
            if self._link_of[k] == tcp or g.parentJoint in below - {joint}:
                links.add(self._link_of[k])
        return links

    # -- configuration ------------------------------------------------------------------------------------------
    def set_gripper(self, posture: dict[str, float]) -> None:
        """Gripper joint values used by subsequent checks (default: the default synergy's pre-shape)."""
        actuated = {k: float(posture[k]) for k in self.platform.gripper.actuated}
        if actuated == self._posture:  # the filter sets it per trajectory: mostly the same
            return
        for j, v in self.platform.gripper.expand(actuated).items():
            self._q_ref[self._gripper_idx[j]] = v
        self._posture = actuated

    def _full_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self._arm_idx),) or not np.all(np.isfinite(q)):
            raise KinematicsError(
                f"{self.platform.name}: expected a finite arm configuration of shape "
                f"({len(self._arm_idx)},); found {q.shape}"
            )
        full = self._q_ref.copy()
        full[self._arm_idx] = q
        return full

    # -- queries ------------------------------------------------------------------------------------------------
    def in_collision(self, q: np.ndarray, exhaustive: bool = False) -> bool:
        """Whether ``q`` collides; ``exhaustive`` tests every pair without the broad phase (the plain reference)."""
        return self._hit(self._full_q(q), exhaustive)

    def in_collision_batch(self, Q: np.ndarray) -> np.ndarray:
        return np.array([self._hit(q) for q in self._full_qs(Q)], dtype=bool)

    def first_collision(self, Q: np.ndarray, exhaustive: bool = False) -> int:
        """Index of the first configuration of ``Q`` (k, n) in collision, or -1: a motion checked in order."""
        for k, q in enumerate(self._full_qs(Q)):
            if self._hit(q, exhaustive):
                return k
        return -1

    def _hit(self, full_q: np.ndarray, exhaustive: bool = False) -> bool:
        if exhaustive:
            return bool(pin.computeCollisions(self.model, self.data, self.geom, self.gdata, full_q, True))
        return bool(pin.computeCollisions(self.model, self.data, self._broad_phase, full_q, True))

    def _full_qs(self, Q: np.ndarray) -> np.ndarray:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if Q.ndim != 2 or Q.shape[1] != len(self._arm_idx) or not np.all(np.isfinite(Q)):
            raise KinematicsError(
                f"{self.platform.name}: expected finite arm configurations of shape (k, {len(self._arm_idx)}); "
                f"found {Q.shape}"
            )
        full = np.empty((len(Q), len(self._q_ref)))
        full[:] = self._q_ref
        full[:, self._arm_idx] = Q
        return full

    def robot_placements(self, q: np.ndarray) -> np.ndarray:
        """World poses (n_robot_geoms, 4, 4) of the robot's own geometries at ``q``, the gripper as last set: where
        each link is, for whoever must know it beyond a yes/no (``perception.self_filter``)."""
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, self._full_q(q))
        T_W_B = self.platform.T_W_B
        return np.stack([T_W_B @ self.gdata.oMg[k].homogeneous for k in range(self.n_robot_geoms)])

    def check(self, q: np.ndarray) -> CollisionReport:
        """Every colliding pair, named by link (robot) or body name (environment); a pair switched off
        (``allow_contact``) is not tested, and its result left from an earlier query is not read."""
        pin.computeCollisions(self.model, self.data, self.geom, self.gdata, self._full_q(q), False)
        report = CollisionReport(False)
        active = self.gdata.activeCollisionPairs
        for k, res in enumerate(self.gdata.collisionResults):
            if not active[k] or not res.isCollision():
                continue
            p = self.geom.collisionPairs[k]
            a, b = self._name(p.first), self._name(p.second)
            (report.self_pairs if k < self.n_self_pairs else report.environment_pairs).append((a, b))
            report.in_collision = True
        return report

    def _name(self, gid: int) -> str:
        return self._link_of[gid] if gid < self.n_robot_geoms else self.geom.geometryObjects[gid].name
