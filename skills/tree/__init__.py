"""Declarative behaviour trees: YAML files validated into a ``TreeSpec`` and compiled to py_trees.

See docs/trees.md. The pieces: ``Port``/``Leaf``/``register`` (writing behaviours), ``load_tree``/``build``/
``compile_tree`` (YAML -> py_trees), ``render`` (ascii, dot, BehaviorTree.CPP XML), ``TickLogger``/``replay``.
"""

from qdgrasp.skills.tree.compile import build, compile_tree
from qdgrasp.skills.tree.leaf import Failure, Leaf
from qdgrasp.skills.tree.log import TickLogger, replay
from qdgrasp.skills.tree.parse import TreeValidationError, load_tree
from qdgrasp.skills.tree.paths import builtin_tree_dir
from qdgrasp.skills.tree.ports import Key, Port
from qdgrasp.skills.tree.registry import get, names, register
from qdgrasp.skills.tree.spec import TreeSpec

__all__ = [
    "Failure",
    "Key",
    "Leaf",
    "Port",
    "TickLogger",
    "TreeSpec",
    "TreeValidationError",
    "build",
    "builtin_tree_dir",
    "compile_tree",
    "get",
    "load_tree",
    "names",
    "register",
    "replay",
]
