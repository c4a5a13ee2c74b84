"""The failure-code registry: the loader rejects unregistered codes, Leaf.fail refuses them, the docs list them all."""

from __future__ import annotations

import ast
import re
import textwrap
import time
from pathlib import Path
from typing import ClassVar

import pytest
from py_trees.common import Status

from qdgrasp.skills.tree import Failure, Leaf, Port, TreeValidationError, build, codes, load_tree, register
from qdgrasp.skills.tree.codes import installed, origin, register_codes, registered

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, text: str, name: str = "t.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_retry_naming_an_unregistered_code_is_rejected_with_its_line_and_the_nearest_code(tmp_path):
    path = write(
        tmp_path,
        """\
        tree:
          retry:
            attempts: 3
            codes: [no_plan, track_lots]
            child: {behaviour: Wait, inputs: {seconds: 0.1}}
        """,
    )
    with pytest.raises(TreeValidationError) as err:
        load_tree(path)
    exc = err.value
    assert (exc.file, exc.line, exc.field) == (str(path), 4, "tree.retry.codes[1]")
    assert "unknown failure code 'track_lots' (did you mean 'track_lost'?)" in str(exc)
    assert "registered codes: " in str(exc) and "no_plan" in str(exc).split("registered codes: ")[1]
    assert len(exc.problems) == 1  # no_plan is registered


def test_a_retry_code_given_by_a_parameter_is_checked_once_substituted(tmp_path):
    path = write(
        tmp_path,
        """\
        params:
          code: {type: str, default: no_plam}
        tree:
          retry:
            attempts: 2
            codes: ["${code}"]
            child: {behaviour: Wait, inputs: {seconds: 0.1}}
        """,
    )
    with pytest.raises(TreeValidationError, match=r"'no_plam' \(did you mean 'no_plan'\?\)"):
        load_tree(path)
    assert load_tree(path, {"code": "no_plan"}).root.codes == ["no_plan"]


def test_fail_with_an_unregistered_code_is_rejected_at_load(tmp_path):
    path = write(tmp_path, "tree: {behaviour: Fail, inputs: {code: not_fuond}}\n")
    with pytest.raises(TreeValidationError) as err:
        load_tree(path)
    assert (
        err.value.line == 1
        and "Fail: input 'code': unknown failure code 'not_fuond' (did you mean 'not_found'?)" in str(err.value)
    )


@register("TestTypo")
class Typo(Leaf):
    """Fails with a code nobody registered: from update, or raised in its work."""

    inputs: ClassVar = {"where": Port(str, default="update")}

    def initialise(self) -> None:
        if self.read("where") == "work":
            self.start_work(self.work)

    @staticmethod
    def work() -> None:
        raise Failure("no_plna", "a typo")

    def update(self) -> Status:
        if self.read("where") == "work":
            return self.work_status()
        return self.fail("no_plna", "a typo")


@pytest.mark.parametrize("where", ["update", "work"])
def test_leaf_fail_refuses_an_unregistered_code_as_a_bug(tmp_path, where):
    root = build(load_tree(write(tmp_path, f"tree: {{behaviour: TestTypo, inputs: {{where: {where}}}}}\n")))
    with pytest.raises(ValueError, match=r"TestTypo 't' fails with unknown failure code 'no_plna' \(did you mean"):
        for _ in range(500):  # the work raises at once; bounded all the same
            root.tick_once()
            time.sleep(0.01)


def test_a_code_registered_twice_with_another_meaning_is_a_conflict():
    register_codes({"test_twice": "one meaning"}, "a")
    register_codes({"test_twice": "one meaning"}, "b")  # the same meaning: fine
    with pytest.raises(ValueError, match="registered twice with different meanings: by a and by c"):
        register_codes({"test_twice": "another meaning"}, "c")


def _codes_in_source() -> dict[str, str]:
    """Every literal code passed to Failure(...) or .fail(...) in the skills, with where it is."""
    found = {}
    for path in sorted((ROOT / "skills").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call) or not node.args:
                continue
            name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
            first = node.args[0]
            if name in ("Failure", "fail", "record_failure") and isinstance(first, ast.Constant):
                found.setdefault(first.value, f"{path.relative_to(ROOT)}:{node.lineno}")
            if name == "record_failure" and len(node.args) > 2 and isinstance(node.args[2], ast.Constant):
                found.setdefault(node.args[2].value, f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_every_code_the_skills_fail_with_is_registered():
    found = _codes_in_source()
    assert {"no_plan", "track_lost", "missing_input", "timeout", "guard"} <= set(found)  # the scan sees them
    unregistered = {code: where for code, where in found.items() if code not in registered()}
    assert not unregistered


def test_every_code_the_shipped_trees_retry_on_is_registered():
    for path in sorted((ROOT / "trees").glob("*.yaml")):
        for listed in re.findall(r"codes:\s*\[([^\]]*)\]", path.read_text()):
            for code in listed.split(","):
                assert code.strip() in registered(), f"{path.name}: {code.strip()}"


def test_the_docs_list_exactly_the_registered_codes_with_their_meaning():
    text = (ROOT / "docs" / "trees.md").read_text()
    section = text.split("## Failure reasons", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([a-z_0-9]+)` \| (framework|grasp skill) \| (.+?) \|$", section, re.M)
    assert {code: meaning for code, _, meaning in rows} == installed()
    assert all((who == "framework") == (origin(code) == codes.__name__) for code, who, _ in rows)


def test_the_codes_the_mission_docs_say_behaviours_fail_with_are_registered():
    text = (ROOT / "docs" / "missions.md").read_text()
    rows = [line.split("|") for line in text.splitlines() if line.startswith("| `")]
    said = {code for row in rows if len(row) > 4 for code in re.findall(r"`([a-z_]+)`", row[3])}
    assert {"track_lost", "no_plan", "grasp_failed"} <= said  # the table is found
    assert said <= set(installed())
