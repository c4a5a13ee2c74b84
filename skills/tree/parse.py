"""Loading tree files: YAML -> validated ``TreeSpec``, with every problem located before anything runs.

Each problem names the file, the line and the path in the tree (``tree.sequence.children[2].retry.child``); all
problems found are collected and raised together as one ``TreeValidationError`` (a ``ConfigError``).

Subtrees are found by name: first among the ``subtrees:`` of the file that uses them, then as ``<name>.yaml`` in the
directory of that file, in the built-in ``trees/`` folder, and in the directories of ``QDGRASP_TREE_PATH``
(os.pathsep-separated). Each use of a subtree is an *instance*: its ``${param}`` references are substituted, its
relative keys ``{key}`` live in the instance's own namespace (``/<instance name>/key``), and its node names are
qualified with the instance name. Parameters of type ``key`` are how a subtree reads and writes its caller's keys.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.skills.tree import codes as failure_codes
from qdgrasp.skills.tree import registry
from qdgrasp.skills.tree.leaf import FAILURE_KEY, FAILURES_KEY
from qdgrasp.skills.tree.paths import TREE_PATH_ENV, available_trees, find_tree, search_path
from qdgrasp.skills.tree.ports import Key, Port, describe, is_key_text, parse_key
from qdgrasp.skills.tree.spec import (
    Action,
    Condition,
    Guard,
    Inverter,
    Node,
    Parallel,
    Param,
    ParamDecl,
    Retry,
    Selector,
    Sequence,
    Subtree,
    Template,
    Timeout,
    TreeSpec,
    Where,
)
from qdgrasp.yamlio import LineMap, Loc, dotted, load_yaml, parse_yaml

FILE_KEYS = ("description", "params", "subtrees", "tree")
SUBTREE_KEYS = ("description", "params", "tree")
SETTINGS = {
    "sequence": ("name", "memory", "children"),
    "selector": ("name", "memory", "children"),
    "parallel": ("name", "policy", "selected", "synchronise", "children"),
    "retry": ("name", "attempts", "codes", "child"),
    "timeout": ("name", "seconds", "child"),
    "inverter": ("name", "child"),
    "guard": ("name", "condition", "child"),
}
LEAF_KEYS = {"behaviour": ("behaviour", "name", "inputs", "outputs"), "subtree": ("subtree", "name", "params")}
KINDS = (*SETTINGS, *LEAF_KEYS)
POLICIES = ("success_on_all", "success_on_one", "success_on_selected")
PARAM_TYPES: dict[str, Any] = {"str": str, "int": int, "float": float, "bool": bool, "list": list, "dict": dict}
PARAM_TYPE_NAMES = (*PARAM_TYPES, "any", "key")
CONDITION_OPS = ("exists", "equals", "not_equals")
PARAM_RE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")
_NOT_KEY_RE = re.compile(r"[^A-Za-z0-9_/]")
_BAD = object()  # a value already reported as a problem
MAX_NODES = 10_000  # nodes of a tree once every subtree use is expanded (trees/grasp.yaml: about 50)
MAX_SUBTREE_DEPTH = 32  # subtrees used inside subtrees, levels deep
MAX_SECONDS = 7 * 24 * 3600.0  # a timeout longer than a week is a typo, not a plan
MAX_ATTEMPTS = 1000  # retry attempts


# ---- problems ------------------------------------------------------------------------------------------------------


def instance_namespace(name: str) -> str:
    """The blackboard namespace of the subtree instance ``name`` (``pick/look`` -> ``/pick/look``)."""
    return "/" + "/".join(re.sub(r"[^A-Za-z0-9_]", "_", part) for part in name.split("/"))


@dataclass(frozen=True)
class Problem:
    file: str | None
    line: int | None
    field: str | None
    message: str

    def __str__(self) -> str:
        return str(ConfigError(self.message, file=self.file, line=self.line, field=self.field))


class TreeValidationError(ConfigError):
    """Every problem found in a tree; located (file, line, field) at the first, the others listed after it."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        first = problems[0]
        message = first.message
        if len(problems) > 1:
            message += f"\n({len(problems) - 1} more problem(s))\n" + "\n".join(f"  {p}" for p in problems[1:])
        super().__init__(message, file=first.file, line=first.line, field=first.field)


# ---- loaded files and definitions ----------------------------------------------------------------------------------


@dataclass(eq=False)
class _File:
    path: Path
    lines: LineMap
    main: _Definition | None = None
    inline: dict[str, _Definition] = field(default_factory=dict)


@dataclass(eq=False)
class _Definition:
    """A tree file's ``tree:`` or one of its named ``subtrees:``."""

    name: str
    file: _File
    loc: Loc
    params: dict[str, ParamDecl]
    body: Any
    description: str
    id: str = ""

    @property
    def label(self) -> str:
        return self.file.path.name + (f"#{self.name}" if self.loc else "")


