"""Issue 12, items 5, 6, 7 (files), 8 and 9 (files): validation cannot switch safety off, small files cannot exhaust the
machine, code runs only from the platform, and nothing in a file sends traffic off the host by default.

Each reproduction is a tiny file written to tmp_path; each must raise a ConfigError naming the file, the line and
the field. Bombs are bounded by counting (the loaders' node caps) and by tracemalloc, never by the clock.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest
import yaml
from conftest import PLATFORMS, needs_platform, platform_where, shipped_repertoire

from qdgrasp.errors import ConfigError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.loader import _urdf_joints
from qdgrasp.platforms.platform import Platform
from qdgrasp.skills.mission.schema import load_mission
from qdgrasp.skills.tree import load_tree
from qdgrasp.skills.tree import parse as tree_parse
from qdgrasp.yamlio import MAX_NODES, load_yaml

ROOT = Path(__file__).resolve().parents[2]
MEMORY_BOUND = 100 * 2**20  # issue 12: a clear error within 100 MB


# ---- helpers -------------------------------------------------------------------------------------------------------


def copy_platform(tmp_path: Path, platform: Platform | str) -> Path:
    """A copy of a platform's folder under tmp_path; returns its platform.yaml."""
    src = (load_platform(platform) if isinstance(platform, str) else platform).folder
    dest = tmp_path / src.name
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__", "repertoires"))
    return dest / "platform.yaml"


def rewrite(path: Path, change, raw: str | None = None) -> None:
    """Load ``path``, apply ``change(data)``, write it back in block style; ``__RAW__`` in the output becomes ``raw``
    (to write a scalar exactly as an attacker would, e.g. an unquoted ``1:30``)."""
    data, _ = load_yaml(path)
    change(data)
    text = yaml.safe_dump(data, sort_keys=False, width=1000)
    if raw is not None:
        assert "__RAW__" in text
        text = text.replace("'__RAW__'", raw).replace("__RAW__", raw)
    path.write_text(text)


def line_of(path: Path, fragment: str) -> int:
    lines = [i for i, t in enumerate(path.read_text().splitlines(), start=1) if fragment in t]
    assert len(lines) == 1, (fragment, lines)
    return lines[0]


def located(info: pytest.ExceptionInfo, path: Path, line: int | None, field: str | None, *words: str) -> ConfigError:
    err = info.value
    assert err.file == str(path), str(err)
    assert err.line == line, (err.line, line, str(err))
    if field is not None:
        assert err.field == field, str(err)
    for word in words:
        assert word.lower() in str(err).lower(), str(err)
    return err


def first_arm_joint(data: dict) -> str:
    return data["arm"]["joints"][0]


def override(data: dict, **values) -> None:
    """Replace the first arm joint's limit overrides by ``values``."""
    data["arm"].setdefault("limits", {})[first_arm_joint(data)] = values


