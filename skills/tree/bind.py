"""Binding: shaped nodes with their substituted values -> the ``spec`` nodes of one definition's parse.

What the shapes cannot say is checked here: behaviours and their ports (the registry), keys (resolved in the
instance's namespace), numbers in range, registered failure codes, names unique within a definition, a parallel's
selected children. Subtree uses are collected on the scope for the expansion pass.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.skills.tree import codes as failure_codes
from qdgrasp.skills.tree import nodes, registry
from qdgrasp.skills.tree.nodes import Shaped
from qdgrasp.skills.tree.ports import Key, describe, is_key_text, parse_key
from qdgrasp.skills.tree.spec import (
    Action,
    Condition,
    Guard,
    Inverter,
    Node,
    Parallel,
    Param,
    Retry,
    Selector,
    Sequence,
    Subtree,
    Timeout,
    Where,
)
from qdgrasp.skills.tree.substitute import BAD
from qdgrasp.yamlio import Loc, dotted

if TYPE_CHECKING:
    from qdgrasp.skills.tree.parse import _Scope

MAX_SECONDS = 7 * 24 * 3600.0  # a timeout longer than a week is a typo, not a plan
MAX_ATTEMPTS = 1000  # retry attempts


class Binder:
    """The binding pass of the loader (a mixin: ``err``, ``count`` and ``resolve`` come from the loader)."""

    def node(self, n: Shaped, s: _Scope) -> Node | None:
        self.count(s, n.loc)
        if n.shape is None:  # malformed (reported): its children are checked all the same
            for child in n.children:
                self.node(child, s)
            return None
        name_at = (*n.loc, n.kind, "name") if n.kind in nodes.SETTINGS else (*n.loc, "name")
        name = self.explicit_name(n.shape.name, name_at, s)
        common = {"name": name or "", "explicit_name": name is not None, "where": self.where(s, n.loc, n.kind)}
        children = [c for c in (self.node(child, s) for child in n.children) if c is not None]
        return getattr(self, f"bind_{n.kind}")(n, s, common, children)

    def where(self, s: _Scope, loc: Loc, kind: str) -> Where:
        """The node's path, on the line of its kind key (``- behaviour: Wait``, ``sequence:``)."""
        return Where(s.lines.file, s.lines.line((*loc, kind)), dotted(loc))

    def explicit_name(self, raw: str | None, loc: Loc, s: _Scope) -> str | None:
        if raw is None:
            return None
        if not raw.strip() or "/" in raw:
            self.err(s.lines, loc, f"expected {nodes.NAME}; found {describe(raw)}")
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

    def binding(self, loc: Loc, s: _Scope) -> Any:
        """The substituted value at ``loc``; ``"{key}"`` text becomes a Key in the instance's namespace."""
        value = s.values_at.get(loc)
        if value is BAD or isinstance(value, Key | Param):
            return value
        if is_key_text(value):
            if s.template and "${" in value:
                return Key(value[1:-1])  # a key built from parameters: shown as written
            try:
                return parse_key(value, None if s.template else s.namespace)
            except ValueError as exc:
                self.err(s.lines, loc, str(exc))
                return BAD
        return value

    def number(self, loc: Loc, s: _Scope, integer: bool, what: str, most: float) -> Any:
        """A positive number at most ``most`` (finite: ``.inf`` would switch a timeout off)."""
        value = s.values_at[loc]
        if value is BAD or isinstance(value, Param):
            return value
        ok = isinstance(value, int | float) and not isinstance(value, bool) and value > 0
        if not ok or (integer and not isinstance(value, int)):
            self.err(s.lines, loc, f"expected {what}; found {describe(value)}")
            return BAD
        if not value <= most:  # also nan
            self.err(s.lines, loc, f"expected {what}, at most {most:g}; found {value}")
            return BAD
        return value

    # control nodes

    def bind_sequence(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        return Sequence(**common, memory=n.shape.memory, children=children)

    def bind_selector(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        return Selector(**common, memory=n.shape.memory, children=children)

    def bind_parallel(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        st, sloc = n.shape, (*n.loc, "parallel")
        selected = st.selected
        if st.policy == "success_on_selected":
            named = [c.name for c in children if c.explicit_name]
            if not selected:
                self.err(
                    s.lines,
                    (*sloc, "selected") if selected is not None else sloc,
                    "success_on_selected needs 'selected': a non-empty list of child names; "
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
        if st.synchronise is not None and st.policy == "success_on_one":
            self.err(
                s.lines, (*sloc, "synchronise"), "success_on_one has no 'synchronise' (it ends at the first success)"
            )
        sync = st.policy != "success_on_one" if st.synchronise is None else st.synchronise
        return Parallel(**common, policy=st.policy, synchronise=sync, selected=list(selected or []), children=children)

    def bind_retry(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        sloc = (*n.loc, "retry")
        attempts = self.number((*sloc, "attempts"), s, True, "the number of attempts, an integer >= 1", MAX_ATTEMPTS)
        codes = s.values_at[(*sloc, "codes")]
        if isinstance(codes, str):
            codes = [codes]
        valid = isinstance(codes, list) and codes and all(isinstance(c, str | Param) for c in codes)
        if codes is not None and codes is not BAD and not isinstance(codes, Param) and not valid:
            self.err(s.lines, (*sloc, "codes"), f"expected a list of failure codes to retry; found {describe(codes)}")
            codes = None
        elif valid:
            for i, code in enumerate(codes):
                if isinstance(code, str) and not failure_codes.is_registered(code):
                    self.err(s.lines, (*sloc, "codes", i), failure_codes.unknown(code))
        attempts = 1 if attempts is BAD else attempts
        return Retry(**common, attempts=attempts, codes=None if codes is BAD else codes, children=children)

    def bind_timeout(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        seconds = self.number((*n.loc, "timeout", "seconds"), s, False, "a duration in seconds, > 0", MAX_SECONDS)
        if isinstance(seconds, int):
            seconds = float(seconds)
        return Timeout(**common, seconds=1.0 if seconds is BAD else seconds, children=children)

    def bind_inverter(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node:
        return Inverter(**common, children=children)

    def bind_guard(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node | None:
        loc, raw = (*n.loc, "guard", "condition"), n.shape.condition
        key = self.binding((*loc, "key"), s)
        if key is BAD:
            return None
        if not isinstance(key, Key | Param):
            at = (*loc, "key") if "key" in raw.model_fields_set else loc
            self.err(s.lines, at, f"expected the blackboard key to test, written '{{name}}'; found {describe(key)}")
            return None
        op = raw.ops()[0]
        value = s.values_at[(*loc, op)]
        if value is BAD:
            return None
        if op == "exists" and not isinstance(value, bool | Param):
            self.err(s.lines, (*loc, "exists"), f"expected true or false; found {describe(value)}")
            return None
        condition = Condition(key if isinstance(key, Key) else Key(key.name), op, value)
        return Guard(**common, condition=condition, children=children)

    # leaves

    def bind_behaviour(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node | None:
        loc, bname = n.loc, n.shape.behaviour
        at = (*loc, "behaviour")
        try:
            cls = registry.get(bname)
        except (ConfigError, NotFoundError) as exc:
            self.err(s.lines, at, str(exc))
            return None
        bound: dict[str, dict[str, Any]] = {"inputs": {}, "outputs": {}}
        for section, ports, other in (("inputs", cls.inputs, cls.outputs), ("outputs", cls.outputs, cls.inputs)):
            for port in getattr(n.shape, section) or {}:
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
                binding = self.binding(ploc, s)
                if binding is BAD:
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
                    if not finite(binding):
                        self.err(s.lines, ploc, f"input '{port}' of {bname}: expected finite numbers; found {binding}")
                        continue
                bound[section][port] = binding
        for section, ports in (("inputs", cls.inputs), ("outputs", cls.outputs)):
            for port, spec in ports.items():
                if spec.required and port not in (getattr(n.shape, section) or {}):
                    doc = f" ({spec.doc})" if spec.doc else ""
                    self.err(s.lines, loc, f"missing required {section[:-1]} '{port}' of {bname}{doc}", at)
        if not s.template:
            for message in cls.check({**bound["inputs"], **bound["outputs"]}):
                self.err(s.lines, loc, f"{bname}: {message}", at)
        required = frozenset(p for p, spec in cls.inputs.items() if spec.required)
        return Action(
            **common, behaviour=bname, inputs=bound["inputs"], outputs=bound["outputs"], required_inputs=required
        )

    def bind_subtree(self, n: Shaped, s: _Scope, common: dict, children: list[Node]) -> Node | None:
        loc, ref = n.loc, n.shape.subtree
        at = (*loc, "subtree")
        defn = self.resolve(ref, s, at)
        if defn is None:
            return None
        raw = n.shape.params or {}
        values = {}
        for pname in raw:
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
            value = s.values_at[ploc]
            if value is not BAD:
                value = self.param_value(decl, value, ploc, s.lines, None if s.template else s.namespace)
            if value is not BAD:
                values[pname] = value
        missing = [p for p, d in defn.params.items() if d.required and p not in raw]
        if missing:
            self.err(s.lines, loc, f"missing required parameter(s) {', '.join(missing)} of subtree '{ref}'", at)
        node = Subtree(**common, ref=ref, tree_id=self.id_of(defn), params=values)
        if not missing and len(values) == len(raw):  # else the use is reported; its body is not expanded
            s.pending.append((node, defn, loc))
        return node


def finite(value: Any) -> bool:
    """No inf or nan anywhere in a literal (numbers, lists, tuples, arrays, mappings)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(finite(v) for v in value)
    if isinstance(value, dict):
        return all(finite(v) for v in value.values())
    if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
        return bool(np.all(np.isfinite(value)))
    return True
