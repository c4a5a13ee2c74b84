"""Resting faces: the stable poses of the catalogue objects up to their symmetry, the face a pose rests on, and the
repertoire of that face (one file per face in a platform's repertoires folder)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import PLATFORMS, shipped_repertoire
from scipy.spatial.transform import Rotation

from qdgrasp.objects import load_object, rest_pose
from qdgrasp.objects.faces import MIN_PROBABILITY, face_of, stable_faces
from qdgrasp.platforms import load_platform
from qdgrasp.skills.grasp.faces import repertoire_for_pose
from qdgrasp.skills.grasp.repertoire import (
    NoFaceRepertoire,
    Repertoire,
    RepertoireError,
    find_repertoire,
    repertoire_files,
)
from qdgrasp.skills.tree import Failure

SHIPPED = ["mug", "power_drill", "bowl", "pudding_box", "tomato_soup_can"]


@pytest.mark.parametrize("name", SHIPPED)
def test_faces_are_probable_distinct_and_ordered(name):
    faces = stable_faces(name)
    p = [f.probability for f in faces]
    assert len(faces) >= 2 and min(p) >= MIN_PROBABILITY and p == sorted(p, reverse=True) and sum(p) <= 1 + 1e-9
    for f in faces:
        assert abs(np.linalg.norm(f.normal) - 1) < 1e-9
        np.testing.assert_allclose(f.R_rest @ f.normal, [0, 0, -1], atol=1e-6)  # R_rest puts the normal down


def test_symmetry_merges_faces():
    # a can: its side (every facet of the cylinder) and its lids (the same shape up and down) are two faces
    can = stable_faces("tomato_soup_can")
    assert len(can) == 2 and can[0].probability > 0.5  # on its side, mostly
    # a box: the large faces, the long edges, the ends; each pair of opposite faces is one face by symmetry
    assert len(stable_faces("pudding_box")) == 3
    # the mug has no symmetry: standing and upside down are two faces
    normals = [np.round(f.normal[2]) for f in stable_faces("mug")]
    assert normals[0] == -1 and 1 in normals


@pytest.mark.parametrize("name", SHIPPED)
def test_face_of_a_resting_pose_is_its_face_whatever_the_yaw_and_symmetric_equivalent(name):
    obj = load_object(name)
    S = obj.symmetry.transforms()
    for f in stable_faces(obj):
        for yaw in (0.0, 1.0, -2.5):
            T = rest_pose(obj, (0.5, 0.1), yaw, face=f.index)
            assert face_of(obj, T) == f.index
            assert face_of(obj, T @ S[-1]) == f.index  # the same physical pose, named otherwise
            tilt = np.eye(4)
            tilt[:3, :3] = Rotation.from_rotvec([0.1, 0.0, 0.0]).as_matrix()  # 6 degrees of perception error
            assert face_of(obj, tilt @ T) == f.index


def test_rest_pose_rejects_a_face_the_object_lacks():
    with pytest.raises(ValueError, match="face 9"):
        rest_pose(load_object("bowl"), face=9)


def test_the_shipped_pudding_box_lies_on_its_long_edge_and_the_mug_stands():
    _, path = shipped_repertoire("pudding_box")
    box = Repertoire.load(path)
    assert box.face != 0  # trained on edge, not on its large face
    _, path = shipped_repertoire("mug")
    assert Repertoire.load(path).face == 0


def _folder(tmp_path, name="fr3"):
    """A platform stand-in with its own repertoires folder (find_repertoire reads only its name and folder)."""
    (tmp_path / "repertoires").mkdir(exist_ok=True)
    return SimpleNamespace(name=name, folder=tmp_path)


def _copy(rep: Repertoire, face: int | None, path):
    meta = {**rep.meta}
    if face is not None:
        meta["face"] = face
    Repertoire(rep.platform, rep.object, rep.T_W_Osim, rep.trajectories[:3], meta).save(path)


def test_find_repertoire_by_face(tmp_path):
    name, path = shipped_repertoire("pudding_box")
    rep = Repertoire.load(path)
    plat = _folder(tmp_path, name)
    _copy(rep, None, tmp_path / "repertoires" / "pudding_box.npz")  # an old file: its face from T_W_Osim
    assert find_repertoire(plat, "pudding_box", rep.face).face == rep.face
    with pytest.raises(NoFaceRepertoire, match=r"face 0 .*--face 0 --out .*pudding_box@0.npz"):
        find_repertoire(plat, "pudding_box", 0)
    _copy(rep, 0, tmp_path / "repertoires" / "pudding_box@0.npz")
    assert find_repertoire(plat, "pudding_box", 0).face == 0
    assert [p.name for p in repertoire_files(plat, "pudding_box")] == ["pudding_box.npz", "pudding_box@0.npz"]
    _copy(rep, 2, tmp_path / "repertoires" / "pudding_box@1.npz")
    with pytest.raises(RepertoireError, match="covers face 2, not face 1"):
        find_repertoire(plat, "pudding_box", 1)


def test_adapt_uses_the_resting_faces_repertoire_or_fails_with_a_code(tmp_path):
    name, path = shipped_repertoire("pudding_box")
    rep = Repertoire.load(path)
    ctx = SimpleNamespace(platform=_folder(tmp_path, name), cache={})
    _copy(rep, None, tmp_path / "repertoires" / "pudding_box.npz")
    obj = load_object("pudding_box")
    on_edge = rest_pose(obj, (0.5, 0.0), 0.3, face=rep.face)
    assert repertoire_for_pose(ctx, rep, on_edge) is rep
    flat = rest_pose(obj, (0.5, 0.0), 0.3, face=0)
    with pytest.raises(Failure) as exc:
        repertoire_for_pose(ctx, rep, flat)
    assert exc.value.code == "no_face_repertoire" and "--face 0" in str(exc.value)
    _copy(rep, 0, tmp_path / "repertoires" / "pudding_box@0.npz")
    assert repertoire_for_pose(ctx, rep, flat).face == 0
    with pytest.raises(Failure) as exc:  # a tree that does not bind face_repertoire cannot switch
        repertoire_for_pose({}, rep, flat, can_switch=False)
    assert exc.value.code == "no_face_repertoire"


def test_every_shipped_file_names_its_face():
    for name in PLATFORMS:
        platform = load_platform(name)
        for obj in SHIPPED:
            for path in repertoire_files(platform, obj):
                rep = Repertoire.load(path)
                if "@" in path.stem:
                    assert rep.face == int(path.stem.split("@")[1]) and rep.meta.get("face") == rep.face


def test_the_grasp_tree_hands_the_faces_repertoire_and_the_checked_candidates_on():
    from pathlib import Path

    from qdgrasp.skills.tree import load_tree

    spec = load_tree(Path(__file__).parents[1] / "trees" / "grasp.yaml", {"object": "mug"})
    node = {n.name: n for n in spec.walk() if n.kind == "behaviour"}
    rep_key = node["Adapt"].outputs["face_repertoire"]
    assert all(node[b].inputs["repertoire"] == rep_key for b in ("Adapt", "Filter", "SimCheck", "Plan"))
    assert (
        node["SimCheck"].outputs["checked"] == node["Plan"].inputs["candidates"] == node["Filter"].outputs["candidates"]
    )
    assert node["Filter"].inputs["strategy"] == "robust" and node["SimCheck"].inputs["mode"] == "auto"


def test_a_symmetric_object_is_reachable_on_the_twin_of_its_training_side(platform):
    """A box on face 1 (either long side: one face up to its symmetry) may rest on the twin of the side it was
    trained on: the random pose search compares it with the repertoire as Adapt does, by its nearest symmetric
    equivalent (it found no pose in 60 tries before)."""
    from qdgrasp.skills.mission.session import reachable_pose

    files = repertoire_files(platform, "pudding_box")
    if not files:
        pytest.skip(f"{platform.name} ships no pudding_box repertoire")
    for face in sorted({Repertoire.load(f).face for f in files}):
        T = reachable_pose(platform, "pudding_box", np.random.default_rng(0), face=face)
        assert face_of("pudding_box", T) == face


def test_a_mission_object_rests_on_the_face_it_names(platform):
    """``face`` in a mission's object: a random pose on that face, reachable by that face's repertoire."""
    from qdgrasp.skills.mission.session import reachable_pose

    faces = sorted({Repertoire.load(f).face for f in repertoire_files(platform, "mug")})
    if len(faces) < 2:
        pytest.skip(f"{platform.name} ships mug repertoires for faces {faces} only")
    for face in faces:
        T = reachable_pose(platform, "mug", np.random.default_rng(face), face=face)
        assert face_of("mug", T) == face
    missing = next(f for f in range(len(stable_faces("mug"))) if f not in faces)
    with pytest.raises(NoFaceRepertoire, match=f"resting on its face {missing} \\(faces covered: "):
        reachable_pose(platform, "mug", np.random.default_rng(0), face=missing)