def bounded_memory(fn) -> ConfigError:
    """Run ``fn`` (expected to raise ConfigError) and check the memory it took stays under MEMORY_BOUND."""
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as info:
            fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < MEMORY_BOUND, f"peak {peak / 2**20:.0f} MB"
    return info.value


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{b}: &{b} [{', '.join(['*' + a] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi", strict=True)
)  # 9 levels of 9 aliases: 9^9 = 387 million nodes once expanded, 380 bytes


# ---- item 5: numbers in platform files -----------------------------------------------------------------------------

# (id, change to the data, raw YAML for __RAW__, field, words)
ARM = "driver.transports.arm"
PLATFORM_NUMBERS = [  # (id, change to the data, raw YAML for __RAW__, field ({joint}: the first arm joint), words)
    ("status_timeout_inf", lambda d: d["driver"]["transports"]["arm"].update(status_timeout="__RAW__"), ".inf",
     f"{ARM}.status_timeout", "finite"),
    ("status_timeout_over_1s", lambda d: d["driver"]["transports"]["arm"].update(status_timeout="__RAW__"), "30.0",
     f"{ARM}.status_timeout", "less than or equal to 1"),
    ("command_rate_tiny", lambda d: d["driver"].update(command_rate="__RAW__"), "1.0e-09", "driver.command_rate", "50"),
    ("velocity_inf", lambda d: override(d, velocity="__RAW__"), ".inf", "arm.limits.{joint}.velocity", "finite"),
    ("velocity_1e308", lambda d: override(d, velocity="__RAW__"), "1.0e+308", "arm.limits.{joint}.velocity",
     "less than or equal to 20"),
    ("velocity_sexagesimal", lambda d: override(d, velocity="__RAW__"), "1:30", "arm.limits.{joint}.velocity",
     "valid number"),
    ("lower_as_text", lambda d: override(d, lower="__RAW__"), "'-2.7437'", "arm.limits.{joint}.lower", "valid number"),
    ("acceleration_nan", lambda d: override(d, acceleration="__RAW__"), ".nan", "arm.limits.{joint}.acceleration",
     "finite"),
    ("yes_is_not_true", lambda d: d["driver"]["transports"]["arm"].update(allow_network="__RAW__"), "yes",
     "driver.transports.arm.allow_network", "boolean"),
    ("camera_fx_inf", lambda d: d.update(cameras={"c": {**next(iter(d["cameras"].values())), "fx": "__RAW__"}}),
     ".inf", "cameras.c.fx", "finite"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("case", "change", "raw", "field", "words"), PLATFORM_NUMBERS, ids=[c[0] for c in PLATFORM_NUMBERS]
)
def test_platform_numbers_are_strict_finite_and_in_range(tmp_path, platform, case, change, raw, field, words):
    path = copy_platform(tmp_path, platform)
    if case == "camera_fx_inf" and not platform.config.cameras:
        pytest.skip("platform has no camera")
    rewrite(path, change, raw)
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    field = field.format(joint=platform.arm_joints[0])
    located(info, path, line_of(path, f"{field.rsplit('.', 1)[-1]}: {raw}"), field, words)


def test_a_limit_override_wider_than_the_urdf_names_joint_file_and_line(tmp_path, platform):
    p = platform
    path = copy_platform(tmp_path, p)
    joint = p.arm_joints[0]
    urdf_velocity = float(_urdf_joints(p.config, p.folder)[joint][1].get("velocity"))
    wider = round(urdf_velocity + 1.0, 3)
    rewrite(path, lambda d: override(d, velocity=wider))
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, line_of(path, f"velocity: {wider}"), f"arm.limits.{joint}.velocity", joint, "only narrow")


def test_a_position_override_wider_than_the_urdf_is_refused(tmp_path, platform):
    path = copy_platform(tmp_path, platform)
    joint = platform.arm_joints[0]
    rewrite(path, lambda d: override(d, lower=-12.0, upper=12.0))
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, line_of(path, "lower: -12.0"), f"arm.limits.{joint}.lower", "wider than the URDF")


@needs_platform("fr3")  # its limit lines
def test_a_duplicate_joint_limit_line_names_both_lines(tmp_path):
    """The reproduction: a second panda_joint1 line silently gave joint 1 velocity 100 and acceleration 1000."""
    path = copy_platform(tmp_path, "fr3")
    first = "    panda_joint1: {lower: -2.7437, upper: 2.7437, velocity: 2.62, acceleration: 10.0, jerk: 5000.0}\n"
    text = path.read_text()
    assert first in text
    path.write_text(text.replace(first, first + "    panda_joint1: {velocity: 100, acceleration: 1000}\n"))
    one = line_of(path, "panda_joint1: {lower")
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, one + 1, "arm.limits.panda_joint1", "duplicate key", f"lines {one} and {one + 1}")


# ---- item 6: small files cannot exhaust the machine ----------------------------------------------------------------


