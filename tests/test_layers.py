"""Dependencies point one way (docs/architecture.md): every reference from one of our modules to another, parsed
from the source, goes down the table below or stays in its own package.

A reference is an ``import`` or ``from ... import`` (relative ones resolved, inside functions and ``TYPE_CHECKING``
blocks too), a string that starts a module (``-m qdgrasp.x``, or a list element naming one), and a
``"module:attribute"`` string (entry points, behaviour ports). The entry points in pyproject.toml follow the same
table: a group's targets must be importable by the package that loads the group.
"""

from __future__ import annotations

import ast
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = "qdgrasp"  # qdgrasp.errors, qdgrasp.yamlio: usable by every package, importing none of the others

# package -> the packages of ours it may use besides itself and the core (the layer rules)
MAY_USE: dict[str, frozenset[str]] = {
    "skills": frozenset({"perception", "sim", "platforms", "objects", "trees", "missions"}),
    "perception": frozenset({"platforms", "objects"}),
    "sim": frozenset({"platforms", "objects"}),
    "platforms": frozenset(),
    "objects": frozenset(),
    "trees": frozenset(),
    "missions": frozenset(),
    CORE: frozenset(),
}

# inside skills: the runtime (tree loader, mission executive, monitors, the context) knows no skill; skills plug in
# through entry points and the context. The command line and the ROS 2 adapter are the edge and may use everything.
RUNTIME = ("qdgrasp.skills.tree", "qdgrasp.skills.mission", "qdgrasp.skills.monitor", "qdgrasp.skills.context")
EDGE = ("qdgrasp.skills.cli", "qdgrasp.skills.ros2")
# (file, skill) uses of a skill the runtime still makes, with their reason; the set only shrinks
RUNTIME_DEBTS = {
    # a mission's `pose: random` is drawn where the grasp skill's repertoire reaches (session.reachable_pose): to
    # become a placement that the skill registers
    ("skills/mission/session.py", "qdgrasp.skills.grasp"),
}

DASH_M = re.compile(r"(?:^|\s)-m\s+(qdgrasp(?:\.\w+)+)")
MODULE_ATTR = re.compile(r"^(qdgrasp(?:\.\w+)+):\w+(?:\.\w+)*$")
MODULE = re.compile(r"^qdgrasp(?:\.\w+)+$")


def package_dirs() -> dict[str, Path]:
    """Import name -> folder, from pyproject's package-dir (the one place the layout is declared)."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    return {name: ROOT / folder for name, folder in dirs.items()}


def platform_folders(dirs: dict[str, Path]) -> set[str]:
    """The concrete platform folders (imported by nobody: the loader finds them by path)."""
    return {p.parent.name for p in dirs["qdgrasp.platforms"].glob("*/platform.yaml")}


def package_of(module: str) -> str | None:
    """Our package a dotted name belongs to (``qdgrasp.sim.world`` -> ``sim``, ``qdgrasp.errors`` -> the core)."""
    parts = module.split(".")
    if parts[0] != "qdgrasp":
        return None
    return parts[1] if len(parts) > 1 and parts[1] in MAY_USE else CORE


@dataclass(frozen=True)
class Reference:
    file: Path
    line: int
    module: str
    how: str  # "import", "string"

    def where(self, root: Path = ROOT) -> str:
        return f"{self.file.relative_to(root)}:{self.line}"


def module_name(path: Path, dirs: dict[str, Path]) -> tuple[str, bool]:
    """The dotted name of a source file, and whether it is a package's ``__init__``."""
    best = max((n for n, d in dirs.items() if path.is_relative_to(d)), key=lambda n: len(dirs[n].parts))
    rel = path.relative_to(dirs[best]).with_suffix("").parts
    is_init = rel[-1] == "__init__"
    return ".".join((best, *(rel[:-1] if is_init else rel))), is_init


def _docstrings(tree: ast.Module) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                ids.add(id(first.value))
    return ids


