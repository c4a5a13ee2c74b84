"""Perception on simulated RGB-D frames: names, segmentation among distractors, pose accuracy per catalogue object
(symmetric objects modulo their symmetry), tracking with loss detection, and clear errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import platform_where

from qdgrasp.errors import NotFoundError, PerceptionError
from qdgrasp.objects import catalogue, load_object, rest_pose
from qdgrasp.perception.detect import GeometricDetector, load_detector
from qdgrasp.perception.geometry import model_geometry
from qdgrasp.perception.locate import locate
from qdgrasp.perception.metrics import pose_errors
from qdgrasp.perception.names import AmbiguousNameError, resolve_name
from qdgrasp.perception.pose import PoseEstimator, rotation_hypotheses
from qdgrasp.perception.segment import fit_table, segment_regions
from qdgrasp.perception.track import Tracker
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.camera import Frame
from qdgrasp.sim.camera import render
from qdgrasp.skills.bench.scenes import SceneMaker, look_at

# objects whose visible depth can be explained by a wrong pose from some views (facts §6): top-1 may miss there,
# the correct pose must still be among the hypotheses
AMBIGUOUS = {"mug", "bleach_cleanser"}


@pytest.fixture(scope="module")
def maker():
    p = load_platform(platform_where("has a camera", lambda p: bool(p.config.cameras)))
    m = SceneMaker(p, next(iter(p.config.cameras)), seed=7)
    yield m
    m.close()


def _place(maker, objects: dict[str, tuple[float, float, float]]) -> dict[str, int]:
    w = maker.world
    for key in list(maker._keys):
        w.remove_object(key)
    maker._keys = []
    bodies = {}
    for name, (x, y, yaw) in objects.items():
        bodies[name] = w.add_object(name, rest_pose(load_object(name), xy=(x, y), yaw=yaw), key=name)
        maker._keys.append(name)
    w.step(120)
    return bodies


def _frame(maker, eye, target=(0.55, 0.0, 0.03)):
    return render(
        maker.world.client,
        maker.camera,
        T_W_C=look_at(np.array(eye), np.array(target)),
        noise="d435",
        rng=np.random.default_rng(0),
    )


# -- names -------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, name",
    [
        ("mug", "mug"),
        ("Mug", "mug"),
        ("coffee mug", "mug"),
        ("the red mug", "mug"),
        ("mugg", "mug"),
        ("soup can", "tomato_soup_can"),
        ("tomato soupcan", "tomato_soup_can"),
        ("drill", "power_drill"),
    ],
)
def test_names_resolve_exact_alias_phrase_and_typo(text, name):
    assert resolve_name(text) == name


def test_an_ambiguous_name_lists_the_candidates():
    with pytest.raises(AmbiguousNameError) as info:
        resolve_name("box")
    assert info.value.candidates == ["cracker_box", "pudding_box"]
    assert "cracker_box" in str(info.value) and "pudding_box" in str(info.value)


def test_an_unknown_name_lists_the_catalogue():
    with pytest.raises(NotFoundError) as info:
        resolve_name("banana")
    assert "banana" in str(info.value) and all(o in str(info.value) for o in catalogue())


# -- bad input ---------------------------------------------------------------------------------------------------
def _good_frame():
    K = np.array([[615.0, 0, 320.5], [0, 615.0, 239.5], [0, 0, 1]])
    return Frame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 0.8, np.float32), K, np.eye(4))


@pytest.mark.parametrize(
    "change, words",
    [
        (lambda f: setattr(f, "depth", np.zeros((0, 0), np.float32)), "non-empty"),
        (lambda f: setattr(f, "depth", np.full((48, 64), np.nan, np.float32)), "no valid pixel"),
        (lambda f: setattr(f, "K", np.eye(4)), "3x3"),
        (lambda f: setattr(f, "K", np.zeros((3, 3))), "positive focal"),
        (lambda f: setattr(f, "T_W_C", np.full((4, 4), np.nan)), "rigid"),
        (lambda f: setattr(f, "depth", np.zeros((48, 64), np.int32)), "float"),
    ],
)
def test_bad_frames_raise_a_perception_error_naming_the_problem(change, words):
    f = _good_frame()
    change(f)
    with pytest.raises(PerceptionError, match=words):
        locate(f, "mug")


def test_an_object_out_of_view_is_reported_not_guessed(maker):
    _place(maker, {"cracker_box": (0.55, 0.0, 0.3)})
    with pytest.raises(PerceptionError, match="not in view"):
        locate(_frame(maker, (1.0, 0.0, 0.5)), "orange")


def test_learned_detectors_never_download_weights(tmp_path):
    with pytest.raises(PerceptionError, match="never downloads"):
        load_detector("geometric", weights=tmp_path / "missing.pt")
    with pytest.raises(NotFoundError, match="geometric"):
        load_detector("detic")


# -- segmentation and pose ---------------------------------------------------------------------------------------
def test_segmentation_isolates_the_object_among_distractors(maker):
    scene = {
        "mug": (0.55, 0.0, 0.5),
        "tomato_soup_can": (0.45, 0.18, 0.0),
        "pudding_box": (0.68, -0.17, 1.0),
        "power_drill": (0.42, -0.2, 2.0),
    }
    bodies = _place(maker, scene)
    for eye in [(1.05, 0.2, 0.5), (0.55, -0.1, 1.0)]:
        frame = _frame(maker, eye)
        for name, body in bodies.items():
            seg = GeometricDetector().detect(frame, name).best
            truth = frame.segmentation == body
            precision = (seg.mask & truth).sum() / seg.mask.sum()  # nothing of the distractors or the table
            recall = (seg.mask & truth).sum() / truth.sum()  # (a mug's inside floor lies within the table margin)
            assert precision > 0.9 and recall > 0.6, (
                f"{name} from {eye}: precision {precision:.2f}, recall {recall:.2f}"
            )


def test_an_object_touching_another_is_still_found(maker):
    """A soup can against a lying drill (a benchmark scene): depth and 3-D proximity make them one region, and the
    detector still offers the can alone, whose pose is then found."""
    bodies = _place(
        maker,
        {"tomato_soup_can": (0.7418, 0.1991, 2.0823), "power_drill": (0.6499, -0.0132, -1.4597),
         "bleach_cleanser": (0.3991, -0.297, 1.7469)},
    )  # fmt: skip
    frame = _frame(maker, (1.2503, 0.4155, 0.2713), target=(0.742, 0.199, 0.05))
    can, drill = frame.segmentation == bodies["tomato_soup_can"], frame.segmentation == bodies["power_drill"]
    regions, _ = segment_regions(frame, fit_table(frame))
    assert any((r.mask & can).sum() > 100 and (r.mask & drill).sum() > 100 for r in regions), "the scene lost its point"
    seg = GeometricDetector().detect(frame, "tomato_soup_can").best
    assert (seg.mask & can).sum() / seg.mask.sum() > 0.9 and (seg.mask & can).sum() / can.sum() > 0.6
    est = locate(frame, "tomato_soup_can")
    assert pose_errors(model_geometry("tomato_soup_can"), est.best.T_W_O, maker.world.object_pose("tomato_soup_can"))[
        "success"
    ]


def test_hypotheses_are_distinct_modulo_symmetry():
    """A body of revolution needs one hypothesis per direction of its axis, a sphere one, a box fewer than an
    asymmetric object; and every dropped hypothesis has a kept equivalent."""
    R = rotation_hypotheses(np.array([0.0, 0.0, 1.0]))
    counts = {
        name: len(PoseEstimator(name)._distinct_modulo_symmetry(R)) for name in ("bowl", "orange", "rubiks_cube", "mug")
    }
    assert counts["orange"] == 1 and counts["mug"] == len(R)
    assert counts["bowl"] < len(R) / 6 and counts["rubiks_cube"] < len(R) / 3
    bowl = PoseEstimator("bowl")
    keep = bowl._distinct_modulo_symmetry(R)
    axis = np.asarray(bowl.geom.model.symmetry.axes[0])
    kept_axes = R[keep] @ axis
    assert np.all((R @ axis @ kept_axes.T).max(axis=1) > np.cos(np.radians(4.0)))


@pytest.mark.parametrize("name", catalogue())
def test_pose_accuracy_per_catalogue_object(maker, name):
    """Two fixed views of the object among a distractor: the correct pose (ADD, or ADD-S for symmetric objects,
    below 0.1 diameter) is among the hypotheses, and first except where the view is genuinely ambiguous."""
    distractor = "rubiks_cube" if name != "rubiks_cube" else "orange"
    _place(maker, {name: (0.55, 0.0, 0.7), distractor: (0.5, 0.28, 0.0)})
    g = model_geometry(name)
    truth = maker.world.object_pose(name)
    for eye in [(1.0, -0.25, 0.55), (0.6, 0.05, 1.05)]:
        # pose accuracy of a present object; the presence decision has its own rates (bench/presence.py)
        est = locate(_frame(maker, eye, target=truth[:3, 3]), name, presence=False)
        errors = [pose_errors(g, h.T_W_O, truth) for h in est.hypotheses]
        assert any(e["success"] for e in errors), f"{name} from {eye}: best error {errors[0]['error'] * 1e3:.0f} mm"
        if name not in AMBIGUOUS:
            assert errors[0]["success"], f"{name} from {eye}: top-1 error {errors[0]['error'] * 1e3:.0f} mm"
            assert errors[0]["translation_m"] < 0.02


# -- tracking ----------------------------------------------------------------------------------------------------
def test_tracker_follows_a_moving_object_and_reports_its_removal_within_5_frames(maker):
    _place(maker, {"cracker_box": (0.55, 0.0, 0.4)})
    T0 = maker.world.object_pose("cracker_box")
    cam = look_at(np.array([1.0, 0.3, 0.5]), T0[:3, 3])
    frame = render(maker.world.client, maker.camera, T_W_C=cam, noise="d435", rng=np.random.default_rng(1))
    est = locate(frame, "cracker_box")
    tracker = Tracker("cracker_box", est.best.T_W_O, est.stats["table"])
    g = model_geometry("cracker_box")
    for k in range(40):
        T = T0.copy()
        T[:2, 3] += [0.003 * k, 0.002 * k]  # 3.6 mm per frame
        maker.world.set_object_pose("cracker_box", T)
        st = tracker.update(
            render(maker.world.client, maker.camera, T_W_C=cam, noise="d435", rng=np.random.default_rng(k))
        )
        assert not st.lost
        assert pose_errors(g, st.T_W_O, T)["error"] < 0.01, f"frame {k}: drifted"
    maker.world.remove_object("cracker_box")
    maker._keys.remove("cracker_box")
    lost_at = None
    for k in range(8):
        st = tracker.update(
            render(maker.world.client, maker.camera, T_W_C=cam, noise="d435", rng=np.random.default_rng(k))
        )
        if st.lost:
            lost_at = k + 1
            break
    assert lost_at is not None and lost_at <= 5, f"loss reported after {lost_at} frames"


def test_tracker_reports_full_occlusion_within_5_frames(maker):
    _place(maker, {"mustard_bottle": (0.55, 0.0, 0.4)})
    T0 = maker.world.object_pose("mustard_bottle")
    cam = look_at(np.array([1.0, 0.0, 0.45]), T0[:3, 3])
    est = locate(render(maker.world.client, maker.camera, T_W_C=cam, noise="d435"), "mustard_bottle")
    tracker = Tracker("mustard_bottle", est.best.T_W_O, est.stats["table"])
    assert not tracker.update(render(maker.world.client, maker.camera, T_W_C=cam, noise="d435")).lost
    # a board between the camera and the object (the cracker box stood up right in front of the lens)
    board = rest_pose(load_object("cracker_box"), xy=(0.85, 0.0), yaw=np.pi / 2)
    maker.world.add_object("cracker_box", board, key="board")
    maker._keys.append("board")
    maker.world.set_object_pose("board", board @ _lift(0.25))
    states = [tracker.update(render(maker.world.client, maker.camera, T_W_C=cam, noise="d435")) for _ in range(5)]
    assert states[-1].lost, [round(s.score, 2) for s in states]


def _lift(dz: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = dz
    return T


def test_scenes_of_any_stance_show_the_target_lying_as_well_as_upright():
    """The benchmark's own generator draws stable faces too (the paper's scenes stand objects upright; the world
    does not): its scenes report which, and an unknown stance is refused by name."""
    p = load_platform(platform_where("has a camera", lambda p: bool(p.config.cameras)))
    m = SceneMaker(p, next(iter(p.config.cameras)), seed=3, objects=["mug"], stances="any")
    try:
        scenes = [m.make(i, distractors=0) for i in range(8)]
    finally:
        m.close()
    assert {s.upright for s in scenes} == {True, False}
    for s in scenes:  # upright: the mug's own z axis up, as it lies after settling
        assert s.upright == bool(s.T_W_O[2, 2] > np.cos(np.radians(20)))
    with pytest.raises(ValueError, match="stances"):
        SceneMaker(p, next(iter(p.config.cameras)), stances="sideways")
