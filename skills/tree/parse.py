"""Loading tree files: YAML -> validated ``TreeSpec``, with every problem located before anything runs.

Each problem names the file, the line and the path in the tree (``tree.sequence.children[2].retry.child``); all
problems found are collected and raised together as one ``TreeValidationError`` (a ``ConfigError``).

Subtrees are found by name: first among the ``subtrees:`` of the file that uses them, then as ``<name>.yaml`` in the
directory of that file, in the built-in ``trees/`` folder, and in the directories of ``QDGRASP_TREE_PATH``
(os.pathsep-separated). Each use of a subtree is an *instance*: its ``${param}`` references are substituted, its
relative keys ``{key}`` live in the instance's own namespace (``/<instance name>/key``), and its node names are
qualified with the instance name. Parameters of type ``key`` are how a subtree reads and writes its caller's keys.

Each parse of a definition (an instance, or its template for the XML export) runs the same passes: its body is
*shaped* (``nodes``: pydantic models of each node kind, once per definition), *substituted* (``substitute``),
*bound* (``bind``: behaviours, ports, keys, numbers, codes), named, then *expanded* (``expand``: the instances of the
subtrees it uses). This module reads the files, their parameters, and runs the passes.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.skills.tree import nodes
from qdgrasp.skills.tree.bind import Binder, finite
from qdgrasp.skills.tree.expand import MAX_NODES, MAX_SUBTREE_DEPTH, Expander, instance_namespace
from qdgrasp.skills.tree.leaf import FAILURE_KEY, FAILURES_KEY
from qdgrasp.skills.tree.paths import TREE_PATH_ENV, available_trees, find_tree, search_path
from qdgrasp.skills.tree.ports import Key, Port, describe, is_key_text, parse_key
from qdgrasp.skills.tree.problems import Problem, Problems, TreeValidationError
from qdgrasp.skills.tree.spec import Node, Param, ParamDecl, Template, TreeSpec
from qdgrasp.skills.tree.substitute import BAD, PARAM_RE, substitute
from qdgrasp.yamlio import LineMap, Loc, load_yaml, parse_yaml

__all__ = ["MAX_NODES", "MAX_SUBTREE_DEPTH", "PARAM_RE", "Problem", "TreeValidationError", "instance_namespace"]
PARAM_TYPES: dict[str, Any] = {"str": str, "int": int, "float": float, "bool": bool, "list": list, "dict": dict}
_UNSHAPED = object()


# ---- loaded files and definitions ----------------------------------------------------------------------------------


@dataclass(eq=False)
class _File:
    path: Path
    lines: LineMap
    main: _Definition | None = None
    inline: dict[str, _Definition] = field(default_factory=dict)


@dataclass(eq=False)
class _Definition:
    """A tree file's ``tree:`` or one of its named ``subtrees:``; its body is shaped once, for every parse."""

    name: str
    file: _File
    loc: Loc
    params: dict[str, ParamDecl]
    body: Any
    description: str
    id: str = ""
    shaped: Any = _UNSHAPED  # Shaped | None once shaped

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
    pending: list[tuple[Any, _Definition, Loc]] = field(default_factory=list)
    values_at: dict[Loc, Any] = field(default_factory=dict)  # the substitution pass's result

    @property
    def lines(self) -> LineMap:
        return self.definition.file.lines

    @property
    def template(self) -> bool:
        return self.values is None


# ---- the loader: files, parameters, and the passes of each parse ---------------------------------------------------