@dataclass(eq=False)
class _Scope:
    """One parse of a definition: an instance (``values`` given) or its template (``values`` None)."""

    definition: _Definition
    values: dict[str, Any] | None
    namespace: str = "/"
    prefix: str = ""
    stack: tuple[_Definition, ...] = ()
    names: dict[str, Loc] = field(default_factory=dict)
    pending: list[tuple[Subtree, _Definition, Loc]] = field(default_factory=list)

    @property
    def lines(self) -> LineMap:
        return self.definition.file.lines

    @property
    def template(self) -> bool:
        return self.values is None


# ---- the loader ----------------------------------------------------------------------------------------------------


class _Loader:
    def __init__(self) -> None:
        self.problems: list[Problem] = []
        self.files: dict[Path, _File | None] = {}
        self.ids: set[str] = set()
        self.expanded = 0  # instance nodes made so far, against MAX_NODES

    # problems

    def err(self, lines: LineMap, loc: Loc, message: str, line_of: Loc | None = None) -> None:
        """Record a problem at ``loc`` (the field path), on the line of ``line_of`` when given."""
        problem = Problem(lines.file, lines.line(line_of or loc), dotted(loc) or None, message)
        if problem not in self.problems:
            self.problems.append(problem)

    def fatal(self, s: _Scope, loc: Loc, message: str) -> None:
        """A problem that stops loading at once (further expansion would only repeat it, at great cost)."""
        self.err(s.lines, loc, message)
        self.raise_if_any()

    def count(self, s: _Scope, loc: Loc) -> None:
        """One more node in the expanded tree; refuse trees whose subtree uses multiply beyond ``MAX_NODES``."""
        if s.template:
            return
        self.expanded += 1
        if self.expanded > MAX_NODES:
            chain = " -> ".join(d.label for d in (*s.stack, s.definition))
            self.fatal(
                s,
                loc,
                f"the tree expands to more than {MAX_NODES} nodes (subtrees used within subtrees multiply): "
                f"stopped expanding {chain}",
            )

    def raise_if_any(self) -> None:
        if self.problems:
            files = list(dict.fromkeys(p.file for p in self.problems))
            raise TreeValidationError(sorted(self.problems, key=lambda p: (files.index(p.file), p.line or 0)))

    # files

    def file(self, path: Path) -> _File | None:
        path = path.resolve()
        if path in self.files:
            return self.files[path]
        self.files[path] = None
        try:
            data, lines = load_yaml(path)
        except ConfigError as exc:
            prefix = str(ConfigError("", file=exc.file, line=exc.line, field=exc.field))
            self.problems.append(Problem(exc.file, exc.line, exc.field, str(exc).removeprefix(prefix)))
            return None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            self.err(
                lines,
                (),
                f"expected a mapping with 'tree:' (and optional {', '.join(FILE_KEYS)}); found {describe(data)}",
            )
            return None
        for key in data:
            if key not in FILE_KEYS:
                self.err(lines, (key,), f"unknown top-level key '{key}'; expected: {', '.join(FILE_KEYS)}")
        tf = _File(path, lines)
        tf.main = self.definition(tf, path.stem, (), data)
        subtrees = data.get("subtrees") or {}
        if not isinstance(subtrees, dict):
            self.err(
                lines, ("subtrees",), f"expected a mapping of subtree names to subtrees; found {describe(subtrees)}"
            )
            subtrees = {}
        for name, body in subtrees.items():
            loc = ("subtrees", name)
            if not (isinstance(name, str) and _NAME_RE.fullmatch(name)):
                self.err(lines, loc, f"expected a subtree name of letters, digits, '_' and '-'; found {name!r}")
            elif not isinstance(body, dict):
                self.err(
                    lines,
                    loc,
                    f"expected a mapping with 'tree:' (and optional params:, description:); found {describe(body)}",
                )
            else:
                for key in body:
                    if key not in SUBTREE_KEYS:
                        self.err(
                            lines, (*loc, key), f"unknown key '{key}' of a subtree; expected: {', '.join(SUBTREE_KEYS)}"
                        )
                tf.inline[name] = self.definition(tf, name, loc, body)
        self.files[path] = tf
        return tf

    def definition(self, tf: _File, name: str, loc: Loc, data: dict) -> _Definition:
        if "tree" not in data:
            self.err(tf.lines, loc, "missing 'tree': the root node of the tree")
        elif data["tree"] is None:
            self.err(tf.lines, (*loc, "tree"), "expected the root node of the tree under 'tree:'; found no value")
        description = data.get("description") or ""
        if not isinstance(description, str):
            self.err(tf.lines, (*loc, "description"), f"expected text; found {describe(description)}")
            description = ""
        params = self.param_decls(data.get("params"), (*loc, "params"), tf.lines)
        return _Definition(name, tf, loc, params, data.get("tree"), description.strip())

    def param_decls(self, raw: Any, loc: Loc, lines: LineMap) -> dict[str, ParamDecl]:
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            self.err(
                lines,
                loc,
                f"expected a mapping of parameter names to {{type: ..., default: ...}}; found {describe(raw)}",
            )
            return {}
        decls = {}
        for name, d in raw.items():
            ploc = (*loc, name)
            if not (isinstance(name, str) and PARAM_RE.fullmatch("${" + name + "}")):
                self.err(lines, ploc, f"expected a parameter name of letters, digits and '_'; found {name!r}")
                continue
            if not isinstance(d, dict):
                self.err(
                    lines, ploc, f"expected {{type: ..., required: ..., default: ..., doc: ...}}; found {describe(d)}"
                )
                continue
            for key in d:
                if key not in ("type", "required", "default", "doc"):
                    self.err(lines, (*ploc, key), f"unknown key '{key}'; expected: type, required, default, doc")
            kind = d.get("type")
            if kind not in PARAM_TYPE_NAMES:
                self.err(
                    lines,
                    (*ploc, "type") if "type" in d else ploc,
                    f"expected a parameter type, one of {', '.join(PARAM_TYPE_NAMES)}; found {kind!r}",
                )
                continue
            required = d.get("required")
            if required is not None and not isinstance(required, bool):
                self.err(lines, (*ploc, "required"), f"expected true or false; found {describe(required)}")
                continue
            if required and "default" in d:
                self.err(lines, (*ploc, "default"), "a required parameter has no default (drop one of the two)")
                continue
            decl = ParamDecl(
                name,
                kind,
                "default" not in d if required is None else required,
                d.get("default"),
                str(d.get("doc") or ""),
            )
            if (
                decl.default is not None
                and self.param_value(decl, decl.default, (*ploc, "default"), lines, None) is _BAD
            ):
                continue
            decls[name] = decl
        return decls

    def param_value(self, decl: ParamDecl, value: Any, loc: Loc, lines: LineMap, namespace: str | None) -> Any:
        """A parameter value checked against its declared type; key values resolved in ``namespace``."""
        if isinstance(value, Param):
            return value
        if decl.type == "key":
            if isinstance(value, Key):
                return value
            if is_key_text(value):
                try:
                    return parse_key(value, namespace)
                except ValueError as exc:
                    self.err(lines, loc, str(exc))
                    return _BAD
            self.err(
                lines, loc, f"parameter '{decl.name}' is a blackboard key, written '{{name}}'; found {describe(value)}"
            )
            return _BAD
        if not _finite(value):
            self.err(lines, loc, f"parameter '{decl.name}': expected finite numbers; found {describe(value)}")
            return _BAD
        if decl.type == "any":
            return value
        try:
            return Port(PARAM_TYPES[decl.type]).coerce(value)
        except TypeError as exc:
            self.err(lines, loc, f"parameter '{decl.name}': {exc}")
            return _BAD

    # definitions -> nodes

    def id_of(self, defn: _Definition) -> str:
        if not defn.id:
            base, n = defn.name.replace("/", "_"), 1
            defn.id = base
            while defn.id in self.ids:
                n += 1
                defn.id = f"{base}_{n}"
            self.ids.add(defn.id)
        return defn.id

    def instance(
        self, defn: _Definition, values: dict[str, Any], namespace: str, prefix: str, stack: tuple[_Definition, ...]
    ) -> Node | None:
        full = dict(values)
        for name, decl in defn.params.items():
            if name not in full and not decl.required:
                default = decl.default
                if decl.type == "key" and default is not None:
                    default = parse_key(default, namespace)
                full[name] = default
        return self.body(_Scope(defn, full, namespace, prefix, stack))

    def template(self, defn: _Definition) -> Node | None:
        return self.body(_Scope(defn, None))

    def body(self, s: _Scope) -> Node | None:
        self.id_of(s.definition)
        if s.definition.body is None:
            return None  # reported as "missing 'tree'"
        root = self.node(s.definition.body, (*s.definition.loc, "tree"), s)
        if root is None:
            return None
        self.assign_names(root, s)
        if not s.template:
            self.expand(s)
        return root

    def assign_names(self, root: Node, s: _Scope) -> None:
        """Unnamed nodes get their kind (or behaviour) as name, numbered when taken; then all are qualified."""
        used = set(s.names)
        for node in root.walk():
            if node.explicit_name:
                continue
            if node is root and not s.definition.loc:
                base = s.definition.name
            elif isinstance(node, Action):
                base = node.behaviour
            elif isinstance(node, Subtree):
                base = Path(node.ref).stem
            else:
                base = node.kind
            name, n = base, 1
            while name in used:
                n += 1
                name = f"{base}_{n}"
            used.add(name)
            node.name = name
        for node in root.walk():
            node.name = s.prefix + node.name
            if isinstance(node, Parallel):
                node.selected = [s.prefix + name for name in node.selected]

    def expand(self, s: _Scope) -> None:
        for node, defn, loc in s.pending:
            if defn is s.definition or defn in s.stack or len(s.stack) + 1 >= MAX_SUBTREE_DEPTH:
                chain = " -> ".join(d.label for d in (*s.stack, s.definition, defn))
                if len(s.stack) + 1 >= MAX_SUBTREE_DEPTH:
                    self.fatal(s, loc, f"subtrees nested more than {MAX_SUBTREE_DEPTH} levels deep: {chain}")
                self.err(s.lines, loc, f"subtree cycle: {chain}", (*loc, "subtree"))
                continue
            namespace = instance_namespace(node.name)
            body = self.instance(defn, node.params, namespace, node.name + "/", (*s.stack, s.definition))
            if body is not None:
                node.children = [body]

    def where(self, s: _Scope, loc: Loc, kind: str) -> Where:
        """The node's path, on the line of its kind key (``- behaviour: Wait``, ``sequence:``)."""
        return Where(s.lines.file, s.lines.line((*loc, kind)), dotted(loc))

    def node(self, data: Any, loc: Loc, s: _Scope) -> Node | None:
        self.count(s, loc)
        if not isinstance(data, dict):
            self.err(s.lines, loc, f"expected a node: a mapping with one of {', '.join(KINDS)}; found {describe(data)}")
            return None
        kinds = [k for k in data if k in KINDS]
        if not kinds:
            found = ", ".join(f"'{k}'" for k in data) or "an empty mapping"
            self.err(s.lines, loc, f"unknown node kind {found}; expected one of: {', '.join(KINDS)}")
            return None
        if len(kinds) > 1:
            self.err(s.lines, loc, f"a node has one kind; found {' and '.join(kinds)} (nest one inside the other)")
            return None
        kind = kinds[0]
        if kind in LEAF_KEYS:
            for key in data:
                if key not in LEAF_KEYS[kind]:
                    self.err(
                        s.lines,
                        (*loc, key),
                        f"unknown key '{key}' of a {kind} node; expected: {', '.join(LEAF_KEYS[kind])}",
                    )
            name = self.explicit_name(data.get("name"), (*loc, "name"), s)
            make = self.behaviour if kind == "behaviour" else self.subtree
            return make(data, loc, s, name)
        for key in data:
            if key != kind:
                self.err(
                    s.lines,
                    (*loc, key),
                    f"unexpected key '{key}' next to '{kind}': the settings of a {kind} "
                    f"go inside it ({kind}: {{{key}: ...}})",
                )
        sloc = (*loc, kind)
        settings = data[kind] if data[kind] is not None else {}
        if not isinstance(settings, dict):
            self.err(
                s.lines,
                sloc,
                f"expected the {kind}'s settings ({', '.join(SETTINGS[kind])}) as a mapping; "
                f"found {describe(settings)}",
            )
            return None
        for key in settings:
            if key not in SETTINGS[kind]:
                self.err(
                    s.lines, (*sloc, key), f"unknown setting '{key}' of {kind}; expected: {', '.join(SETTINGS[kind])}"
                )
        name = self.explicit_name(settings.get("name"), (*sloc, "name"), s)
        common = {"name": name or "", "explicit_name": name is not None, "where": self.where(s, loc, kind)}
        return getattr(self, kind)(settings, sloc, s, common)

    def explicit_name(self, raw: Any, loc: Loc, s: _Scope) -> str | None:
        if raw is None:
            return None
        if not isinstance(raw, str) or not raw.strip() or "/" in raw:
            self.err(s.lines, loc, f"expected a non-empty node name without '/'; found {describe(raw)}")
            return None
        if raw in s.names:
            first = s.lines.line(s.names[raw])
            self.err(
                s.lines,
                loc,
                f"duplicate node name '{raw}' (first used at line {first}); names are unique within a tree or subtree",
            )
            return None
        s.names[raw] = loc
        return raw

    # values

    def sub(self, value: Any, loc: Loc, s: _Scope) -> Any:
        """Substitute ``${param}``: a whole-string reference keeps the value's type, a partial one becomes text."""
        if isinstance(value, str):
            names = PARAM_RE.findall(value)
            if not names:
                if "${" in value:
                    self.err(s.lines, loc, f"malformed parameter reference in {value!r}: write ${{name}}")
                    return _BAD
                return value
            declared = s.definition.params
            unknown = [n for n in names if n not in declared]
            if unknown:
                self.err(
                    s.lines,
                    loc,
                    f"unknown parameter '${{{unknown[0]}}}'; declared: "
                    f"{', '.join(declared) or 'none'} (declare it under params:)",
                )
                return _BAD
            whole = PARAM_RE.fullmatch(value)
            if s.template:
                return Param(whole.group(1)) if whole else value
            if whole:
                return s.values[whole.group(1)]
            return PARAM_RE.sub(lambda m: _as_text(s.values[m.group(1)]), value)
        if isinstance(value, list):
            items = [self.sub(v, (*loc, i), s) for i, v in enumerate(value)]
            return _BAD if any(v is _BAD for v in items) else items
        if isinstance(value, dict):
            entries = {k: self.sub(v, (*loc, k), s) for k, v in value.items()}
            return _BAD if any(v is _BAD for v in entries.values()) else entries
        return value

    def binding(self, raw: Any, loc: Loc, s: _Scope) -> Any:
        value = self.sub(raw, loc, s)
        if value is _BAD or isinstance(value, Key | Param):
            return value
        if is_key_text(value):
            if s.template and "${" in value:
                return Key(value[1:-1])  # a key built from parameters: shown as written
            try:
                return parse_key(value, None if s.template else s.namespace)
            except ValueError as exc:
                self.err(s.lines, loc, str(exc))
                return _BAD
        return value

    def number(self, settings: dict, key: str, sloc: Loc, s: _Scope, kind: type, what: str, most: float) -> Any:
        """A positive number at most ``most`` (finite: ``.inf`` would switch a timeout off)."""
        if key not in settings:
            self.err(s.lines, sloc, f"missing '{key}': {what}")
            return _BAD
        value = self.sub(settings[key], (*sloc, key), s)
        if value is _BAD or isinstance(value, Param):
            return value
        ok = isinstance(value, int | float) and not isinstance(value, bool) and value > 0
        if kind is int:
            ok = ok and isinstance(value, int)
        if not ok:
            self.err(s.lines, (*sloc, key), f"expected {what}; found {describe(value)}")
            return _BAD
        if not value <= most:  # also nan
            self.err(s.lines, (*sloc, key), f"expected {what}, at most {most:g}; found {value}")
            return _BAD
        return value

    # control nodes

    def children(self, settings: dict, sloc: Loc, s: _Scope) -> list[Node]:
        raw = settings.get("children")
        if raw is None:
            self.err(s.lines, sloc, "missing 'children': a list of nodes")
            return []
        if not isinstance(raw, list) or not raw:
            self.err(s.lines, (*sloc, "children"), f"expected a non-empty list of nodes; found {describe(raw)}")
            return []
        nodes = [self.node(item, (*sloc, "children", i), s) for i, item in enumerate(raw)]
        return [n for n in nodes if n is not None]

    def child(self, settings: dict, sloc: Loc, s: _Scope) -> list[Node]:
        if settings.get("child") is None:
            self.err(s.lines, sloc, "missing 'child': the one node this decorates")
            return []
        raw = settings["child"]
        if isinstance(raw, list):
            self.err(s.lines, (*sloc, "child"), "expected one node (wrap several in a sequence); found a list")
            return []
        node = self.node(raw, (*sloc, "child"), s)
        return [node] if node is not None else []

    def memory(self, settings: dict, sloc: Loc, s: _Scope, kind: str) -> bool:
        if "memory" not in settings:
            resume = "the running child" if kind == "sequence" else "the running choice"
            self.err(
                s.lines,
                sloc,
                f"missing 'memory': a {kind} must say memory: true (resume at {resume}) or "
                "memory: false (reactive: re-tick earlier children every tick)",
            )
            return False
        memory = settings["memory"]
        if not isinstance(memory, bool):
            self.err(s.lines, (*sloc, "memory"), f"expected true or false; found {describe(memory)}")
            return False
        return memory

    def sequence(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        return Sequence(**common, memory=self.memory(st, sloc, s, "sequence"), children=self.children(st, sloc, s))

    def selector(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        return Selector(**common, memory=self.memory(st, sloc, s, "selector"), children=self.children(st, sloc, s))

    def parallel(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        policy = st.get("policy")
        if policy is None:
            self.err(s.lines, sloc, f"missing 'policy': one of {', '.join(POLICIES)}")
        elif policy not in POLICIES:
            self.err(
                s.lines,
                (*sloc, "policy"),
                f"expected a parallel policy, one of {', '.join(POLICIES)}; found {policy!r}",
            )
        children = self.children(st, sloc, s)
        selected = st.get("selected")
        if policy == "success_on_selected":
            named = [c.name for c in children if c.explicit_name]
            if not (isinstance(selected, list) and selected and all(isinstance(n, str) for n in selected)):
                self.err(
                    s.lines,
                    (*sloc, "selected") if "selected" in st else sloc,
                    f"success_on_selected needs 'selected': a non-empty list of child names; "
                    f"found {describe(selected)}",
                )
                selected = []
            for i, name in enumerate(selected):
                if name not in named:
                    self.err(
                        s.lines,
                        (*sloc, "selected", i),
                        f"'{name}' is not the name of a child of this parallel; "
                        f"named children: {', '.join(named) or 'none (give the children names)'}",
                    )
        elif selected is not None:
            self.err(s.lines, (*sloc, "selected"), "'selected' applies only to policy success_on_selected")
        synchronise = st.get("synchronise")
        if synchronise is not None and not isinstance(synchronise, bool):
            self.err(s.lines, (*sloc, "synchronise"), f"expected true or false; found {describe(synchronise)}")
        elif synchronise is not None and policy == "success_on_one":
            self.err(
                s.lines, (*sloc, "synchronise"), "success_on_one has no 'synchronise' (it ends at the first success)"
            )
        sync = policy != "success_on_one" if synchronise is None else bool(synchronise)
        return Parallel(
            **common, policy=policy or "", synchronise=sync, selected=list(selected or []), children=children
        )

    def retry(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        attempts = self.number(st, "attempts", sloc, s, int, "the number of attempts, an integer >= 1", MAX_ATTEMPTS)
        codes = self.sub(st.get("codes"), (*sloc, "codes"), s)
        if isinstance(codes, str):
            codes = [codes]
        valid = isinstance(codes, list) and codes and all(isinstance(c, str | Param) for c in codes)
        if codes is not None and codes is not _BAD and not isinstance(codes, Param) and not valid:
            self.err(s.lines, (*sloc, "codes"), f"expected a list of failure codes to retry; found {describe(codes)}")
            codes = None
        elif valid:
            for i, code in enumerate(codes):
                if isinstance(code, str) and not failure_codes.is_registered(code):
                    self.err(s.lines, (*sloc, "codes", i), failure_codes.unknown(code))
        return Retry(
            **common,
            attempts=1 if attempts is _BAD else attempts,
            codes=None if codes is _BAD else codes,
            children=self.child(st, sloc, s),
        )

    def timeout(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        seconds = self.number(st, "seconds", sloc, s, float, "a duration in seconds, > 0", MAX_SECONDS)
        if isinstance(seconds, int):
            seconds = float(seconds)
        return Timeout(**common, seconds=1.0 if seconds is _BAD else seconds, children=self.child(st, sloc, s))

    def inverter(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node:
        return Inverter(**common, children=self.child(st, sloc, s))

    def guard(self, st: dict, sloc: Loc, s: _Scope, common: dict) -> Node | None:
        condition = self.condition(st, sloc, s)
        children = self.child(st, sloc, s)
        if condition is None:
            return None
        return Guard(**common, condition=condition, children=children)

    def condition(self, st: dict, sloc: Loc, s: _Scope) -> Condition | None:
        loc = (*sloc, "condition")
        raw = st.get("condition")
        if not isinstance(raw, dict):
            self.err(
                s.lines,
                loc if "condition" in st else sloc,
                f"expected 'condition': {{key: '{{name}}', exists: true | equals: V | not_equals: V}}; "
                f"found {describe(raw)}",
            )
            return None
        for key in raw:
            if key not in ("key", *CONDITION_OPS):
                self.err(
                    s.lines,
                    (*loc, key),
                    f"unknown key '{key}' of a condition; expected: key, {', '.join(CONDITION_OPS)}",
                )
        ops = [op for op in CONDITION_OPS if op in raw]
        if len(ops) != 1:
            self.err(
                s.lines,
                loc,
                f"a condition tests one thing: exactly one of {', '.join(CONDITION_OPS)}; "
                f"found {', '.join(ops) or 'none'}",
            )
            return None
        key = self.binding(raw.get("key"), (*loc, "key"), s)
        if key is _BAD:
            return None
        if not isinstance(key, Key | Param):
            self.err(
                s.lines,
                (*loc, "key") if "key" in raw else loc,
                f"expected the blackboard key to test, written '{{name}}'; found {describe(key)}",
            )
            return None
        value = self.sub(raw[ops[0]], (*loc, ops[0]), s)
        if value is _BAD:
            return None
        if ops[0] == "exists" and not isinstance(value, bool | Param):
            self.err(s.lines, (*loc, "exists"), f"expected true or false; found {describe(value)}")
            return None
        return Condition(key if isinstance(key, Key) else Key(key.name), ops[0], value)

    # leaves

    def behaviour(self, data: dict, loc: Loc, s: _Scope, name: str | None) -> Node | None:
        bname, at = data["behaviour"], (*loc, "behaviour")
        if not isinstance(bname, str):
            self.err(s.lines, at, f"expected a behaviour name; found {describe(bname)}")
            return None
        try:
            cls = registry.get(bname)
        except (ConfigError, NotFoundError) as exc:
            self.err(s.lines, at, str(exc))
            return None
        bound: dict[str, dict[str, Any]] = {"inputs": {}, "outputs": {}}
        given: dict[str, dict] = {}
        for section, ports, other in (("inputs", cls.inputs, cls.outputs), ("outputs", cls.outputs, cls.inputs)):
            raw = data.get(section) or {}
            if not isinstance(raw, dict):
                self.err(
                    s.lines, (*loc, section), f"expected a mapping of port names to bindings; found {describe(raw)}"
                )
                raw = {}
            given[section] = raw
            for port, value in raw.items():
                ploc = (*loc, section, port)
                if port not in ports:
                    hint = f" ('{port}' is an {'output' if section == 'inputs' else 'input'})" if port in other else ""
                    self.err(
                        s.lines,
                        ploc,
                        f"unknown {section[:-1]} port '{port}' of {bname}{hint}; its {section}: "
                        f"{', '.join(ports) or 'none'}",
                    )
                    continue
                binding = self.binding(value, ploc, s)
                if binding is _BAD:
                    continue
                if section == "outputs" and not isinstance(binding, Key | Param):
                    self.err(
                        s.lines,
                        ploc,
                        f"an output is bound to a blackboard key, such as '{{{port}}}'; found {describe(binding)}",
                    )
                    continue
                if section == "inputs" and not isinstance(binding, Key | Param):
                    try:
                        binding = ports[port].coerce(binding)
                    except TypeError as exc:
                        self.err(s.lines, ploc, f"input '{port}' of {bname}: {exc}")
                        continue
                    if not _finite(binding):
                        self.err(s.lines, ploc, f"input '{port}' of {bname}: expected finite numbers; found {binding}")
                        continue
                bound[section][port] = binding
        for section, ports in (("inputs", cls.inputs), ("outputs", cls.outputs)):
            for port, spec in ports.items():
                if spec.required and port not in given[section]:
                    doc = f" ({spec.doc})" if spec.doc else ""
                    self.err(s.lines, loc, f"missing required {section[:-1]} '{port}' of {bname}{doc}", at)
        if not s.template:
            for message in cls.check({**bound["inputs"], **bound["outputs"]}):
                self.err(s.lines, loc, f"{bname}: {message}", at)
        required = frozenset(p for p, spec in cls.inputs.items() if spec.required)
        return Action(
            name=name or "",
            explicit_name=name is not None,
            where=self.where(s, loc, "behaviour"),
            behaviour=bname,
            inputs=bound["inputs"],
            outputs=bound["outputs"],
            required_inputs=required,
        )

    def subtree(self, data: dict, loc: Loc, s: _Scope, name: str | None) -> Node | None:
        ref, at = data["subtree"], (*loc, "subtree")
        if not isinstance(ref, str) or not ref:
            self.err(s.lines, at, f"expected the name of a subtree or tree file; found {describe(ref)}")
            return None
        defn = self.resolve(ref, s, at)
        raw = data.get("params") or {}
        if not isinstance(raw, dict):
            self.err(
                s.lines, (*loc, "params"), f"expected a mapping of parameter names to values; found {describe(raw)}"
            )
            raw = {}
        if defn is None:
            return None
        values = {}
        for pname, value in raw.items():
            ploc = (*loc, "params", pname)
            decl = defn.params.get(pname)
            if decl is None:
                self.err(
                    s.lines,
                    ploc,
                    f"unknown parameter '{pname}' of subtree '{ref}'; its parameters: "
                    f"{', '.join(defn.params) or 'none'}",
                )
                continue
            value = self.sub(value, ploc, s)
            if value is not _BAD:
                value = self.param_value(decl, value, ploc, s.lines, None if s.template else s.namespace)
            if value is not _BAD:
                values[pname] = value
        missing = [p for p, d in defn.params.items() if d.required and p not in raw]
        if missing:
            self.err(s.lines, loc, f"missing required parameter(s) {', '.join(missing)} of subtree '{ref}'", at)
        complete = not missing and len(values) == len(raw)  # else the call is reported; its body is not expanded
        node = Subtree(
            name=name or "",
            explicit_name=name is not None,
            where=self.where(s, loc, "subtree"),
            ref=ref,
            tree_id=self.id_of(defn),
            params=values,
        )
        if complete:
            s.pending.append((node, defn, loc))
        return node

    def resolve(self, ref: str, s: _Scope, loc: Loc) -> _Definition | None:
        tf = s.definition.file
        if ref in tf.inline:
            return tf.inline[ref]
        path = find_tree(ref, tf.path.parent)
        if path is None:
            dirs = ", ".join(str(d) for d in search_path(tf.path.parent))
            self.err(
                s.lines,
                loc,
                f"unknown subtree '{ref}'; subtrees in {tf.path.name}: "
                f"{', '.join(tf.inline) or 'none'}; tree files: {', '.join(available_trees(tf.path.parent))} "
                f"(searched {dirs}; add folders with {TREE_PATH_ENV})",
            )
            return None
        loaded = self.file(path)
        return loaded.main if loaded is not None else None

    # the whole tree

    def top_params(self, defn: _Definition, given: Mapping[str, Any]) -> dict[str, Any]:
        """The main tree's parameters; strings (command line, mission files) are parsed as YAML for typed params."""
        lines, values = defn.file.lines, {}
        for name, value in given.items():
            decl = defn.params.get(name)
            if decl is None:
                self.err(
                    lines,
                    ("params",),
                    f"unknown parameter '{name}' given; {defn.label} declares: {', '.join(defn.params) or 'none'}",
                )
                continue
            if isinstance(value, str) and decl.type not in ("str", "key", "any"):
                try:
                    value = parse_yaml(value, f"parameter '{name}'")[0]
                except ConfigError as exc:
                    self.err(lines, ("params", name), str(exc))
                    continue
            value = self.param_value(decl, value, ("params", name), lines, "/")
            if value is not _BAD:
                values[name] = value
        for name, decl in defn.params.items():
            if decl.required and name not in given:
                self.err(
                    lines,
                    ("params", name),
                    f"missing required parameter '{name}' (give it as "
                    f"params={{'{name}': ...}} or --param {name}=VALUE)",
                )
        return values


def _finite(value: Any) -> bool:
    """No inf or nan anywhere in a literal (numbers, lists, tuples, arrays, mappings)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_finite(v) for v in value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
        return bool(np.all(np.isfinite(value)))
    return True


def _as_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def unwritten_reads(root: Node, provided: Iterable[str] = ()) -> list[str]:
    """Warnings for required inputs bound to keys that no earlier node (in tick order) writes nor the mission gives.

    A warning, not an error: a key may be written on an earlier pass of a retry loop, or by code outside the tree.
    """
    written = {FAILURE_KEY, FAILURES_KEY}
    written |= {parse_key(k if is_key_text(k) else "{" + k + "}").path for k in provided}
    warnings = []
    for node in root.walk():
        for key in sorted(node.reads() - written):
            warnings.append(
                f"{node.where}: '{node.name}' reads {{{key}}}, which no earlier node writes and no "
                "mission input provides"
            )
        written |= node.writes()
    return warnings


def _locate(path_or_name: str | os.PathLike) -> Path:
    path = Path(path_or_name)
    if path.is_file():
        return path
    found = find_tree(str(path_or_name))
    if found is not None:
        return found
    raise NotFoundError(
        f"no tree '{path_or_name}': not a file, nor a tree on the search path "
        f"({', '.join(str(d) for d in search_path()) or 'empty'}); available: {', '.join(available_trees()) or 'none'}"
    )


def load_tree(
    path_or_name: str | os.PathLike, params: Mapping[str, Any] | None = None, *, blackboard: Iterable[str] = ()
) -> TreeSpec:
    """Load and validate a tree file (a path, or a name on the tree search path) with its parameters.

    ``blackboard``: keys the mission puts on the blackboard before the first tick (silences read-before-write
    warnings for them). Raises TreeValidationError (a ConfigError) listing every problem found.
    """
    path = _locate(path_or_name)
    loader = _Loader()
    tf = loader.file(path)
    root = None
    if tf is not None and tf.main is not None:
        before = len(loader.problems)
        values = loader.top_params(tf.main, params or {})
        if len(loader.problems) == before:  # an instance needs its parameters; the template is checked regardless
            root = loader.instance(tf.main, values, "/", "", ())
    # every definition of every file read also parses as a template: unused subtrees are checked too, and the
    # templates are what the XML export draws
    templates: dict[str, Template] = {}
    done: set[Path] = set()
    while todo := [f for path, f in loader.files.items() if f is not None and path not in done]:
        for loaded in todo:  # a template may load further files: loop until none is new
            done.add(loaded.path)
            for defn in [loaded.main, *loaded.inline.values()]:
                if defn is not None:
                    node = loader.template(defn)
                    templates[defn.id] = Template(defn.id, str(loaded.path), defn.description, defn.params, node)
    loader.raise_if_any()
    assert tf is not None and tf.main is not None and root is not None
    main = tf.main.id
    ordered = {main: templates.pop(main), **templates}
    return TreeSpec(
        tf.main.id, tf.path, tf.main.description, dict(values), root, ordered, unwritten_reads(root, blackboard)
    )
