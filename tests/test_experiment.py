"""The adaptation experiment and the train / repertoire commands, run as a user runs them (small sizes)."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import platform_where, shipped_repertoire

from qdgrasp.skills.grasp.repertoire import Repertoire

QDGRASP = [sys.executable, "-m", "qdgrasp.skills.cli"]
ROOT = Path(__file__).resolve().parents[1]


def test_bench_adapt_writes_heatmaps_csv_and_the_execution_check(tmp_path):
    out = tmp_path / "adapt"
    proc = subprocess.run(
        [
            *QDGRASP,
            "bench",
            "adapt",
            "--objects",
            "mug",
            "--grid",
            "6",
            "--heights",
            "0",
            "--trajectories",
            "3",
            "--execute",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "mug_translation_z0.0.png").stat().st_size > 1000
    assert (out / "mug_rotation_z0.0.png").stat().st_size > 1000
    with open(out / "adaptation.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["kind"] for r in rows} == {"translation", "rotation"}
    counts = np.array([int(r["valid"]) for r in rows])
    maxima = np.array([int(r["max"]) for r in rows])
    assert np.all((counts >= 0) & (counts <= maxima)) and counts.sum() > 0 and (counts < maxima).any()
    summary = json.loads((out / "adaptation.json").read_text())
    ex = summary["objects"]["mug"]["execution"]
    assert ex["executed"] > 0 and 0.0 <= ex["success_adapted"] <= 1.0 and ex["strategy"] == "robust"
    assert sum(ex["trajectories_used"].values()) == ex["executed"]  # which trajectory ran where, and each miss
    assert len(ex["missed"]) == round(ex["executed"] * (1 - ex["success_adapted"]))
    assert all({"trajectory", "moved_xy_m", "why"} <= set(m) for m in ex["missed"])


def test_bench_adapt_sim_check_decides_what_is_executed(tmp_path):
    """With the check's object 15 cm off the truth no candidate can grasp it there: checking all 3 candidates, every
    pose is refused and nothing runs at the new pose (counted as failures): the check decides what is executed."""
    out = tmp_path / "adapt"
    args = ["--objects", "mug", "--grid", "6", "--heights", "0", "--trajectories", "3", "--execute", "2"]
    proc = subprocess.run(
        [*QDGRASP, "bench", "adapt", *args, "--sim-check", "3", "--estimate-error", "150,0", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    ex = json.loads((out / "adaptation.json").read_text())["objects"]["mug"]["execution"]
    assert ex["sim_check"] == 3 and ex["estimate_error"] == [150.0, 0.0]
    assert ex["executed"] == 2 and ex["all_candidates_refused"] == 2 and ex["success_adapted"] == 0.0
    assert 2 <= ex["checks"] <= 6


def test_train_then_show_and_plot(tmp_path):
    name = platform_where("with a parallel gripper", lambda p: p.config.gripper.kind == "parallel")
    rep = tmp_path / "can.npz"
    proc = subprocess.run(
        [
            *QDGRASP,
            "train",
            "--platform",
            name,
            "--object",
            "tomato_soup_can",
            "--budget",
            "200",
            "--workers",
            "2",
            "--out",
            str(rep),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    assert "verified trajectories" in proc.stdout and rep.exists()
    assert not rep.with_suffix(".ckpt").exists()
    show = subprocess.run([*QDGRASP, "repertoire", "show", str(rep)], capture_output=True, text=True, timeout=60)
    assert show.returncode == 0 and f"platform {name}, object tomato_soup_can" in show.stdout
    assert "(compact genome, seed 0)" in show.stdout
    plot = subprocess.run(
        [*QDGRASP, "repertoire", "plot", str(rep), "--out", str(tmp_path / "can.png")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert plot.returncode == 0 and (tmp_path / "can.png").stat().st_size > 1000
    bad = subprocess.run(
        [*QDGRASP, "repertoire", "show", str(tmp_path / "nope.npz")], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "no such repertoire file" in bad.stderr


def test_repertoire_verify_drops_what_no_longer_succeeds(tmp_path):
    """Three shipped grasps and one moved 10 cm off the can: ``verify`` names the bad one, ``--write`` drops it
    and the header's per-trajectory trial counts with it."""
    rep = Repertoire.load(shipped_repertoire("tomato_soup_can")[1])
    good = rep.trajectories[:3]
    off = np.eye(4)
    off[1, 3] = 0.10
    bad = dataclasses.replace(good[0], tcp_poses=off @ good[0].tcp_poses)
    meta = {**rep.meta, "robustness_trials_each": [10, 30, 20, 10]}
    path = Repertoire(rep.platform, rep.object, rep.T_W_Osim, [good[0], bad, *good[1:]], meta).save(tmp_path / "c.npz")
    check = subprocess.run([*QDGRASP, "repertoire", "verify", str(path)], capture_output=True, text=True, timeout=300)
    assert check.returncode == 1 and "3/4 trajectories replay successfully; failed: [1]" in check.stdout
    fix = subprocess.run(
        [*QDGRASP, "repertoire", "verify", str(path), "--write"], capture_output=True, text=True, timeout=300
    )
    assert fix.returncode == 0, fix.stderr
    again = Repertoire.load(path)
    assert len(again) == 3 and again.meta["dropped_on_reverify"] == 1
    assert again.meta["robustness_trials_each"] == [10, 20, 10]


def test_the_grid_is_in_the_paper_frame():
    """Issue 14 item 4: the paper's grid has y pointing away from the robot and x lateral, so in the base frame of a
    robot facing +x it spans x in [0.2, 0.9], y in [-0.4, 0.4], and the training pose (0.55, 0) lies inside it; the
    rotation grid's tilt (about the paper's y) is about the base's x."""
    from scipy.spatial.transform import Rotation

    from qdgrasp.platforms import load_platform
    from qdgrasp.skills.grasp.experiment import grid_pairs, paper_to_base

    np.testing.assert_allclose(paper_to_base([0.1, 0.5, 0.2]), [0.5, -0.1, 0.2])
    name, shipped = shipped_repertoire("mug")
    p = load_platform(name)
    rep = Repertoire.load(shipped)
    xy = grid_pairs(rep, "translation", 11, 0.0, [0], p.T_W_B).poses[:, :2, 3]
    np.testing.assert_allclose(xy.min(axis=0), [0.2, -0.4])
    np.testing.assert_allclose(xy.max(axis=0), [0.9, 0.4])
    assert np.min(np.linalg.norm(xy - rep.T_W_Osim[:2, 3], axis=1)) < 1e-5  # (0.55, 0) is a grid point
    rot = grid_pairs(rep, "rotation", 4, 0.0, [0], p.T_W_B).poses
    tilt = Rotation.from_matrix(rot[3, :3, :3] @ rep.T_W_Osim[:3, :3].T)  # pi/6 about the paper's y, no turn
    np.testing.assert_allclose(tilt.as_rotvec(), [np.pi / 6, 0, 0], atol=1e-9)


def test_the_bench_takes_a_resting_face_after_the_name():
    from qdgrasp.platforms import load_platform
    from qdgrasp.skills.grasp.experiment import _bench_repertoire

    name, shipped = shipped_repertoire("mug")
    p = load_platform(name)
    assert _bench_repertoire(p, "mug").meta == Repertoire.load(shipped).meta
    for f in p.folder.glob("repertoires/mug@*.npz"):
        face = int(f.stem.split("@")[1])
        assert _bench_repertoire(p, f"mug@{face}").face == face
