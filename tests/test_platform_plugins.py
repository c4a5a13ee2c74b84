"""Platforms open to what qdgrasp did not foresee: registered protocols, IK backends and gripper kinds (in code and
through entry points), driver options, the shipped gripper descriptions, what `platform validate` flags, the
training pose, and a repository without fr3."""

from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import yaml
from conftest import PLATFORMS

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.platforms import first_platform, load_platform, with_repertoires
from qdgrasp.platforms.config import IkParams, LcmTransport
from qdgrasp.platforms.kinematics.pinocchio_backend import PinocchioKinematics
from qdgrasp.platforms.loader import TEMPLATE_DIR
from qdgrasp.platforms.registry import GRIPPER_KINDS, IK_BACKENDS, PROTOCOLS, IkBackend, Protocol
from qdgrasp.platforms.report import findings, inertia_findings
from qdgrasp.platforms.transports.links import JointLcmClient, JointLcmServer, open_link
from qdgrasp.platforms.transports.network import free_udp_port
from qdgrasp.skills.cli import build_parser, main
from qdgrasp.yamlio import load_yaml

ROOT = Path(__file__).resolve().parents[1]
UR5 = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"


def make_platform(tmp_path: Path, name: str, change=None, driver: str | None = None, source: Path = TEMPLATE_DIR):
    """A platform folder ``tmp_path/name`` copied from ``source`` (default: the template), its platform.yaml
    changed by ``change(data)`` and its driver.py replaced by ``driver``."""
    dest = tmp_path / name
    shutil.copytree(source, dest, ignore=shutil.ignore_patterns("__pycache__", "repertoires"))
    path = dest / "platform.yaml"
    data, _ = load_yaml(path)
    data["name"] = name
    if change is not None:
        change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False, width=1000))
    if driver is not None:
        (dest / "driver.py").write_text(driver)
    return dest


def error_of(folder: Path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_platform(folder)
    return info.value


def line_of(folder: Path, text: str) -> int:
    lines = (folder / "platform.yaml").read_text().splitlines()
    return next(i + 1 for i, line in enumerate(lines) if text in line)


# ---- names that no registry has -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("where", "value", "field", "registry"),
    [
        (("driver", "transports", "arm", "protocol"), "carrier_pigeon", "driver.transports.arm.protocol", PROTOCOLS),
        (("ik", "backend"), "ikfast", "ik.backend", IK_BACKENDS),
        (("gripper", "kind"), "suction", "gripper.kind", GRIPPER_KINDS),
    ],
    ids=["protocol", "ik_backend", "gripper_kind"],
)
def test_an_unknown_name_is_located_and_lists_the_registered_ones(tmp_path, where, value, field, registry):
    def change(data):
        node = data
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = value

    folder = make_platform(tmp_path, "unknown_name", change)
    err = error_of(folder)
    assert err.field == field and err.line == line_of(folder, value) and value in str(err)
    assert all(f"'{name}'" in str(err) or f" {name}" in str(err) for name in registry.names())


# ---- transports --------------------------------------------------------------------------------------------------


class TaggedTransport(LcmTransport):
    """An LCM protocol with a field of its own (a robot id the bridge expects)."""

    robot_id: int


class TaggedClient(JointLcmClient):
    pass


class TaggedServer(JointLcmServer):
    pass


@pytest.fixture
def tagged():
    PROTOCOLS.register("tagged_joint", Protocol(TaggedTransport, TaggedClient, TaggedServer))
    yield
    PROTOCOLS.unregister("tagged_joint")


def _tagged(url: str, robot_id=7):
    def change(data):
        arm = {"kind": "lcm", "protocol": "tagged_joint", "url": url, "command_channel": "c", "status_channel": "s"}
        if robot_id is not None:
            arm["robot_id"] = robot_id
        data["driver"]["transports"] = {"arm": arm}

    return change


