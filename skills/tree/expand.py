"""Expansion: each use of a subtree becomes an instance, parsed with its parameters in its own namespace.

An instance's relative keys live in ``/<instance name>/``, its node names are qualified with the instance name, and
it expands the subtrees it uses in turn; cycles, depth and the size of the expanded tree are bounded, so a few lines
of YAML cannot make the loader build millions of nodes.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from qdgrasp.skills.tree.spec import Action, Node, Parallel, Subtree
from qdgrasp.yamlio import Loc

if TYPE_CHECKING:
    from qdgrasp.skills.tree.parse import _Scope

MAX_NODES = 10_000  # nodes of a tree once every subtree use is expanded (trees/grasp.yaml: about 50)
MAX_SUBTREE_DEPTH = 32  # subtrees used inside subtrees, levels deep


def instance_namespace(name: str) -> str:
    """The blackboard namespace of the subtree instance ``name`` (``pick/look`` -> ``/pick/look``)."""
    return "/" + "/".join(re.sub(r"[^A-Za-z0-9_]", "_", part) for part in name.split("/"))


class Expander:
    """The expansion pass of the loader (a mixin: ``err``, ``raise_if_any`` and ``instance`` come from the loader)."""

    expanded = 0  # instance nodes made so far, against MAX_NODES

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

    def fatal(self, s: _Scope, loc: Loc, message: str) -> None:
        """A problem that stops loading at once (further expansion would only repeat it, at great cost)."""
        self.err(s.lines, loc, message)
        self.raise_if_any()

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
        """Parse the body of every subtree this scope uses, as an instance under the use's name."""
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