class _Loader(Problems, Binder, Expander):
    def __init__(self) -> None:
        super().__init__()
        self.files: dict[Path, _File | None] = {}
        self.ids: set[str] = set()

    def shaped(self, lines: LineMap, model: type[nodes.Shape], data: Any, loc: Loc) -> Any:
        found: nodes.Problems = []
        shape = nodes.validate(model, data, found, loc)
        for at, message in found:
            self.err(lines, at, message)
        return shape

    def file(self, path: Path) -> _File | None:
        path = path.resolve()
        if path in self.files:
            return self.files[path]
        self.files[path] = None
        try:
            data, lines = load_yaml(path)
        except ConfigError as exc:
            self.add(exc)
            return None
        data = {} if data is None else data
        if not isinstance(data, dict):
            keys = nodes.FileShape.keys()
            self.err(lines, (), f"expected a mapping with 'tree:' (and optional {keys}); found {describe(data)}")
            return None
        tf = _File(path, lines)
        tf.main = self.definition(tf, path.stem, (), self.shaped(lines, nodes.FileShape, data, ()), data)
        for name, body in ((data.get("subtrees") if isinstance(data.get("subtrees"), dict) else None) or {}).items():
            loc = ("subtrees", name)
            if not (isinstance(name, str) and nodes.NAME_RE.fullmatch(name)):
                self.err(lines, loc, f"expected a subtree name of letters, digits, '_' and '-'; found {name!r}")
            elif not isinstance(body, dict):
                self.err(
                    lines,
                    loc,
                    f"expected a mapping with 'tree:' (and optional params:, description:); found {describe(body)}",
                )
            else:
                shape = self.shaped(lines, nodes.SubtreeShape, body, loc)
                tf.inline[name] = self.definition(tf, name, loc, shape, body)
        self.files[path] = tf
        return tf

    def definition(self, tf: _File, name: str, loc: Loc, shape: Any, data: dict) -> _Definition:
        """A definition from its shape (None when malformed: what can be read of it is still used)."""
        params = data.get("params") if shape is None else shape.params
        params = self.param_decls(params if isinstance(params, dict) else None, (*loc, "params"), tf.lines)
        description = shape.description if shape is not None else None
        return _Definition(name, tf, loc, params, data.get("tree"), (description or "").strip())

    def param_decls(self, raw: dict | None, loc: Loc, lines: LineMap) -> dict[str, ParamDecl]:
        decls = {}
        for name, d in (raw or {}).items():
            ploc = (*loc, name)
            if not (isinstance(name, str) and PARAM_RE.fullmatch("${" + name + "}")):
                self.err(lines, ploc, f"expected a parameter name of letters, digits and '_'; found {name!r}")
                continue
            shape = self.shaped(lines, nodes.ParamShape, d, ploc)
            if shape is None:
                continue
            required = "default" not in shape.model_fields_set if shape.required is None else shape.required
            decl = ParamDecl(name, shape.type, required, shape.default, str(shape.doc or ""))
            default_loc = (*ploc, "default")
            if decl.default is not None and self.param_value(decl, decl.default, default_loc, lines, None) is BAD:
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
                    return BAD
            self.err(
                lines, loc, f"parameter '{decl.name}' is a blackboard key, written '{{name}}'; found {describe(value)}"
            )
            return BAD
        if not finite(value):
            self.err(lines, loc, f"parameter '{decl.name}': expected finite numbers; found {describe(value)}")
            return BAD
        if decl.type == "any":
            return value
        try:
            return Port(PARAM_TYPES[decl.type]).coerce(value)
        except TypeError as exc:
            self.err(lines, loc, f"parameter '{decl.name}': {exc}")
            return BAD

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
        """The passes of one parse: shape (once per definition), substitute, bind, name, expand."""
        defn = s.definition
        self.id_of(defn)
        if defn.body is None:
            return None  # reported by the file's shape
        if defn.shaped is _UNSHAPED:
            found: nodes.Problems = []
            defn.shaped = nodes.shape_tree(defn.body, (*defn.loc, "tree"), found)
            for at, message in found:
                self.err(s.lines, at, message)
        if defn.shaped is None:
            return None
        s.values_at = substitute(defn.shaped, defn.params, s.values, lambda at, m: self.err(s.lines, at, m))
        root = self.node(defn.shaped, s)
        if root is None:
            return None
        self.assign_names(root, s)
        if not s.template:
            self.expand(s)
        return root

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
            if value is not BAD:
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