def test_a_registered_protocol_is_validated_by_its_model_and_carries_real_bytes(tmp_path, tagged):
    port = free_udp_port(random.Random(os.getpid()))
    url = f"udpm://239.255.76.67:{port}?ttl=0"
    p = load_platform(make_platform(tmp_path, "tagged", _tagged(url)))
    cfg = p.config.driver.transports["arm"]
    assert isinstance(cfg, TaggedTransport) and cfg.robot_id == 7

    server = open_link(cfg, p.n_arm, server=True)
    client = open_link(cfg, p.n_arm)
    try:
        assert type(client) is TaggedClient and type(server) is TaggedServer
        q = np.linspace(-0.5, 0.5, p.n_arm)
        deadline = time.monotonic() + 5.0
        while client.latest is None and time.monotonic() < deadline:
            server.publish(q, np.zeros(p.n_arm), q, np.zeros(p.n_arm), moving=False)
            time.sleep(0.01)
        assert client.latest is not None and np.allclose(client.latest.q, q)
    finally:
        client.close()
        server.close()

    missing = make_platform(tmp_path, "tagged_missing", _tagged(url, robot_id=None))
    err = error_of(missing)
    assert err.field == "driver.transports.arm.robot_id" and "required" in str(err)
    wrong = make_platform(tmp_path, "tagged_wrong", _tagged(url, robot_id="seven"))
    err = error_of(wrong)
    assert err.field == "driver.transports.arm.robot_id" and err.line == line_of(wrong, "seven")


def test_a_protocol_without_a_robot_side_says_so(tmp_path):
    PROTOCOLS.register("client_only", Protocol(TaggedTransport, TaggedClient))
    try:
        url = "udpm://239.255.76.67:7667?ttl=0"
        change = _tagged(url)

        def client_only(data):
            change(data)
            data["driver"]["transports"]["arm"]["protocol"] = "client_only"

        p = load_platform(make_platform(tmp_path, "client_only", client_only))
        with pytest.raises(NotFoundError, match="protocol 'client_only' has no robot side"):
            open_link(p.config.driver.transports["arm"], p.n_arm, server=True)
    finally:
        PROTOCOLS.unregister("client_only")


def test_a_registry_refuses_a_name_taken_and_an_object_of_the_wrong_kind():
    with pytest.raises(ConfigError, match="'joint' is already registered"):
        PROTOCOLS.register("joint", Protocol(TaggedTransport, TaggedClient))
    with pytest.raises(ConfigError, match=r"expected a qdgrasp\.platforms\.registry\.Protocol"):
        PROTOCOLS.register("not_a_protocol", TaggedClient)
    assert "not_a_protocol" not in PROTOCOLS.names()


# ---- gripper kinds, through an entry point --------------------------------------------------------------------------

APERTURE = '''
from pydantic import BaseModel, ConfigDict, Field
from qdgrasp.platforms.gripper import GripperKind


class ApertureOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    travel: float = Field(gt=0, description="joint value when fully open")


class ApertureKind(GripperKind):
    """Targets as a fraction of the opening: ``aperture: 1`` fully open, 0 closed."""

    Options = ApertureOptions
    needs_options = True

    def keys(self):
        return {"aperture"}

    def targets(self, targets):
        if "aperture" in targets:
            return dict.fromkeys(self.actuated, targets["aperture"] * self.options.travel)
        return super().targets(targets)
'''


@pytest.fixture
def aperture_plugin(tmp_path, monkeypatch):
    """A distribution on sys.path whose entry point registers the gripper kind 'aperture'."""
    (tmp_path / "ep_gripper.py").write_text(APERTURE)
    dist = tmp_path / "ep_gripper-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-gripper\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[qdgrasp.grippers]\naperture = ep_gripper:ApertureKind\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    GRIPPER_KINDS.refresh()
    yield
    GRIPPER_KINDS.refresh()
    sys.modules.pop("ep_gripper", None)


def _aperture(options):
    def change(data):
        g = data["gripper"]
        g["kind"] = "aperture"
        g.pop("parallel")
        if options is not None:
            g["options"] = options
        g["synergies"] = {
            "open": {"preshape": {"aperture": 1.0}, "close": {"aperture": 1.0}},
            "close": {"preshape": {"aperture": 1.0}, "close": {"aperture": 0.25}},
        }

    return change


