"""QD training: genome, rollouts, descriptor, the ME-scs rules, a short search, the Ray backend, repertoire files."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import platform_where

from qdgrasp.platforms import discover
from qdgrasp.skills.grasp.repertoire import Repertoire, RepertoireError, Trajectory
from qdgrasp.skills.grasp.train.archive import Elite, GridArchive
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import TOP_DOWN, EulerGenomeSpace, GenomeSpace
from qdgrasp.skills.grasp.train.search import TrainConfig, mutate, train

ROOT = Path(__file__).resolve().parents[1]


def arm_name() -> str:
    """The platform these training tests use: the first with a parallel gripper (the soup can fits it)."""
    return platform_where("with a parallel gripper", lambda p: p.config.gripper.kind == "parallel")


@pytest.fixture(scope="module")
def can_evaluator():
    ev = Evaluator(arm_name(), "tomato_soup_can")
    yield ev
    ev.close()


def _top_down_genome(ev: Evaluator) -> np.ndarray:
    P = np.eye(4)
    P[:3, :3] = TOP_DOWN
    P[:3, 3] = ev.obj.bounds.mean(axis=0)
    return ev.space.encode(P)


# -- genome ---------------------------------------------------------------------------------------------------------
def test_genome_decodes_inside_its_box_with_unique_orientations():
    space = GenomeSpace(np.array([[-0.05, -0.04, 0.0], [0.05, 0.04, 0.1]]), ("a", "b", "c", "d"))
    rng = np.random.default_rng(0)
    G = space.random(rng, 2000)
    picks = []
    for g in G:
        A, P, L, syn = space.decode(g)
        assert np.all(P[:3, 3] >= space.box[0] - 1e-12) and np.all(P[:3, 3] <= space.box[1] + 1e-12)
        assert np.allclose(P[:3, :3] @ P[:3, :3].T, np.eye(3), atol=1e-9)
        back = P[:3, :3].T @ (A[:3, 3] - P[:3, 3])
        assert space.approach_min - 1e-9 <= -back[2] <= space.approach_max + 1e-9
        assert L[2, 3] - P[2, 3] >= space.lift_min - 1e-9
        picks.append(syn)
    counts = np.array([picks.count(s) for s in space.synergies])
    assert counts.min() > 0.2 * len(G)  # uniform over synergies (the predecessor sampled 2/7, 1/7, 1/7, 3/7)


def test_encode_inverts_decode():
    space = GenomeSpace(np.array([[-0.05, -0.04, 0.0], [0.05, 0.04, 0.1]]), ("close",))
    P = np.eye(4)
    P[:3, :3] = TOP_DOWN
    P[:3, 3] = [0.01, -0.02, 0.05]
    _, P2, _, _ = space.decode(space.encode(P))
    np.testing.assert_allclose(P2, P, atol=1e-12)


def test_published_genome_decodes_its_via_points_inside_its_box_and_inverts():
    bounds = np.array([[-0.05, -0.04, 0.0], [0.05, 0.04, 0.1]])
    space = EulerGenomeSpace(bounds, ("a", "b", "c"))
    assert space.dim == 19
    rng = np.random.default_rng(0)
    picks = []
    for g in space.random(rng, 1000):
        *poses, syn = space.decode(g)
        for T in poses:
            assert np.all(T[:3, 3] >= space.box[0] - 1e-12) and np.all(T[:3, 3] <= space.box[1] + 1e-12)
            assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        picks.append(syn)
    assert min(picks.count(s) for s in space.synergies) > 0.25 * 1000
    # three independent orientations: the approach and the prehension of a random genome rarely agree
    A, P, _, _ = space.decode(space.random(rng, 1)[0])
    assert not np.allclose(A[:3, :3], P[:3, :3], atol=0.1)
    # the descriptor grid stays on the object (the published global bounds collapsed the UR5 archive)
    np.testing.assert_allclose(space.descriptor_box, [bounds[0] - 0.02, bounds[1] + 0.02])
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = TOP_DOWN, [0.01, -0.02, 0.05]
    A, P2, L, syn = space.decode(space.encode(P, approach=0.1, lift=0.15, synergy="b"))
    np.testing.assert_allclose(P2, P, atol=1e-12)
    np.testing.assert_allclose(A[:3, 3], [0.01, -0.02, 0.15], atol=1e-12)  # 0.1 m back along the TCP's z
    np.testing.assert_allclose(L[:3, 3], [0.01, -0.02, 0.20], atol=1e-12)
    assert syn == "b"


@pytest.mark.parametrize("space_cls", [GenomeSpace, EulerGenomeSpace])
def test_with_orientation_sets_every_via_point(space_cls):
    """How a first population is seeded with top-down TCPs (``--init topdown``), in either encoding."""
    from scipy.spatial.transform import Rotation

    space = space_cls(np.array([[-0.05, -0.04, 0.0], [0.05, 0.04, 0.1]]), ("close",))
    rng = np.random.default_rng(1)
    R = Rotation.random(20, random_state=2).as_matrix()
    for g, r in zip(space.with_orientation(space.random(rng, 20), R), R, strict=True):
        for T in space.decode(g)[:3]:
            np.testing.assert_allclose(T[:3, :3], r, atol=1e-9)


# -- rollouts -------------------------------------------------------------------------------------------------------
def test_scripted_good_grasp_succeeds_and_is_deterministic(can_evaluator):
    g = _top_down_genome(can_evaluator)
    a, b = can_evaluator.evaluate(g), can_evaluator.evaluate(g)
    assert a.success, a.reason
    assert a.quality > 0 and a.closing_index > 0 and len(a.tcp_poses) > 10
    np.testing.assert_array_equal(a.tcp_poses, b.tcp_poses)
    np.testing.assert_array_equal(a.descriptor, b.descriptor)


def test_a_miss_fails(can_evaluator):
    """The table strike and the knocked-into-the-air cases run at the episode level (tests/test_sim_grasps.py)."""
    P = np.eye(4)
    P[:3, :3] = TOP_DOWN
    P[:3, 3] = can_evaluator.obj.bounds[1] + [0.015, 0.015, -0.05]  # beside the can
    miss = can_evaluator.evaluate(can_evaluator.space.encode(P))
    assert not miss.success and miss.quality == 0.0


def test_descriptor_is_object_relative():
    """Moving the object and the genome together (the genome lives in the object frame) keeps the descriptor."""
    here = Evaluator(arm_name(), "tomato_soup_can", o_sim_xy=(0.55, 0.0), o_sim_yaw=0.0)
    there = Evaluator(arm_name(), "tomato_soup_can", o_sim_xy=(0.45, 0.15), o_sim_yaw=0.6)
    try:
        g = _top_down_genome(here)
        a, b = here.evaluate(g), there.evaluate(g)
        assert a.success and b.success
        np.testing.assert_allclose(a.descriptor, b.descriptor, atol=3e-3)
        assert not np.allclose(a.tcp_poses[0], b.tcp_poses[0], atol=1e-2)  # the world trajectories do differ
    finally:
        here.close()
        there.close()


def test_the_same_grasp_in_the_published_encoding_succeeds_alike(can_evaluator):
    published = Evaluator(arm_name(), "tomato_soup_can", encoding="published")
    try:
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = TOP_DOWN, can_evaluator.obj.bounds.mean(axis=0)
        a = can_evaluator.evaluate(can_evaluator.space.encode(P))
        b = published.evaluate(published.space.encode(P))
        assert a.success and b.success, (a.reason, b.reason)
        np.testing.assert_allclose(a.descriptor, b.descriptor, atol=1e-6)
    finally:
        published.close()


def test_replay_of_the_recorded_poses_succeeds(can_evaluator):
    ev = can_evaluator.evaluate(_top_down_genome(can_evaluator))
    again = can_evaluator.replay(ev.tcp_poses, ev.closing_index, ev.synergy)
    assert again.success, again.reason


# -- the ME-scs rules -------------------------------------------------------------------------------------------------
def _elite(success, quality, d=(0.0, 0.0, 0.0), tag=0):
    return Elite(np.array([float(tag)]), success, quality, np.array(d, float))


@pytest.mark.parametrize(
    ("elite", "child", "taken"),
    [
        (None, (False, 0.0), True),  # empty cell: insert
        ((False, 0.0), (True, 0.1), True),  # child successful, elite not: replace
        ((True, 0.9), (False, 0.0), False),  # child failed, elite successful: keep
        ((True, 0.5), (True, 0.6), True),  # both successful: the fitter
        ((True, 0.6), (True, 0.5), False),
    ],
)
def test_insertion_rules(elite, child, taken):
    archive = GridArchive([-1, -1, -1], [1, 1, 1], (4, 4, 4))
    rng = np.random.default_rng(0)
    if elite is not None:
        archive.insert(_elite(*elite, tag=1), rng)
    assert archive.insert(_elite(*child, tag=2), rng) is taken
    assert archive.cells[archive.index([0, 0, 0])].genome[0] == (2 if taken else 1)


def test_both_failed_replaces_with_probability_one_half():
    rng = np.random.default_rng(0)
    taken = 0
    for i in range(2000):
        archive = GridArchive([-1, -1, -1], [1, 1, 1], (2, 2, 2))
        archive.insert(_elite(False, 0.0, tag=1), rng)
        taken += archive.insert(_elite(False, 0.0, tag=2), rng)
        del i
    assert 0.45 < taken / 2000 < 0.55


def test_selection_prefers_successes():
    rng = np.random.default_rng(0)
    archive = GridArchive([0, 0, 0], [1, 1, 1], (50, 50, 1))
    for i in range(50):
        archive.insert(_elite(i < 5, 0.5, d=((i + 0.5) / 50, 0.5, 0.5), tag=i), rng)
    few = archive.select(20, rng)  # 5 successes < N: all of them, plus uniform draws from the whole archive
    assert sum(e.success for e in few[:5]) == 5 and len(few) == 20
    for i in range(50, 200):
        archive.insert(_elite(True, 0.5, d=((i % 50 + 0.5) / 50, (i // 50 + 0.5) / 50, 0.1), tag=i), rng)
    many = archive.select(50, rng)
    assert all(e.success for e in many)
    rand = archive.select(400, rng, success_greedy=False)
    assert any(not e.success for e in rand)


def test_mutation_touches_about_30_percent_of_genes_and_stays_in_bounds():
    rng = np.random.default_rng(0)
    parents = np.zeros((1000, 13))
    kids = mutate(parents, rng, 0.5, 0.3)
    assert 0.27 < np.mean(kids != 0) < 0.33
    assert np.all(np.abs(mutate(np.ones((100, 13)), rng, 5.0, 1.0)) <= 1.0)


# -- search ---------------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_short_me_scs_run_finds_successes_and_resumes(tmp_path):
    # the soup can: ME-scs finds its first successes within 50 evaluations (19 cells at 300 for seed 1), where the
    # mug needed thousands; what is checked is the search and its resume, not how hard an object is
    ck = tmp_path / "run.ckpt"
    cfg = TrainConfig(
        arm_name(),
        "tomato_soup_can",
        budget=300,
        population=50,
        workers=2,
        seed=1,
        checkpoint=str(ck),
        checkpoint_every=100,
    )
    result = train(cfg)
    assert result.archive.n_success >= 1
    assert result.evaluations == 300
    # resume: a finished run resumed with a larger budget continues from the checkpoint, not from scratch
    more = train(TrainConfig(**{**cfg.__dict__, "budget": 400}), resume=True)
    assert more.evaluations == 400 and more.archive.n_success >= result.archive.n_success
    assert more.history[: len(result.history)] == result.history


@pytest.mark.slow
def test_ray_backend_gives_the_same_archive_as_the_local_pool():
    ray = pytest.importorskip("ray")
    local = train(TrainConfig(arm_name(), "tomato_soup_can", budget=200, population=50, workers=2, seed=3))
    try:
        distributed = train(
            TrainConfig(arm_name(), "tomato_soup_can", budget=200, population=50, workers=2, seed=3, cluster="local")
        )
    finally:
        ray.shutdown()
    a, b = local.archive.state(), distributed.archive.state()
    assert [c for c, *_ in a] == [c for c, *_ in b]
    for (_, ga, sa, qa, da, _), (_, gb, sb, qb, db, _) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ga, gb)
        assert sa == sb and qa == qb
        np.testing.assert_array_equal(da, db)


def test_bad_training_requests_are_refused():
    from qdgrasp.errors import ConfigError

    with pytest.raises(ConfigError, match="me-scs"):
        TrainConfig("fr3", "mug", algorithm="cma-me")
    with pytest.raises(ConfigError, match="positive"):
        TrainConfig("fr3", "mug", budget=0)
    with pytest.raises(ConfigError, match="compact, published"):
        TrainConfig("fr3", "mug", encoding="quaternion")


# -- repertoire files -------------------------------------------------------------------------------------------------
def _toy_repertoire() -> Repertoire:
    rng = np.random.default_rng(0)
    trajs = [
        Trajectory(
            np.tile(np.eye(4), (5 + i, 1, 1)),
            "close",
            2,
            0.5 + 0.01 * i,
            True,
            rng.normal(size=3),
            float("nan"),
            rng.uniform(-1, 1, 12),
        )
        for i in range(4)
    ]
    return Repertoire("fr3", "mug", np.eye(4), trajs, {"algorithm": "me-scs"})


def test_repertoire_round_trip(tmp_path):
    rep = _toy_repertoire()
    path = rep.save(tmp_path / "mug.npz")
    back = Repertoire.load(path, platform="fr3", obj="mug")
    assert len(back) == 4 and back.meta["algorithm"] == "me-scs"
    for a, b in zip(rep, back, strict=True):
        np.testing.assert_array_equal(a.tcp_poses, b.tcp_poses)
        assert a.synergy == b.synergy and a.closing_index == b.closing_index and a.quality == b.quality


def test_repertoire_errors(tmp_path):
    path = _toy_repertoire().save(tmp_path / "mug.npz")
    with pytest.raises(RepertoireError, match="platform 'fr3', not 'ur5_sih'"):
        Repertoire.load(path, platform="ur5_sih")
    with pytest.raises(RepertoireError, match="object 'mug', not 'bowl'"):
        Repertoire.load(path, obj="bowl")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(path.read_bytes()[:200])
    with pytest.raises(RepertoireError, match="not a readable"):
        Repertoire.load(corrupt)
    with pytest.raises(RepertoireError, match="no such"):
        Repertoire.load(tmp_path / "missing.npz")
    newer = tmp_path / "newer.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays.pop("header")))
    header["version"] = 99
    np.savez(newer, header=np.array(json.dumps(header)), **arrays)
    with pytest.raises(RepertoireError, match="newer qdgrasp"):
        Repertoire.load(newer)
    assert zipfile.is_zipfile(path)


SHIPPED = sorted(f for folder in discover().values() for f in (folder / "repertoires").glob("*.npz"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SHIPPED, ids=[f"{p.parent.parent.name}-{p.stem}" for p in SHIPPED])
def test_shipped_repertoire_replays(path):
    platform = path.parent.parent.name
    rep = Repertoire.load(path, platform=platform, obj=path.stem.split("@")[0])  # <obj>@<face>.npz: a resting face
    # 100 is the target; files made before the start-pose check and pruned of its misses keep 60 or more until
    # retrained (docs/benchmarks.md lists them)
    assert len(rep) >= 60, "a shipped repertoire keeps at least 60 verified trajectories"
    assert len(rep.cells()) >= 60, "in distinct descriptor cells"
    ev = Evaluator.at_repertoire(rep)
    try:
        np.testing.assert_allclose(ev.T_W_Osim, rep.T_W_Osim, atol=1e-6)
        sample = np.random.default_rng(0).choice(len(rep), size=min(10, len(rep)), replace=False)
        wins = sum(
            ev.replay(
                rep.trajectories[i].tcp_poses, rep.trajectories[i].closing_index, rep.trajectories[i].synergy
            ).success
            for i in sample
        )
    finally:
        ev.close()
    assert wins / len(sample) >= 0.9


def test_a_chunk_gives_the_same_results_after_other_chunks_as_in_a_new_world():
    # restoreState leaves the object's contact pairs with the history of the episodes since, so a genome's result
    # depended on the genomes before it in its world (mug, 30 mutated successes in reverse order: another descriptor
    # for 16, another quality for 10), and a seed's archive on how genomes were dealt to workers. Training's tasks
    # (workers.chunks) start from a fresh world, so a task's results are the same whoever runs it after whatever.
    from qdgrasp.skills.grasp.train.workers import CHUNK, evaluate_chunk

    rep = Repertoire.load(ROOT / "platforms" / arm_name() / "repertoires" / "mug.npz")
    parents = np.array([t.genome for t in rep.trajectories if t.genome is not None][:CHUNK])
    genomes = mutate(np.vstack([parents, parents]), np.random.default_rng(0), 0.5, 0.3)  # near grasps: contacts
    key = lambda e: (e.success, e.reason, e.quality, None if e.descriptor is None else tuple(e.descriptor))  # noqa: E731
    used, new = Evaluator(arm_name(), "mug"), Evaluator(arm_name(), "mug")
    try:
        evaluate_chunk(used, genomes[:CHUNK])
        after = [key(e) for e in evaluate_chunk(used, genomes[CHUNK:])]
        alone = [key(e) for e in evaluate_chunk(new, genomes[CHUNK:])]
    finally:
        used.close()
        new.close()
    assert any(k[0] for k in after) or any(k[3] is not None for k in after)  # episodes that touched the mug
    assert after == alone
