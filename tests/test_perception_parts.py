"""Objects whose symmetry a part breaks (perception/parts.py): the mug's handle side from the side and from above,
a hidden handle reported as a near tie with each side among the hypotheses, and a shape another object's region
is not taken for (pybullet scenes, fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from qdgrasp.errors import ConfigError, PerceptionError
from qdgrasp.objects import catalogue, load_object, rest_pose
from qdgrasp.objects.catalogue import load_config
from qdgrasp.perception.detect import Detection
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.locate import estimate, locate
from qdgrasp.perception.metrics import pose_errors
from qdgrasp.perception.parts import declared_part, part_of
from qdgrasp.perception.segment import Segment, fit_table, segment_regions, size_fit
from qdgrasp.platforms import load_platform
from qdgrasp.sim.camera import render
from qdgrasp.skills.bench.scenes import SceneMaker, look_at

MUG_AT = np.array([0.55, 0.0])
ORANGE_CENTRE = np.asarray(load_object("orange").symmetry.centre)


@pytest.fixture(scope="module")
def maker():
    m = SceneMaker(load_platform("fr3"), "front_45", seed=11)
    yield m
    m.close()


def _place(maker, objects: dict[str, tuple[float, float, float]]) -> dict[str, np.ndarray]:
    w = maker.world
    for key in list(maker._keys):
        w.remove_object(key)
    maker._keys = []
    for name, (x, y, yaw) in objects.items():
        w.add_object(name, rest_pose(load_object(name), xy=(x, y), yaw=yaw), key=name)
        maker._keys.append(name)
    w.step(120)
    return {name: w.object_pose(name) for name in objects}


def _view(maker, azimuth_deg: float, elevation_deg: float, distance: float = 0.6, at=(0.55, 0.0, 0.04)):
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    at = np.asarray(at, float)
    eye = at + distance * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return render(maker.world.client, maker.camera, T_W_C=look_at(eye, at), noise="d435", rng=np.random.default_rng(1))


def _handle_world(T_W_O: np.ndarray) -> np.ndarray:
    """The horizontal direction from the mug's body axis to its handle, in the world."""
    d = T_W_O[:3, :3] @ np.array([1.0, 0.0, 0.0])
    return d[:2] / np.linalg.norm(d[:2])


def test_the_declared_parts_are_parts_of_their_meshes():
    declared = [n for n in catalogue() if declared_part(load_object(n)) is not None]
    assert {"mug", "bleach_cleanser"} <= set(declared), declared  # read from their object.yaml
    for name in declared:
        part, idx = part_of(model_geometry(name))
        share = len(idx) / len(model_geometry(name).points)
        assert 0.03 < share < 0.5, f"{name}: {share:.0%} of the surface on its {part.name}"


@pytest.mark.parametrize(
    "part, needle",
    [("{name: handle, centre: [0, 0, 0]}", "radius or above"), ("{name: h, centre: [0, 0], radius: 0.05}", "centre")],
)
def test_a_part_without_its_place_is_refused_naming_file_and_line(tmp_path, part, needle):
    (tmp_path / "object.yaml").write_text(f"name: thing\nmesh: thing.obj\nmass_kg: 0.1\nparts:\n  - {part}\n")
    with pytest.raises(ConfigError, match=needle) as err:
        load_config(tmp_path)
    assert err.value.line == 5 and "object.yaml" in str(err.value), str(err.value)


# the handle to the camera's left, right, towards it and (from above) in any direction: each must win
@pytest.mark.parametrize(
    "yaw_deg, azimuth_deg, elevation_deg",
    [(90, 0, 15), (-90, 0, 15), (150, 200, 20), (0, 60, 20), (30, 180, 85), (-120, 0, 85), (200, 90, 80)],
)
def test_a_visible_handle_wins(maker, yaw_deg, azimuth_deg, elevation_deg):
    truth = _place(maker, {"mug": (*MUG_AT, np.radians(yaw_deg))})["mug"]
    est = locate(_view(maker, azimuth_deg, elevation_deg), "mug")
    errors = pose_errors(model_geometry("mug"), est.best.T_W_O, truth)
    turn = np.degrees(np.arccos(np.clip(_handle_world(est.best.T_W_O) @ _handle_world(truth), -1, 1)))
    assert errors["success"] and turn < 30, f"handle {turn:.0f} deg off, ADD {errors['error'] * 1e3:.1f} mm"
    assert est.best.part > 0, "the winning pose's handle is not where the handle is seen"
    assert est.best.part_share > 0.2, f"only {est.best.part_share:.0%} of a visible handle confirmed"
    assert est.gap > 0.02, f"a visible handle is not a tie (gap {est.gap:.3f})"