def test_a_gripper_kind_from_an_entry_point_maps_its_own_targets(tmp_path, aperture_plugin):
    assert "aperture" in GRIPPER_KINDS.names() and "ep_gripper" not in sys.modules  # listed before it is imported
    p = load_platform(make_platform(tmp_path / "a", "aperture_hand", _aperture({"travel": 0.04})))
    assert p.gripper.actuated_targets("close", "close") == {"panda_finger_joint1": pytest.approx(0.01)}
    assert p.gripper.posture("close", 1.0)["panda_finger_joint2"] == pytest.approx(0.01)  # the mimic follows

    err = error_of(make_platform(tmp_path / "b", "aperture_hand", _aperture({"travel": -1.0})))
    assert err.field == "gripper.options.travel" and "greater than 0" in str(err)
    err = error_of(make_platform(tmp_path / "c", "aperture_hand", _aperture(None)))
    assert err.field == "gripper.kind" and "needs a 'options' block (travel)" in str(err)


def test_a_parallel_block_belongs_to_a_parallel_gripper(tmp_path):
    def synergy_with_parallel(data):
        data["gripper"]["kind"] = "synergy"
        data["gripper"]["synergies"] = {"close": {"preshape": {}, "close": {"panda_finger_joint1": 0.0}}}

    err = error_of(make_platform(tmp_path, "mixed", synergy_with_parallel))
    assert err.field == "gripper" and "belongs to a parallel gripper" in str(err)


# ---- IK backends ----------------------------------------------------------------------------------------------------


class NotedParams(IkParams):
    note: str = ""


class NotedKinematics(PinocchioKinematics):
    pass


def test_a_registered_ik_backend_gets_its_own_params(tmp_path):
    IK_BACKENDS.register("noted", IkBackend(NotedKinematics, NotedParams))
    try:

        def noted(params):
            def change(data):
                data["ik"] = {"backend": "noted", "params": params}

            return change

        p = load_platform(make_platform(tmp_path / "a", "noted", noted({"note": "tight", "restarts": 8})))
        assert isinstance(p.config.ik.params, NotedParams) and p.config.ik.params.note == "tight"
        kin = p.kinematics()
        assert type(kin) is NotedKinematics and kin.params.restarts == 8
        T = kin.fk(p.home)
        assert kin.ik(T, p.home).success

        bad = make_platform(tmp_path / "b", "noted", noted({"note": 3}))
        err = error_of(bad)
        assert err.field == "ik.params.note" and err.line == line_of(bad, "note: 3")
    finally:
        IK_BACKENDS.unregister("noted")


# ---- driver options -------------------------------------------------------------------------------------------------

DRIVER_WITH_OPTIONS = """
from pydantic import BaseModel, ConfigDict, Field
from qdgrasp.platforms.transport_driver import TransportDriver


class OptionsDriver(TransportDriver):
    class Options(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)
        gain: float = Field(1.0, gt=0)
        serial: str = ""
"""


def _options(options, cls="OptionsDriver"):
    def change(data):
        data["driver"]["class"] = f"driver.py:{cls}"
        data["driver"]["options"] = options

    return change


def test_driver_options_are_validated_by_the_driver_class(tmp_path):
    p = load_platform(make_platform(tmp_path / "a", "opts", _options({"gain": 2.5}), DRIVER_WITH_OPTIONS))
    assert p.driver_options.gain == 2.5 and p.driver_options.serial == ""

    bad = make_platform(tmp_path / "b", "opts", _options({"gain": 0.0}), DRIVER_WITH_OPTIONS)
    err = error_of(bad)
    assert err.field == "driver.options.gain" and err.line == line_of(bad, "gain: 0.0") and "greater than 0" in str(err)
    err = error_of(make_platform(tmp_path / "c", "opts", _options({"gian": 2.0}), DRIVER_WITH_OPTIONS))
    assert err.field == "driver.options.gian" and "unknown field" in str(err)

    plain = load_platform(make_platform(tmp_path / "d", "opts", _options({"anything": [1, 2]}, "TemplateDriver")))
    assert plain.driver_options == {"anything": [1, 2]}  # a class without Options takes them as written


# ---- what `platform validate` flags --------------------------------------------------------------------------------


def test_the_platforms_have_nothing_to_flag(platform):
    assert findings(platform) == []


def _ur5_sih_copy(tmp_path: Path, edit_urdf=None, change=None) -> Path:
    folder = make_platform(tmp_path, "flagged", change, source=load_platform("ur5_sih").folder)
    if edit_urdf is not None:
        urdf = folder / "sih_hand.urdf"
        urdf.write_text(edit_urdf(urdf.read_text()))
    return folder


