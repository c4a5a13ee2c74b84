"""An adapted, filtered and planned trajectory executes in simulation and ends in a grasp."""

from __future__ import annotations

import numpy as np
import pybullet as pb
from conftest import shipped_repertoire

from qdgrasp.objects import load_object
from qdgrasp.platforms import load_platform
from qdgrasp.sim.sim_driver import SimDriver
from qdgrasp.sim.world import World
from qdgrasp.skills.grasp.adapt import adapt
from qdgrasp.skills.grasp.execution import make_plan
from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
from qdgrasp.skills.grasp.repertoire import Repertoire


def test_planned_adapted_grasp_lifts_the_mug_at_a_new_pose():
    name, repertoire = shipped_repertoire("mug")
    p = load_platform(name)
    rep = Repertoire.load(repertoire, platform=name, obj="mug")
    T_W_O = rep.T_W_Osim.copy()
    c, s = np.cos(0.5), np.sin(0.5)
    T_W_O[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T_W_O[:3, :3]
    T_W_O[:2, 3] = [0.45, 0.25]  # moved 30 cm and turned 29 degrees from where the repertoire was trained
    mug = load_object("mug")
    checker = p.collision()
    checker.add_table(0.0)
    checker.add_mesh("mug", mug.mesh.vertices, mug.mesh.faces, T_W_O)
    filt = FeasibilityFilter(p, checker, object_body="mug")
    order = np.argsort([-t.quality for t in rep.trajectories])
    with World(p) as world:
        world.add_object("mug", T_W_O)
        world.step(120)
        with SimDriver(p, world=world) as driver:
            for k in order[:15]:  # best quality first, as the grasp skill selects
                t = rep.trajectories[k]
                v = filt.filter_batch([adapt(t.tcp_poses, rep.T_W_Osim, T_W_O)], [t.closing_index], [t.synergy])[0]
                if v.feasible:
                    break
            assert v.feasible, "no feasible trajectory among the best 15 at a reachable pose"
            plan = make_plan(checker, v, t.synergy, driver.read_state().q)
            before = world.object_pose("mug")
            driver.execute(plan.approach)
            moved = np.linalg.norm(world.object_pose("mug")[:3, 3] - before[:3, 3])
            assert moved < 2e-3, "the approach must not touch the object"
            assert not any(
                cp[3] not in (-1,) for cp in pb.getContactPoints(world.robot, world.table, physicsClientId=world.client)
            )
            driver.execute(plan.reach)
            driver.command_gripper(t.synergy, 1.0, duration=0.8)
            driver.execute(plan.lift)
            world.step(240)
            lift = world.object_pose("mug")[2, 3] - before[2, 3]
            assert lift > 0.03, f"the mug should be lifted (rose {lift * 1e3:.0f} mm)"
            assert world.contacts(world.robot, world.object_body("mug")), "and still in the hand"
