"""The documentation runs: every fenced code block of README.md and docs/*.md is executed or validated, every link
and referenced file exists, and the words are the software's (no internal bookkeeping).

How each block is checked, by its language:

- ``python``: compiled, then run top to bottom, the blocks of one page sharing a namespace. A block whose first
  line is ``# given: a, b (...)`` uses names the page says where they come from, and one whose first line is
  ``# needs: ...`` needs what it says (a robot, minutes): those run their imports only, and may leave undefined
  no other names than the given ones (ruff's F821).
- ``yaml``: a tree (``tree:``) or a mission (``tasks:``) is loaded with the project's loaders, an object config
  (``mass_kg:``) and platform.yaml (or some of its sections) validated against their schemas. A first line
  ``# trees/name.yaml`` names the file; a page's trees are written together, so one may use another as a subtree.
- ``bash``: every ``qdgrasp`` command is parsed by the real argument parser (``SystemExit`` means a wrong command
  or flag), and every repository path it names exists, or is a file the page writes, or an output (``runs/``,
  ``--out``). The tree commands of a page that writes trees run for real on them.
- ``json``, ``toml``: parsed; ``text``: output, compared with what the software prints where a test makes it.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from qdgrasp.skills.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
LANGUAGES = {"python", "yaml", "bash", "json", "toml", "text"}
OUTPUT_FLAGS = {"--out", "--dir", "--checkpoint", "--runs"}
REPO_DIRS = ("platforms", "skills", "perception", "sim", "objects", "trees", "missions", "bench", "tests", "docs")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    lang: str
    code: str

    def __str__(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line} ({self.lang})"

    @property
    def named(self) -> str | None:
        """The file a YAML block shows, from its first line ``# path/name.yaml``."""
        m = re.match(r"#\s*(\S+\.ya?ml)\s*$", self.code.splitlines()[0]) if self.code else None
        return m.group(1) if m else None


def blocks(page: Path) -> list[Block]:
    text = page.read_text()
    return [Block(page, text[: m.start()].count("\n") + 1, m.group(1), m.group(2)) for m in FENCE.finditer(text)]


ALL = [b for page in PAGES for b in blocks(page)]


def ids(items) -> list[str]:
    return [str(i.relative_to(ROOT)) if isinstance(i, Path) else str(i) for i in items]


@pytest.mark.parametrize("block", ALL, ids=ids(ALL))
def test_every_block_names_a_language_we_check(block):
    assert block.lang in LANGUAGES, f"{block}: give the fence a language ({', '.join(sorted(LANGUAGES))})"


# ---- python ---------------------------------------------------------------------------------------------------------


def _marker(code: str) -> tuple[str, set[str]] | None:
    """``("given", names)`` or ``("needs", set())`` from the block's first line, else None (the block runs)."""
    first = code.splitlines()[0] if code else ""
    m = re.match(r"#\s*(given|needs):\s*(.*)", first)
    if not m:
        return None
    if m.group(1) == "needs":
        return "needs", set()
    return "given", {n.strip() for n in re.sub(r"\([^)]*\)", "", m.group(2)).split(",") if n.strip()}