def test_validate_flags_a_link_without_inertia_as_pybullet_would_load_it(tmp_path):
    import re

    def drop_palm_inertial(text):
        return re.sub(r'(<link name="sih_palm">\s*)<inertial>.*?</inertial>', r"\1", text, count=1, flags=re.S)

    p = load_platform(_ur5_sih_copy(tmp_path, drop_palm_inertial))
    assert findings(p) == [
        "link 'sih_palm' has no <inertial>: pybullet gives it 1 kg and 1 kg m^2; give its mass and inertia"
    ]
    client = pb.connect(pb.DIRECT)  # what the finding says is what pybullet does
    try:
        body = pb.loadURDF(str(p.description.urdf_path), physicsClientId=client, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        names = [pb.getJointInfo(body, i, physicsClientId=client)[12].decode() for i in range(pb.getNumJoints(body))]
        info = pb.getDynamicsInfo(body, names.index("sih_palm"), physicsClientId=client)
        assert info[0] == 1.0 and info[2] == (1.0, 1.0, 1.0)
    finally:
        pb.disconnect(client)

    proc = main(["platform", "validate", str(p.folder)])
    assert proc == 1


@pytest.mark.parametrize(
    ("inertia", "words"),
    [
        ('<mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>', "radius of gyration of 1.00 m"),
        ('<mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-3"/>', "triangle"),
        ('<mass value="0.3"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', "not positive definite"),
        ('<mass value="2000"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>', "outside [0, 500] kg"),
    ],
)
def test_validate_flags_an_absurd_inertia(inertia, words):
    import xml.etree.ElementTree as ET

    urdf = ET.fromstring(
        '<robot name="r"><link name="base"/><link name="flange"><inertial>'
        f"{inertia}</inertial></link>"
        '<joint name="j" type="revolute"><parent link="base"/><child link="flange"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'
    )
    (finding,) = inertia_findings(urdf)
    assert finding.startswith("link 'flange'") and words in finding


def test_validate_flags_a_folded_configuration_that_does_not_collide(tmp_path, capsys):
    def folded_is_home(data):
        data["arm"]["configurations"]["folded"] = data["arm"]["configurations"]["home"]

    p = load_platform(_ur5_sih_copy(tmp_path, change=folded_is_home))
    assert len(findings(p)) == 1 and "'folded' is not in self-collision" in findings(p)[0]
    assert main(["platform", "validate", str(p.folder)]) == 1
    assert "INVALID" in capsys.readouterr().out


# ---- the shipped gripper descriptions -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("gripper", "joint", "width", "tcp"),
    [
        ("franka_hand", "franka_hand_finger_joint1", 0.08, 0.1034),
        ("robotiq_2f85", "robotiq_2f85_finger_joint", 0.085, 0.15),
    ],
)
def test_a_shipped_gripper_attaches_to_an_arm_and_validates(tmp_path, gripper, joint, width, tcp):
    def ur5_with(data):
        data["robot"] = {
            "urdf": UR5,
            "srdf": "package://example-robot-data/robots/ur_description/srdf/ur5.srdf",
            "attach": [
                {
                    "urdf": f"qdgrasp://grippers/{gripper}.urdf",
                    "srdf": f"qdgrasp://grippers/{gripper}.srdf",
                    "parent_link": "tool0",
                }
            ],
            "base_links": ["base_link"],
        }
        data["arm"] = {
            "joints": [
                "shoulder_pan_joint",
                "shoulder_lift_joint",
                "elbow_joint",
                "wrist_1_joint",
                "wrist_2_joint",
                "wrist_3_joint",
            ],
            "tcp": {"link": f"{gripper}_tcp"},
            "limits": {"elbow_joint": {"lower": -3.14159, "upper": 3.14159}},
            "configurations": {
                "home": [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0],
                "folded": [0.0, -1.5708, 2.9, -1.5708, -1.5708, 0.0],
            },
        }
        data["gripper"] = {
            "kind": "parallel",
            "joints": [joint],
            "parallel": {"max_width": width, "joint_per_width": 0.5},
            "synergies": {"close": {"preshape": {"width": width}, "close": {"width": 0.0}}},
        }

    p = load_platform(make_platform(tmp_path, f"ur5_{gripper}", ur5_with))
    assert findings(p) == []
    assert p.gripper.posture("close", 0.0) == {
        joint: pytest.approx(width / 2),
        p.gripper.joints[1]: pytest.approx(width / 2),
    }

    from qdgrasp.sim.world import World

    with World(p) as world:
        flange = world.link_pose("tool0")
        assert np.linalg.norm(world.tcp_pose()[:3, 3] - flange[:3, 3]) == pytest.approx(tcp, abs=1e-6)
        world.command_gripper({joint: width / 2})
        world.step(240)
        assert world.gripper_state()[joint] == pytest.approx(width / 2, abs=2e-3)  # the fingers open in pybullet


