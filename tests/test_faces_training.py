"""Training a repertoire for a face the object's mesh does not stand on: the lift goes up in the world (not along
the object's z, which lies sideways on such a face), and the search can start from another face's repertoire."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PLATFORMS

from qdgrasp.errors import ConfigError
from qdgrasp.objects import load_object, rest_pose
from qdgrasp.objects.faces import face_of
from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.repertoire import Repertoire, find_repertoire
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import GenomeSpace, genome_space
from qdgrasp.skills.grasp.train.search import TrainConfig, seed_genomes, train

BOUNDS = np.array([[-0.05, -0.04, 0.0], [0.05, 0.04, 0.1]])


def _shipped(platform: str, obj: str):
    path = load_platform(platform).folder / "repertoires" / f"{obj}.npz"
    if not path.is_file():
        pytest.skip(f"{platform} ships no {obj} repertoire")
    return path


def test_the_lift_follows_up_and_is_unchanged_for_the_objects_z():
    rng = np.random.default_rng(0)
    plain = GenomeSpace(BOUNDS, ("close",))
    up = np.array([0.6, -0.8, 0.0])
    side = genome_space("compact", BOUNDS, ("close",), up)
    for g in plain.random(rng, 200):
        _, P, L, _ = plain.decode(g)
        lat, rise = g[10:12] * plain.lateral, plain.lift_min + (g[9] + 1.0) / 2.0 * (plain.lift_max - plain.lift_min)
        np.testing.assert_array_equal(L[:3, 3], P[:3, 3] + np.array([lat[0], lat[1], rise]))  # as trained before
        _, P, L, _ = side.decode(g)
        assert (L[:3, 3] - P[:3, 3]) @ up == pytest.approx(rise, abs=1e-12)
        assert np.linalg.norm(L[:3, 3] - P[:3, 3] - rise * up) <= np.sqrt(2) * side.lateral + 1e-12


@pytest.mark.parametrize("name", PLATFORMS)
def test_on_its_side_the_mug_is_lifted_straight_up_in_the_world(name):
    ev = Evaluator(name, "mug", face=1)
    try:
        assert abs(ev.space.up_O[2]) < 0.5  # the object's z lies sideways on this face
        for g in ev.space.random(np.random.default_rng(1), 50):
            (_, P, L), _ = ev.waypoints_W(g)
            assert L[2, 3] - P[2, 3] >= ev.space.lift_min - 1e-9
    finally:
        ev.close()


def test_seeds_must_be_the_same_platform_object_and_encoding():
    path = _shipped(PLATFORMS[0], "mug")
    with pytest.raises(ConfigError, match="seeds must come from"):
        seed_genomes(str(path), TrainConfig(PLATFORMS[0], "bowl"), 12)
    with pytest.raises(ConfigError, match="encoding"):
        seed_genomes(str(path), TrainConfig(PLATFORMS[0], "mug", encoding="published"), 19)


# The five-fingered hand's standing-mug grasps (the 136 left once starts inside the mug were refused) grasp none
# of the mug on its side: its face repertoire is seeded from the face's own earlier file instead.
NO_TRANSFER = {"ur5_sih": "the SIH hand's standing-mug grasps do not grasp the lying mug (0 of 136)"}


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(reason=NO_TRANSFER[n], strict=True)) if n in NO_TRANSFER else n
        for n in PLATFORMS
    ],
)
def test_the_standing_mugs_repertoire_seeds_grasps_of_the_mug_on_its_side(name):
    # random genomes found no grasp of the lying mug in 900 evaluations; the standing repertoire's genomes, the same
    # grasps of the mug turned with it, grasp it within their first generation (on the FR3)
    path = _shipped(name, "mug")
    budget = len(Repertoire.load(path))  # the seeds and nothing else
    cfg = TrainConfig(name, "mug", budget, face=1, seed_from=str(path), workers=1, population=50)
    result = train(cfg)
    assert result.evaluations == budget
    assert result.archive.n_success >= 3
    assert all(e.payload.success for e in result.archive.successes())


@pytest.mark.parametrize("name", PLATFORMS)
def test_a_mug_lying_on_its_side_finds_its_shipped_face_repertoire(name):
    platform = load_platform(name)
    if not (platform.folder / "repertoires" / "mug@1.npz").is_file():
        pytest.skip(f"{name} ships no repertoire of the mug on its side")
    obj = load_object("mug")
    for yaw in (0.0, 1.0, 2.5):
        T = rest_pose(obj, (0.5, 0.1), yaw, face=1)
        rep = find_repertoire(platform, "mug", face_of(obj, T))
        assert rep.face == 1 and len(rep) >= 60 and rep.meta["seed_from"]