def references(path: Path, dirs: dict[str, Path]) -> list[Reference]:
    """Every reference from ``path`` to a module of ours (see the module docstring)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    name, is_init = module_name(path, dirs)
    package = name if is_init else name.rpartition(".")[0]
    docs = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [Reference(path, node.lineno, a.name, "import") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            # `from qdgrasp.platforms import camera` names a module: check the longer name
            found += [Reference(path, node.lineno, f"{target}.{a.name}", "import") for a in node.names]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            text = node.value.strip()
            named = [m.group(1) for m in DASH_M.finditer(text)]
            if m := MODULE_ATTR.match(text):
                named.append(m.group(1))
            elif MODULE.match(text) and package_of(text) != CORE:  # not an entry-point group or a logger name
                named.append(text)
            found += [Reference(path, node.lineno, n, "string") for n in named]
    return [r for r in found if r.module.split(".")[0] == "qdgrasp"]


def broken_rule(ref: Reference, dirs: dict[str, Path]) -> str | None:
    """Why ``ref`` breaks a layer rule, or None when it does not."""
    name, _ = module_name(ref.file, dirs)
    src, dst = package_of(name), package_of(ref.module)
    parts = ref.module.split(".")
    own_folder = src == "platforms" and name.split(".")[:3] == parts[:3]
    if dst == "platforms" and len(parts) > 2 and parts[2] in platform_folders(dirs) and not own_folder:
        return f"names the concrete platform folder {parts[2]}/ (load platforms through the loader)"
    if dst == src == "skills":
        return _skill_rule(ref, name)
    if dst in (src, CORE):
        return None
    if dst not in MAY_USE[src]:
        allowed = ", ".join(sorted(MAY_USE[src])) or "nothing of ours but the core"
        return f"{src} -> {dst} goes against the layers ({src} may use: {allowed})"
    return None


def _within(module: str, prefixes: tuple[str, ...]) -> str | None:
    return next((p for p in prefixes if module == p or module.startswith(p + ".")), None)


def _skill_rule(ref: Reference, src: str) -> str | None:
    """The runtime inside skills uses no skill (a skill: any package of skills that is neither runtime nor edge)."""
    runtime = _within(src, RUNTIME)
    if not runtime or ref.module == "qdgrasp.skills" or _within(ref.module, RUNTIME) or _within(ref.module, EDGE):
        return None
    rel = str(ref.file.relative_to(ROOT)) if ref.file.is_relative_to(ROOT) else str(ref.file)
    if any(rel == f and _within(ref.module, (m,)) for f, m in RUNTIME_DEBTS):
        return None
    skill = ".".join(ref.module.split(".")[:3])
    return f"the skill runtime ({runtime}) uses the skill {skill} (skills plug into the runtime, not the reverse)"


def source_files() -> list[Path]:
    dirs = package_dirs()
    nested = [d for n, d in dirs.items() if n != CORE]
    files = []
    for name, folder in dirs.items():
        for path in sorted(folder.rglob("*.py")):
            if ".venv" in path.parts or (name == CORE and any(path.is_relative_to(d) for d in nested)):
                continue
            if name == CORE and path.parent != folder:
                continue
            files.append(path)
    return files


def violations() -> list[str]:
    dirs = package_dirs()
    out = []
    for path in source_files():
        for ref in references(path, dirs):
            if why := broken_rule(ref, dirs):
                out.append(f"{ref.where()}: {ref.how} of {ref.module}: {why}")
    return out


def module_exists(module: str, dirs: dict[str, Path]) -> bool:
    """``module`` is one of our source files or packages (``qdgrasp.sim.world``, ``qdgrasp.platforms``)."""
    best = max((n for n in dirs if module == n or module.startswith(n + ".")), key=len, default=None)
    if best is None:
        return False
    path = dirs[best].joinpath(*module[len(best) + 1 :].split(".")) if module != best else dirs[best]
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def dangles(ref: Reference, dirs: dict[str, Path]) -> bool:
    """``ref`` names a module that does not exist (a moved module's old name left behind, in an import or a string);
    ``from a.b import c`` is fine when ``c`` is a module or ``a.b`` exists (``c``, then, is a name in it)."""
    if module_exists(ref.module, dirs):
        return False
    return not (ref.how == "import" and module_exists(ref.module.rpartition(".")[0], dirs))


def dangling() -> list[str]:
    dirs = package_dirs()
    return [
        f"{ref.where()}: {ref.how} of {ref.module}: no such module"
        for path in source_files()
        for ref in references(path, dirs)
        if dangles(ref, dirs)
    ]


def test_every_reference_names_a_module_that_exists():
    found = dangling()
    assert not found, "references to modules that do not exist:\n" + "\n".join(found)


def test_the_table_covers_every_package():
    assert set(package_dirs()) == {f"qdgrasp.{p}" if p != CORE else CORE for p in MAY_USE}, (
        "pyproject's package-dir and MAY_USE list different packages: give every package its row"
    )


def test_dependencies_point_one_way():
    found = violations()
    assert not found, "layer rules broken:\n" + "\n".join(found)


def _group_loaders(dirs: dict[str, Path]) -> dict[str, set[str]]:
    """Entry-point group -> the packages whose code names it (the ones that load it)."""
    loaders: dict[str, set[str]] = {}
    for path in source_files():
        pkg = package_of(module_name(path, dirs)[0])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("qdgrasp."):
                loaders.setdefault(node.value, set()).add(pkg)
    return loaders


def entry_point_errors(project: dict, loaders: dict[str, set[str]]) -> list[str]:
    """What is wrong with the entry points and scripts of pyproject's ``project`` table (the CLI is the top)."""
    groups = {"console scripts": project.get("scripts", {}), **project.get("entry-points", {})}
    wrong = []
    for group, eps in groups.items():
        users = {"skills"} if group == "console scripts" else loaders.get(group, set())
        for name, target in eps.items():
            dst = package_of(target.split(":")[0].strip())
            if dst is None:
                continue
            if not users:
                wrong.append(f"pyproject.toml [{group}] {name}: no package of ours loads the group '{group}'")
            for src in sorted(users):
                if dst not in (src, CORE) and dst not in MAY_USE[src]:
                    wrong.append(
                        f"pyproject.toml [{group}] {name} = {target}: loaded by {src}, which may not use {dst}"
                    )
    return wrong


def test_entry_points_point_down():
    loaders = _group_loaders(package_dirs())
    assert "skills" in loaders.get("qdgrasp.behaviours", set()), "the behaviour registry's group was not found"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wrong = entry_point_errors(project, loaders)
    assert not wrong, "\n".join(wrong)


def test_entry_point_checker_finds_a_group_pointing_up():
    project = {"entry-points": {"qdgrasp.platforms": {"arm": "qdgrasp.skills.grasp.x:Arm"}, "other.group": {}}}
    assert entry_point_errors(project, {"qdgrasp.platforms": {"platforms"}}) == [
        "pyproject.toml [qdgrasp.platforms] arm = qdgrasp.skills.grasp.x:Arm: loaded by platforms, which may not use "
        "skills"
    ]
    assert entry_point_errors({"entry-points": {"qdgrasp.nobody": {"a": "qdgrasp.sim.x:A"}}}, {})[0].endswith(
        "no package of ours loads the group 'qdgrasp.nobody'"
    )


# --- the checker itself, on sources that break each kind of rule ---------------------------------------------------


@pytest.fixture
def tree(tmp_path):
    """A scratch copy of the layout: write modules into it and run the checker over them."""
    for pkg in MAY_USE:
        (tmp_path / ("qdgrasp" if pkg == CORE else pkg)).mkdir()
    (tmp_path / "platforms" / "arm7").mkdir()
    (tmp_path / "platforms" / "arm7" / "platform.yaml").write_text("name: arm7\n")
    dirs = {CORE: tmp_path / "qdgrasp", **{f"qdgrasp.{p}": tmp_path / p for p in MAY_USE if p != CORE}}

    def check(rel: str, source: str) -> list[str]:
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(source)
        return [f"{r.line} {why}" for r in references(path, dirs) if (why := broken_rule(r, dirs))]

    check.dangling = lambda rel: [r.module for r in references(tmp_path / rel, dirs) if dangles(r, dirs)]

    return check


def test_checker_finds_sideways_upward_and_hidden_references(tree):
    assert tree("sim/camera.py", "from qdgrasp.perception.camera import Frame\n") == [
        "1 sim -> perception goes against the layers (sim may use: objects, platforms)"
    ]
    assert tree("perception/x.py", "import numpy\n\ndef f():\n    from ..skills import cli\n") == [
        "4 perception -> skills goes against the layers (perception may use: objects, platforms)"
    ]
    typing_only = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from qdgrasp.sim.world import World\n"
    assert tree("platforms/a.py", typing_only)[0].startswith("3 platforms -> sim")
    assert tree("sim/p.py", 'ARGS = ["python", "-m", "qdgrasp.skills.cli", "sim-server"]\n')[0].startswith(
        "1 sim -> skills"
    )
    assert tree("sim/q.py", 'CMD = "python -m qdgrasp.skills.cli sim-server"\n')[0].startswith("1 sim -> skills")
    assert tree("perception/r.py", 'PORT = "qdgrasp.skills.grasp.behaviours:Detect"\n')[0].startswith(
        "1 perception -> skills"
    )
    assert tree("objects/s.py", "from qdgrasp.platforms import camera\n")[0].startswith("1 objects -> platforms")
    assert tree("sim/t.py", "from qdgrasp.platforms.arm7.driver import Arm7\n") == [
        "1 names the concrete platform folder arm7/ (load platforms through the loader)"
    ]


def test_checker_allows_what_the_table_allows(tree):
    ok = (
        '"""python -m qdgrasp.skills.cli in a docstring is prose, not a reference."""\n'
        "from qdgrasp.errors import QDGraspError\nfrom qdgrasp.platforms.camera import Frame\n"
        "from qdgrasp.objects import load_object\nfrom . import world\n"
    )
    assert tree("sim/ok.py", ok) == []
    assert tree("skills/mission/ok.py", "from ...perception import pose\nfrom qdgrasp.sim.world import World\n") == []
    assert tree("skills/cli.py", "from qdgrasp.skills.grasp.plot import plot_repertoire\n") == []
    assert tree("skills/grasp/b.py", "from qdgrasp.skills.context import SkillContext\n") == []


def test_checker_keeps_the_skill_runtime_free_of_skills(tree):
    assert tree("skills/mission/executive.py", "from qdgrasp.skills.grasp.context import SkillContext\n") == [
        "1 the skill runtime (qdgrasp.skills.mission) uses the skill qdgrasp.skills.grasp "
        "(skills plug into the runtime, not the reverse)"
    ]
    assert tree("skills/monitor/rrd.py", "def f():\n    from ..grasp.execution import GraspPlan\n")[0].startswith(
        "2 the skill runtime (qdgrasp.skills.monitor)"
    )


def test_the_architecture_page_shows_this_table():
    """docs/architecture.md's rule table is the one enforced here (one table, shown and checked)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    rows = re.findall(r"^\| (\w+) \| ([^|]+) \|$", text[text.index("| package | may use |") :], re.M)
    shown = {
        pkg: frozenset() if used.strip() == "nothing of ours" else frozenset(used.replace(" ", "").split(","))
        for pkg, used in rows
        if pkg != "package"
    }
    assert shown == MAY_USE, f"docs/architecture.md's table and MAY_USE differ: {shown} != {dict(MAY_USE)}"


def test_checker_finds_old_names_of_moved_modules(tree):
    tree("platforms/camera.py", "class Frame: ...\n")
    source = (
        "from qdgrasp.platforms.camera import Frame\n"
        "from qdgrasp.perception.camera import Frame\n"
        'T = "qdgrasp.perception.noise:k"\n'
    )
    assert tree("perception/uses.py", source) == []
    assert tree.dangling("perception/uses.py") == ["qdgrasp.perception.camera.Frame", "qdgrasp.perception.noise"]