# ---- the training pose ---------------------------------------------------------------------------------------------


def test_the_training_pose_is_the_platforms_and_an_option(tmp_path):
    from qdgrasp.skills.grasp.train.evaluate import Evaluator

    def trains_at(data):
        data["training"] = {"object_xy": [0.5, 0.1], "object_yaw": 0.3}

    folder = make_platform(tmp_path, "trains_elsewhere", trains_at)
    for kwargs, xy in [({}, (0.5, 0.1)), ({"o_sim_xy": (0.45, -0.1)}, (0.45, -0.1))]:
        ev = Evaluator(str(folder), "tomato_soup_can", **kwargs)
        try:
            assert ev.T_W_Osim[:2, 3] == pytest.approx(xy, abs=0.01)
        finally:
            ev.close()
    default = load_platform(make_platform(tmp_path, "trains_default"))
    assert default.config.training.object_xy == [0.55, 0.0] and default.config.training.object_yaw == 0.0

    args = build_parser().parse_args(["train", "--platform", "x", "--object", "mug", "--object-xy", "0.5,0.1"])
    assert args.object_xy == (0.5, 0.1) and args.object_yaw is None
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--platform", "x", "--object", "mug", "--object-xy", "0.5"])


# ---- defaults come from discovery -----------------------------------------------------------------------------------


def test_defaults_are_the_first_discovered_platform_with_what_is_needed():
    assert first_platform() == PLATFORMS[0]
    shipping = [n for n in PLATFORMS if with_repertoires("mug")(load_platform(n))]
    if shipping:
        assert first_platform("ships a mug", with_repertoires("mug")) == shipping[0]
    with pytest.raises(NotFoundError, match="no discovered platform ships a unicorn"):
        first_platform("ships a unicorn", with_repertoires("unicorn"))


@pytest.mark.slow
def test_the_cli_the_template_and_the_tests_work_without_fr3(tmp_path):
    """The shipped platforms but fr3, seen through QDGRASP_PLATFORM_PATH with the built-in folder hidden."""
    elsewhere = tmp_path / "platforms"
    elsewhere.mkdir()
    for name, folder in ((n, load_platform(n).folder) for n in ("ur5_sih",) if n in PLATFORMS):
        shutil.copytree(folder, elsewhere / name, ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "QDGRASP_TEST_SCAFFOLD_DIR"}
    env.update(QDGRASP_BUILTIN_PLATFORMS="0", QDGRASP_PLATFORM_PATH=str(elsewhere))
    qdgrasp = [sys.executable, "-m", "qdgrasp.skills.cli"]

    def run(*argv, timeout=300):
        return subprocess.run([*argv], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=timeout)

    listed = run(*qdgrasp, "platform", "list")
    assert listed.returncode == 0 and "fr3" not in listed.stdout and "ur5_sih" in listed.stdout
    assert run(*qdgrasp, "platform", "validate").returncode == 0
    created = run(*qdgrasp, "platform", "new", "my_robot", "--dir", str(elsewhere))
    assert created.returncode == 0, created.stderr
    assert "my_robot: valid" in run(*qdgrasp, "platform", "validate", "my_robot").stdout
    unknown = run(*qdgrasp, "platform", "show", "fr3")
    assert unknown.returncode == 2 and "unknown platform 'fr3'" in unknown.stderr

    collected = run(
        sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", str(ROOT / "tests")
    )
    assert collected.returncode == 0, collected.stdout[-3000:] + collected.stderr[-3000:]
    ids = [line for line in collected.stdout.splitlines() if "::" in line]
    assert len(ids) > 100 and not [i for i in ids if "fr3" in i.partition("[")[2]]  # none is parametrised over fr3