@pytest.mark.parametrize("yaw_deg", [180, 160])
def test_a_hidden_handle_is_a_near_tie_with_the_true_side_among_the_hypotheses(maker, yaw_deg):
    truth = _place(maker, {"mug": (*MUG_AT, np.radians(yaw_deg))})["mug"]  # handle facing away from the camera
    est = locate(_view(maker, 0, 12), "mug")
    g = model_geometry("mug")
    found = [pose_errors(g, h.T_W_O, truth)["success"] for h in est.hypotheses]
    assert any(found), "the hidden handle's true side is not among the hypotheses"
    assert est.gap < 0.02, f"a hidden handle reported as a clear winner (gap {est.gap:.3f})"
    assert abs(est.best.part) < 0.01, "evidence for a handle that cannot be seen"
    assert est.best.part_share < 0.15, f"{est.best.part_share:.0%} of a hidden handle confirmed"


def test_a_cube_is_not_taken_for_the_orange(maker):
    _place(maker, {"rubiks_cube": (0.55, -0.08, 0.3), "orange": (0.55, 0.08, 0.0)})
    poses = {name: maker.world.object_pose(name) for name in ("rubiks_cube", "orange")}
    for azimuth, elevation in [(180, 35), (270, 15), (0, 85)]:
        frame = _view(maker, azimuth, elevation)
        est = locate(frame, "orange")
        centre, true = (T[:3, :3] @ ORANGE_CENTRE + T[:3, 3] for T in (est.best.T_W_O, poses["orange"]))
        assert np.linalg.norm(centre - true) < 0.02, f"orange found at {centre.round(3)}, not at {true.round(3)}"
    _place(maker, {"rubiks_cube": (0.55, 0.0, 0.3)})
    with pytest.raises(PerceptionError, match="not in view"):
        locate(_view(maker, 180, 35), "orange")


def _regions(frame, poses: dict[str, np.ndarray]) -> dict[str, Segment]:
    """The detected region of each placed object (the one whose centroid is nearest to it)."""
    segments, _ = segment_regions(frame, fit_table(frame))
    return {n: min(segments, key=lambda s: np.linalg.norm(s.centroid[:2] - T[:2, 3])) for n, T in poses.items()}


def test_sizes_are_compared_on_the_shapes_own_box(maker):
    """The Rubik's cube's mesh is turned in its frame: on axis-aligned extents (76 x 76 x 58 mm) an orange's region
    fits its size nearly as well as the cube's own region does."""
    poses = _place(maker, {"rubiks_cube": (0.55, -0.08, 0.3), "orange": (0.55, 0.08, 0.0)})
    regions = _regions(_view(maker, 180, 35), poses)
    cube = load_object("rubiks_cube")
    own, other = (size_fit(regions[n], cube, use_colour=False) for n in ("rubiks_cube", "orange"))
    assert own - other > 0.2, f"the cube's region fits the cube {own:.2f}, the orange's {other:.2f}"


def test_a_pose_that_fits_another_shape_does_not_end_the_search(maker):
    """With the cube's region ranked first (as a size fit can rank it), a sphere agreeing with the cube's visible
    faces must not stop the search before the orange's region is tried."""
    poses = _place(maker, {"rubiks_cube": (0.55, -0.08, 0.3), "orange": (0.55, 0.08, 0.0)})
    frame = _view(maker, 270, 15)
    regions = _regions(frame, poses)
    detection = Detection("orange", [(regions["rubiks_cube"], 0.9), (regions["orange"], 0.8)], fit_table(frame))
    est = estimate(frame, detection)
    centre = est.best.T_W_O[:3, :3] @ ORANGE_CENTRE + est.best.T_W_O[:3, 3]
    true = poses["orange"][:3, :3] @ ORANGE_CENTRE + poses["orange"][:3, 3]
    assert np.linalg.norm(centre - true) < 0.02, f"orange found at {centre.round(3)}, not at {true.round(3)}"