def _undefined_names(code: str) -> set[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--isolated", "--select", "F821", "--output-format", "json", "-"],
        input=code,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return {re.search(r"`([^`]+)`", d["message"]).group(1) for d in json.loads(proc.stdout or "[]")}


PY_PAGES = [p for p in PAGES if any(b.lang == "python" for b in blocks(p))]


@pytest.mark.parametrize("page", PY_PAGES, ids=ids(PY_PAGES))
def test_python_blocks_run(page, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples name repository files relative to the checkout
    namespace: dict = {"__name__": f"docs_{page.stem}"}
    for block in (b for b in blocks(page) if b.lang == "python"):
        code = compile(block.code, str(block), "exec")
        marker = _marker(block.code)
        if marker is None:
            exec(code, namespace)
            continue
        undefined = _undefined_names(block.code) - set(namespace)
        assert undefined <= marker[1], f"{block}: names neither defined nor given: {sorted(undefined - marker[1])}"
        imports = [n for n in ast.parse(block.code).body if isinstance(n, ast.Import | ast.ImportFrom)]
        exec(compile(ast.Module(imports, []), str(block), "exec"), dict(namespace))  # the names it imports exist


# ---- yaml -----------------------------------------------------------------------------------------------------------


def _write_named(page: Path, folder: Path) -> dict[str, Path]:
    """Write the page's named YAML blocks under ``folder``; {shown name: written path}."""
    written = {}
    for block in blocks(page):
        if block.lang == "yaml" and block.named:
            path = folder / block.named
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(block.code)
            written[block.named] = path
    return written


def _required_params(data: dict) -> dict[str, str]:
    """A value for each required parameter of a tree: the catalogue's mug, a place on the table."""
    values = {"str": "mug", "list": "[0.5, 0.2]", "int": "1", "float": "0.5", "bool": "true", "key": "{k}"}
    return {
        name: values.get(d.get("type", "str"), "mug")
        for name, d in (data.get("params") or {}).items()
        if "default" not in d
    }


YAML = [b for b in ALL if b.lang == "yaml"]


@pytest.mark.parametrize("block", YAML, ids=ids(YAML))
def test_yaml_blocks_validate(block, tmp_path):
    from qdgrasp.objects.schema import ObjectConfig
    from qdgrasp.platforms.config import PlatformConfig
    from qdgrasp.skills.mission import load_mission
    from qdgrasp.skills.tree import load_tree
    from qdgrasp.yamlio import load_yaml, validate

    data = yaml.safe_load(block.code)
    assert isinstance(data, dict), f"{block}: not a mapping"
    written = _write_named(block.page, tmp_path)
    path = written.get(block.named) if block.named else None
    if path is None:
        path = tmp_path / "block.yaml"
        path.write_text(block.code)
    if "tree" in data:
        load_tree(path, _required_params(data))
    elif "tasks" in data:
        load_mission(path)
    elif "mass_kg" in data:
        validate(ObjectConfig, *load_yaml(path))
    elif set(data) & set(PlatformConfig.model_fields):  # platform.yaml, whole or a few of its sections
        _validate_platform_sections(data, *load_yaml(path))
    else:
        pytest.fail(f"{block}: neither a tree, a mission, an object config nor platform.yaml")


def _validate_platform_sections(data: dict, _, lines) -> None:
    """Each section of a platform.yaml (whole or a snippet) against its part of the schema; the checks across
    sections (joints named in the description, the driver's file) need the platform's folder."""
    from pydantic import TypeAdapter

    from qdgrasp.platforms.config import PlatformConfig

    fields = PlatformConfig.model_fields
    unknown = set(data) - set(fields)
    assert not unknown, f"{lines.file}: not platform.yaml sections: {sorted(unknown)}"
    for key, value in data.items():
        TypeAdapter(fields[key].annotation).validate_python(value)


# ---- bash -----------------------------------------------------------------------------------------------------------


def _commands(code: str) -> list[list[str]]:
    """The ``qdgrasp`` commands of a shell block, as argument lists (comments and ``&&`` chains handled)."""
    out = []
    for line in code.splitlines():
        words = shlex.split(line, comments=True)
        while words:
            cut = words.index("&&") if "&&" in words else len(words)
            argv, words = words[:cut], words[cut + 1 :]
            if argv and Path(argv[0]).name == "qdgrasp":
                out.append(argv[1:])
    return out


def _paths(argv: list[str]) -> list[str]:
    """The arguments naming repository files (not outputs)."""
    paths = []
    for i, arg in enumerate(argv):
        if (i and argv[i - 1] in OUTPUT_FLAGS) or arg.startswith("-"):
            continue
        if arg.split("/")[0] in REPO_DIRS and "/" in arg:
            paths.append(arg)
    return paths


BASH = [b for b in ALL if b.lang == "bash" and _commands(b.code)]


@pytest.mark.parametrize("block", BASH, ids=ids(BASH))
def test_bash_commands_parse_and_name_existing_files(block, tmp_path, capsys):
    written = _write_named(block.page, tmp_path)
    parser = build_parser()
    for argv in _commands(block.code):
        try:
            parser.parse_args(argv)
        except SystemExit:
            pytest.fail(f"{block}: `qdgrasp {shlex.join(argv)}` does not parse: {capsys.readouterr().err}")
        for path in _paths(argv):
            assert (ROOT / path).exists() or path in written, f"{block}: `qdgrasp {shlex.join(argv)}`: no {path}"
        if argv[0] == "tree" and any(p in written for p in _paths(argv)):  # the page's own trees: run it
            with contextlib.chdir(tmp_path):  # outputs (--out pick.xml) land there too
                assert main(argv) == 0, f"{block}: `qdgrasp {shlex.join(argv)}` failed: {capsys.readouterr().err}"


# ---- json, toml, text ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("block", [b for b in ALL if b.lang in ("json", "toml")], ids=str)
def test_data_blocks_parse(block):
    if block.lang == "json":  # the tick log's record
        assert set(json.loads(block.code)) == {"tick", "time", "root", "nodes", "blackboard"}
    else:
        data = tomllib.loads(block.code)
        from qdgrasp.platforms.registry import GRIPPER_KINDS, IK_BACKENDS, PROTOCOLS
        from qdgrasp.skills.tree.codes import ENTRY_POINT_GROUP as CODES_GROUP
        from qdgrasp.skills.tree.registry import ENTRY_POINT_GROUP

        groups = data.get("project", {}).get("entry-points", {})
        known = {ENTRY_POINT_GROUP, CODES_GROUP, "qdgrasp.platforms", "qdgrasp.detectors"}
        known |= {r.group for r in (PROTOCOLS, IK_BACKENDS, GRIPPER_KINDS)}
        assert not groups or set(groups) <= known, groups


def test_tree_validation_example_is_what_load_tree_prints(tmp_path):
    """docs/trees.md shows the errors of its example with two mistakes: they are the ones the loader prints."""
    page = ROOT / "docs" / "trees.md"
    written = _write_named(page, tmp_path)
    pick, detect = written["trees/pick.yaml"], written["trees/detect.yaml"]
    pick.write_text(
        pick.read_text().replace('candidates: "{candidates}", previous: "{tried}"', 'candidates: "{candidates}"')
    )
    detect.write_text("".join(line for line in detect.read_text().splitlines(True) if "memory: false" not in line))
    shown = next(b.code for b in blocks(page) if b.lang == "text" and b.code.startswith("trees/pick.yaml:"))
    err = io.StringIO()
    with contextlib.chdir(tmp_path), contextlib.redirect_stderr(err):
        assert main(["tree", "validate", "trees/pick.yaml", "--param", "object=mug"]) == 2
    assert err.getvalue().replace(f"{tmp_path}{os.sep}", "") == "error: " + shown


# ---- links, references, words -----------------------------------------------------------------------------------


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors."""
    heads = re.findall(r"^#+\s+(.*)$", FENCE.sub("", page.read_text()), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("page", PAGES, ids=ids(PAGES))
def test_links_and_referenced_files_exist(page):
    text = FENCE.sub("", page.read_text())
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://|mailto:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: link to {target}: no such file"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{page.name}: link to {target}: no such heading"
    for ref in re.findall(r"`([\w./-]+\.(?:md|json|yaml|py|npz|toml))`", text):
        if ref.split("/")[0] in (*REPO_DIRS, "README.md", "pyproject.toml") or ref.endswith(".md"):
            candidates = [ROOT / ref, page.parent / ref]
            assert any(c.exists() for c in candidates) or _shown_by_page(page, ref), (
                f"{page.name}: `{ref}`: no such file"
            )


def _shown_by_page(page: Path, ref: str) -> bool:
    """A file the page itself writes (a named YAML block), or creates with `qdgrasp platform new`."""
    named = {b.named for b in blocks(page) if b.named}
    created = {
        f"platforms/{argv[2]}"
        for b in blocks(page)
        if b.lang == "bash"
        for argv in _commands(b.code)
        if argv[:2] == ["platform", "new"]
    }
    return ref in named or any(ref.startswith(c + "/") for c in created)


BOOKKEEPING = re.compile(r"facts ?§|§ ?\d|\bfacts\.md\b|\bissue \d+|\bsession \d+|shared/", re.I)


@pytest.mark.parametrize("page", PAGES, ids=ids(PAGES))
def test_docs_speak_of_the_software(page):
    hits = [line for line in page.read_text().splitlines() if BOOKKEEPING.search(line)]
    assert not hits, f"{page.name}: internal bookkeeping in user documentation: {hits}"


def test_help_texts_speak_of_the_software():
    texts = []

    def walk(parser: argparse.ArgumentParser) -> None:
        texts.append(parser.format_help())
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub in action.choices.values():
                    walk(sub)

    walk(build_parser())
    hits = [line for text in texts for line in text.splitlines() if BOOKKEEPING.search(line)]
    assert len(texts) > 20 and not hits, hits
