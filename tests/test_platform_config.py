"""Platform discovery, loading and the limits that must reach the kinematic model."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import PLATFORMS, needs_platform

from qdgrasp.errors import NotFoundError
from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.config import PlatformConfig
from qdgrasp.platforms.loader import BUILTIN_DIR

SCAFFOLDED = "scaffolded_from_template"  # created by conftest.py

ROOT = Path(__file__).resolve().parents[1]
FR3_LIMITS = {  # facts §4: FR3 (not Panda) limits
    "lower": [-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159],
    "upper": [2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159],
    "velocity": [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26],
}


def test_discovers_shipped_and_scaffolded_platforms():
    names = available()
    shipped = {f.parent.name for f in BUILTIN_DIR.glob("*/platform.yaml")} - {"template"}
    if os.environ.get("QDGRASP_BUILTIN_PLATFORMS") == "0":
        assert not shipped & set(names)
        shipped = set()
    assert {*shipped, SCAFFOLDED} <= set(names)
    assert "template" not in names


def test_each_platform_loads(platform):
    assert platform.n_arm == len(platform.arm_joints) >= 6
    assert platform.description.urdf_path.is_file()
    assert platform.limits.contains(platform.home)
    assert platform.gripper.synergy_names


@needs_platform("fr3")
def test_fr3_limits_reach_the_kinematic_model():
    p = load_platform("fr3")
    kin = p.kinematics()
    np.testing.assert_allclose(kin.model.lowerPositionLimit, FR3_LIMITS["lower"])
    np.testing.assert_allclose(kin.model.upperPositionLimit, FR3_LIMITS["upper"])
    np.testing.assert_allclose(kin.model.velocityLimit, FR3_LIMITS["velocity"])
    np.testing.assert_allclose(p.limits.acceleration, 10.0)
    # the platform's own URDF carries them (the Panda's it derives from has other limits), and so does the merged
    # URDF every consumer reads (pybullet too)
    from qdgrasp.platforms.description import resolve

    own = pin.buildModelFromUrdf(str(resolve(p.config.robot.urdf, p.folder)))
    np.testing.assert_allclose(own.upperPositionLimit[:7], FR3_LIMITS["upper"])
    panda = pin.buildModelFromUrdf(
        str(resolve("package://example-robot-data/robots/panda_description/urdf/panda.urdf", p.folder))
    )
    assert not np.allclose(panda.upperPositionLimit[:7], FR3_LIMITS["upper"])
    merged = pin.buildModelFromUrdf(str(p.description.urdf_path))
    np.testing.assert_allclose(merged.upperPositionLimit[:7], FR3_LIMITS["upper"])
    np.testing.assert_allclose(merged.lowerPositionLimit[:7], FR3_LIMITS["lower"])


@needs_platform("ur5_sih")
def test_ur5_sih_mounts_the_hand_with_synergy_joints():
    p = load_platform("ur5_sih")
    assert p.gripper.kind == "synergy"
    assert set(p.gripper.synergy_names) == {"thumb_index", "thumb_middle", "thumb_index_middle", "all_hand"}
    assert {"thumb_opposition", "thumb_flexion", "index_flexion", "middle_flexion", "ring_flexion"} == set(
        p.gripper.actuated
    )
    assert p.gripper.mimics["little_flexion"].source == "ring_flexion"
    assert frozenset(("tool0", "sih_palm")) in p.description.disabled_pairs


def test_unknown_platform_lists_the_available_ones():
    with pytest.raises(NotFoundError, match="available: " + ".*".join(PLATFORMS)):
        load_platform("no_such_robot")


def test_driver_class_is_a_driver(platform):
    from qdgrasp.platforms.driver import Driver

    assert issubclass(platform.driver_class(), Driver)


def test_exported_json_schema_is_current():
    committed = json.loads((ROOT / "docs" / "platform.schema.json").read_text())
    assert committed == PlatformConfig.model_json_schema(by_alias=True), (
        "run `qdgrasp platform schema --out docs/platform.schema.json`"
    )