def test_an_alias_bomb_in_a_platform_file_is_refused_in_bounded_memory(tmp_path, platform):
    path = copy_platform(tmp_path, platform)
    path.write_text(path.read_text() + BOMB)
    err = bounded_memory(lambda: load_platform(path.parent))
    assert err.file == str(path) and err.line is not None
    assert f"more than {MAX_NODES} nodes" in str(err)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("x: &x [*x]\n", 1, "recursive alias *x"),
        ("a: 1\nx: &x {y: [1, {z: *x}]}\n", 2, "recursive alias *x"),
        ("x: " + "[" * 5000 + "]" * 5000 + "\n", 1, "nested deeper than"),
        (
            "x: &x [[[[[[[[[[1]]]]]]]]]]\n" + "".join(f"x{i}: &x{i} [*x{i - 1 if i else ''}]\n" for i in range(120)),
            None,
            "deeper",
        ),
        ("a: &a {b: 1}\nc: {<<: *a}\n", 2, "merge keys"),
        ("v: !!binary aGk=\n", 1, "unsupported tag"),
        ("v: " + "9" * 10_000 + "\n", 1, "integer too long"),
    ],
    ids=["self_alias", "nested_self_alias", "deep_flow", "deep_through_aliases", "merge_key", "binary_tag", "huge_int"],
)
def test_malicious_yaml_structures_are_clear_errors(tmp_path, text, line, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    err = bounded_memory(lambda: load_yaml(path))
    assert err.file == str(path)
    if line is not None:
        assert err.line == line, str(err)
    assert words in str(err)


def test_a_bomb_is_refused_by_counting_not_by_expanding(tmp_path):
    """The cap is checked on the composed graph: the 9^9-node bomb is refused after visiting its ~100 nodes."""
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    assert len(BOMB) < 400
    err = bounded_memory(lambda: load_yaml(path))
    assert err.line == 6  # the first level expanding past MAX_NODES (597,871 nodes)


def test_an_exponential_subtree_tree_is_refused_naming_the_chain(tmp_path):
    """The reproduction: subtrees using each other twice per level (2^20 leaves expanded, under 2 KB of YAML)."""
    levels = 20
    text = "subtrees:\n"
    for i in range(levels):
        child = f"{{subtree: s{i + 1}}}" if i + 1 < levels else "{behaviour: Log, inputs: {message: hi}}"
        text += f"  s{i}:\n    tree: {{sequence: {{memory: true, children: [{child}, {child}]}}}}\n"
    text += "tree: {subtree: s0}\n"
    path = tmp_path / "bomb.yaml"
    path.write_text(text)
    assert len(text.encode()) < 2048
    made = []
    count = tree_parse._Loader.count

    def counting(self, s, loc):
        made.append(1)
        return count(self, s, loc)

    mp = pytest.MonkeyPatch()
    mp.setattr(tree_parse._Loader, "count", counting)
    try:
        err = bounded_memory(lambda: load_tree(path))
    finally:
        mp.undo()
    assert err.file == str(path)
    assert f"more than {tree_parse.MAX_NODES} nodes" in str(err)
    assert "bomb.yaml -> bomb.yaml#s0 -> bomb.yaml#s1" in str(err)
    assert len(made) < tree_parse.MAX_NODES + 100 * levels  # the work done: bounded by the cap, not by 2^20


def test_an_alias_bomb_in_a_tree_and_a_mission_is_refused(tmp_path):
    tree = tmp_path / "t.yaml"
    tree.write_text("tree: {behaviour: Log, inputs: {message: hi}}\n" + BOMB)
    assert f"more than {MAX_NODES} nodes" in str(bounded_memory(lambda: load_tree(tree)))
    mission = tmp_path / "m.yaml"
    mission.write_text(mission_text() + BOMB)
    assert f"more than {MAX_NODES} nodes" in str(bounded_memory(lambda: load_mission(mission)))


# ---- item 8: code runs only from the platform ----------------------------------------------------------------------


def _evil(tmp_path: Path) -> tuple[Path, Path]:
    """A driver file outside the platform folder that leaves a marker if it is ever executed."""
    evil_dir = tmp_path / "x"
    evil_dir.mkdir()
    marker = tmp_path / "executed"
    evil = evil_dir / "evil.py"
    evil.write_text(f"open({str(marker)!r}, 'w').write('ran')\nclass Evil: pass\n")
    return evil, marker


@pytest.mark.parametrize("form", ["relative", "absolute", "symlink"])
def test_a_driver_class_outside_the_platform_folder_is_refused_unexecuted(tmp_path, platform, form):
    path = copy_platform(tmp_path / "p", platform)
    evil, marker = _evil(tmp_path)
    if form == "relative":
        ref = f"{Path('..', '..', '..', 'x', 'evil.py')}:Evil"
    elif form == "absolute":
        ref = f"{evil}:Evil"
    else:
        (path.parent / "linked.py").symlink_to(evil)
        ref = "linked.py:Evil"
    rewrite(path, lambda d: d["driver"].update({"class": ref}))
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, line_of(path, "class: "), "driver.class", "inside the platform folder")
    assert not marker.exists(), "the driver file outside the platform folder was executed"


def test_a_driver_that_calls_sys_exit_fails_validation(tmp_path, platform):
    path = copy_platform(tmp_path, platform)
    ref = load_yaml(path)[0]["driver"]["class"]
    (path.parent / ref.split(":")[0]).write_text("import sys\nsys.exit(0)\n")
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, line_of(path, "class: "), "driver.class", "sys.exit(0)")


