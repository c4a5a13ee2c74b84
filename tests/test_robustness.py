"""Robustness scores: randomised executions of a recorded grasp (poses in reach the trajectory is adapted to and the
filter's path there, pose error it is not adapted to, friction and mass), and a face-trained scene."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pybullet as pb
import pytest
from conftest import platform_where, shipped_repertoire

from qdgrasp.skills.grasp.feasibility import FeasibilityFilter
from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.scene import collision_scene
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import TOP_DOWN
from qdgrasp.skills.grasp.train.robustness import Randomisation, path_filter, score_trajectory

STILL = Randomisation(shift_m=0, shift_deg=0, noise_m=0, noise_deg=0, friction=0, mass=0)


@pytest.fixture(scope="module")
def grasp():
    """A top-down grasp of the soup can that succeeds at O_sim, on the first platform with a parallel gripper."""
    ev = Evaluator(
        platform_where("with a parallel gripper", lambda p: p.config.gripper.kind == "parallel"), "tomato_soup_can"
    )
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = TOP_DOWN, ev.obj.bounds.mean(axis=0)
    e = ev.evaluate(ev.space.encode(P))
    assert e.success, e.reason
    yield ev, path_filter(ev), SimpleNamespace(tcp_poses=e.tcp_poses, closing_index=e.closing_index, synergy=e.synergy)
    ev.close()


def _dynamics(ev):
    info = pb.getDynamicsInfo(ev.world.object_body(ev.obj.name), -1, physicsClientId=ev.world.client)
    return info[0], info[1]


def test_without_randomisation_every_trial_replays_the_grasp(grasp):
    ev, filt, t = grasp
    assert score_trajectory(ev, filt, t, 2, np.random.default_rng(0), STILL) == 2


def test_a_trial_runs_only_along_a_path_the_filter_accepts(grasp):
    ev, _, t = grasp
    # the table 40 cm above the object: no path anywhere, so no trial runs, though the grasp holds at O_sim
    blocked = FeasibilityFilter(ev.platform, collision_scene(ev.platform, ev.world.table_height + 0.4))
    assert score_trajectory(ev, blocked, t, 2, np.random.default_rng(0), STILL) == 0


def test_randomised_trials_restore_the_object_and_count_failures(grasp):
    ev, filt, t = grasp
    before = _dynamics(ev)
    wins = score_trajectory(ev, filt, t, 2, np.random.default_rng(1), Randomisation())
    assert 0 <= wins <= 2 and _dynamics(ev) == before
    # a pose error the trajectory is not adapted to, far larger than the can: the gripper closes on nothing
    far = Randomisation(shift_m=0, shift_deg=0, noise_m=0.25, noise_deg=0, friction=0, mass=0)
    assert score_trajectory(ev, filt, t, 2, np.random.default_rng(2), far) == 0
    assert _dynamics(ev) == before


def test_a_face_scene_rests_the_object_on_that_face():
    ev = Evaluator(
        platform_where("with a parallel gripper", lambda p: p.config.gripper.kind == "parallel"), "mug", face=3
    )
    try:
        assert ev.face == 3 and ev.T_W_Osim[2, 2] < -0.99  # upside down
    finally:
        ev.close()


def test_score_then_show_prints_the_distribution_and_faces(tmp_path):
    _, path = shipped_repertoire("mug")
    rep = Repertoire.load(path)
    small = tmp_path / "mug.npz"
    Repertoire(rep.platform, rep.object, rep.T_W_Osim, rep.trajectories[:2], rep.meta).save(small)
    cmd = [sys.executable, "-m", "qdgrasp.skills.cli", "repertoire"]
    score = [*cmd, "score", str(small), "--workers", "1"]
    first = subprocess.run([*score, "--trials", "2", "--confirm", "0"], capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    scored = Repertoire.load(small)
    assert scored.meta["robustness_trials_each"] == [2, 2] and all(t.robustness in (0.0, 0.5, 1.0) for t in scored)
    lo, hi = scored.robustness_interval()
    assert np.all(lo <= [t.robustness for t in scored]) and np.all(hi >= [t.robustness for t in scored])
    # confirmation: 2 more for the best 20 % (here 1 of 2), the first pass kept
    more = subprocess.run([*score, "--trials", "0", "--confirm", "2"], capture_output=True, text=True, timeout=600)
    assert more.returncode == 0, more.stderr
    confirmed = Repertoire.load(small)
    assert sorted(confirmed.meta["robustness_trials_each"]) == [2, 4]
    best = int(np.argmax(np.nan_to_num(lo, nan=-1)))
    assert confirmed.meta["robustness_trials_each"][best] == 4
    assert confirmed.trajectories[1 - best].robustness == scored.trajectories[1 - best].robustness
    show = subprocess.run([*cmd, "show", str(small)], capture_output=True, text=True, timeout=60)
    assert "robustness (2 randomised replays each, 1 best confirmed with 2 more)" in show.stdout
    assert "robustness distribution" in show.stdout
    assert "moved up to 35 cm and 15 deg, executed along the filter's path" in show.stdout
    assert "face 0 of" in show.stdout
    faces = subprocess.run([*cmd, "faces", "mug"], capture_output=True, text=True, timeout=60)
    assert faces.returncode == 0 and f"{rep.platform}:mug.npz" in faces.stdout.splitlines()[1]