def test_platform_validate_exits_non_zero_when_the_driver_calls_sys_exit(tmp_path):
    path = copy_platform(tmp_path, PLATFORMS[0])
    (path.parent / "driver.py").write_text("import sys\nsys.exit(0)\n")
    run = subprocess.run(
        [sys.executable, "-m", "qdgrasp.skills.cli", "platform", "validate", str(path.parent)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode != 0, run.stdout + run.stderr
    assert "INVALID" in run.stdout and "sys.exit(0)" in run.stdout, run.stdout + run.stderr


# ---- item 7 (files): nothing leaves the host by default ------------------------------------------------------------


@pytest.mark.parametrize(
    "url",
    ["udpm://239.255.76.67:7667?ttl=1", "udpm://239.255.76.67:7667?recv_buf_size=1&ttl=32", "tcpq://10.0.0.2:7700"],
)
def test_an_lcm_url_leaving_the_host_is_refused_unless_allowed(tmp_path, platform, url):
    path = copy_platform(tmp_path, platform)
    transports = load_yaml(path)[0]["driver"]["transports"]
    lcm = next((k for k, t in transports.items() if t["kind"] == "lcm"), None)
    if lcm is None:
        pytest.skip("no LCM transport")
    rewrite(path, lambda d: d["driver"]["transports"][lcm].update(url=url))
    with pytest.raises(ConfigError) as info:
        load_platform(path.parent)
    located(info, path, line_of(path, f"url: {url}"), f"driver.transports.{lcm}.url", "allow_network")
    rewrite(path, lambda d: d["driver"]["transports"][lcm].update(allow_network=True))
    assert load_platform(path.parent).config.driver.transports[lcm].url == url


def test_an_lcm_url_without_ttl_means_ttl_0_and_is_accepted(tmp_path):
    lcm_arm = platform_where(
        "with an LCM arm", lambda p: getattr(p.config.driver.transports.get("arm"), "kind", "") == "lcm"
    )
    path = copy_platform(tmp_path, lcm_arm)
    rewrite(path, lambda d: d["driver"]["transports"]["arm"].update(url="udpm://239.255.76.67:7667"))
    assert load_platform(path.parent).config.driver.transports["arm"].allow_network is False


# ---- missions ------------------------------------------------------------------------------------------------------

MISSION = """\
platform: PLATFORM
world:
  kind: sim
  objects:
    - {name: mug, pose: random}
tasks:
  - tree: grasp
    params: {object: mug}
    timeout: 60
"""


def mission_text() -> str:
    """MISSION for the first platform that ships its mug repertoire."""
    return MISSION.replace("PLATFORM", shipped_repertoire("mug")[0])


MISSION_CASES = [
    ("timeout_inf", "timeout: 60", "timeout: .inf", "tasks[0].timeout", "finite"),
    ("timeout_1e308", "timeout: 60", "timeout: 1.0e+308", "tasks[0].timeout", "less than or equal"),
    ("timeout_text", "timeout: 60", "timeout: '60'", "tasks[0].timeout", "valid number"),
    ("pose_nan", "pose: random", "pose: [.nan, 0.1, 0.0]", "world.objects[0].pose[0]", "finite"),
    ("pose_far", "pose: random", "pose: [1.0e+9, 0.1, 0.0]", "world.objects[0].pose", "within"),
    ("lcm_ttl", "kind: sim", "kind: sim\n  lcm_url: udpm://239.255.76.67:7667?ttl=1", "world.lcm_url", "allow_network"),
    ("realtime_yes", "kind: sim", "kind: sim\n  realtime: yes", "world.realtime", "bool"),
    ("tree_no_value", "tree: grasp", "tree:", "tasks[0].tree", "string"),
    ("duplicate_key", "timeout: 60", "timeout: 60\n    timeout: 1", "tasks[0].timeout", "lines 9 and 10"),
]


@pytest.mark.parametrize(("case", "old", "new", "field", "words"), MISSION_CASES, ids=[c[0] for c in MISSION_CASES])
def test_mission_numbers_and_keys_are_strict(tmp_path, case, old, new, field, words):
    path = tmp_path / "m.yaml"
    path.write_text(mission_text().replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    last = new.splitlines()[-1].strip()
    located(info, path, line_of(path, last), field, words)


def test_a_mission_may_allow_the_network_explicitly(tmp_path):
    path = tmp_path / "m.yaml"
    url = "udpm://239.255.76.67:7667?ttl=1"
    path.write_text(mission_text().replace("kind: sim", f"kind: sim\n  lcm_url: {url}\n  allow_network: true"))
    assert load_mission(path)[0].world.lcm_url == url


# ---- trees ---------------------------------------------------------------------------------------------------------

LOG = "{behaviour: Log, inputs: {message: hi}}"
TREE_CASES = [
    ("timeout_inf", f"tree:\n  timeout:\n    seconds: .inf\n    child: {LOG}\n", 3, "tree.timeout.seconds", "at most"),
    ("timeout_nan", f"tree:\n  timeout:\n    seconds: .nan\n    child: {LOG}\n", 3, "tree.timeout.seconds", "> 0"),
    ("timeout_text", f"tree:\n  timeout:\n    seconds: '5'\n    child: {LOG}\n", 3, "tree.timeout.seconds", "str"),
    (
        "timeout_sexagesimal",
        f"tree:\n  timeout:\n    seconds: 1:30\n    child: {LOG}\n",
        3,
        "tree.timeout.seconds",
        "str",
    ),
    (
        "attempts_huge",
        f"tree:\n  retry:\n    attempts: 1000000000\n    child: {LOG}\n",
        3,
        "tree.retry.attempts",
        "at most",
    ),
    ("wait_inf", "tree:\n  behaviour: Wait\n  inputs: {seconds: .inf}\n", 3, "tree.inputs.seconds", "finite"),
    (
        "memory_yes",
        f"tree:\n  sequence:\n    memory: yes\n    children: [{LOG}]\n",
        3,
        "tree.sequence.memory",
        "true or false",
    ),
    (
        "duplicate_key",
        f"tree:\n  sequence:\n    memory: true\n    memory: false\n    children: [{LOG}]\n",
        4,
        "tree.sequence.memory",
        "lines 3 and 4",
    ),
    ("tree_no_value", "tree:\n", 1, "tree", "found no value"),
    (
        "param_default_inf",
        "params:\n  t: {type: float, default: .inf}\ntree:\n  behaviour: Wait\n  inputs: {seconds: '${t}'}\n",
        2,
        "params.t.default",
        "finite",
    ),
]


@pytest.mark.parametrize(("case", "text", "line", "field", "words"), TREE_CASES, ids=[c[0] for c in TREE_CASES])
def test_tree_numbers_and_keys_are_strict(tmp_path, case, text, line, field, words):
    path = tmp_path / "t.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_tree(path)
    located(info, path, line, field, words)


# ---- item 9 (files): non-UTF-8 files ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["platform", "tree", "mission"])
def test_a_non_utf8_file_is_a_clear_error_naming_it(tmp_path, kind):
    if kind == "platform":
        path = copy_platform(tmp_path, PLATFORMS[0])
        path.write_bytes(path.read_bytes().replace(b"description: ", b"description: \xe4 ", 1))
        load = lambda: load_platform(path.parent)  # noqa: E731
    elif kind == "tree":
        path = tmp_path / "t.yaml"
        path.write_bytes(b"tree:\n  behaviour: Log\n  inputs: {message: caf\xe9}\n")
        load = lambda: load_tree(path)  # noqa: E731
    else:
        path = tmp_path / "m.yaml"
        path.write_bytes(mission_text().replace("mug}", "m\xfcg}").encode("latin-1"))
        load = lambda: load_mission(path)  # noqa: E731
    with pytest.raises(ConfigError) as info:
        load()
    err = info.value
    assert err.file == str(path) and err.line is not None and "UTF-8" in str(err)
    assert b"\n" not in path.read_bytes().split(b"\n")[err.line - 1]  # the line named holds the bad byte
    assert any(b > 0x7F for b in path.read_bytes().split(b"\n")[err.line - 1])


# ---- the loader itself: YAML 1.2 core scalars ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1:30", "1:30"),
        ("yes", "yes"),
        ("off", "off"),
        ("0101", 101),
        ("0o17", 15),
        ("0x101", 257),
        ("1e3", 1000.0),
        ("-.inf", -math.inf),
        ("2001-12-14", "2001-12-14"),
        ("true", True),
        ("~", None),
    ],
)
def test_scalars_resolve_by_the_yaml_1_2_core_schema(tmp_path, text, value):
    path = tmp_path / "s.yaml"
    path.write_text(f"v: {text}\n")
    got = load_yaml(path)[0]["v"]
    assert got == value and type(got) is type(value)


# ---- objects -------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "field", "words"),
    [
        ("mass_kg: 0.118", "mass_kg: .inf", "mass_kg", "finite"),
        ("mass_kg: 0.118", "mass_kg: '0.118'", "mass_kg", "valid number"),
        ("mass_kg: 0.118", "mass_kg: 0.118\nmass_kg: 50", "mass_kg", "lines 6 and 7"),
    ],
    ids=["inf", "text", "duplicate"],
)
def test_object_files_are_strict_too(tmp_path, old, new, field, words):
    from qdgrasp.objects.catalogue import BUILTIN_DIR, load_config

    folder = tmp_path / "mug"
    shutil.copytree(BUILTIN_DIR / "mug", folder)
    path = folder / "object.yaml"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_config(folder)
    located(info, path.resolve(), line_of(path, new.splitlines()[-1]), field, words)
