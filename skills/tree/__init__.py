"""Declarative behaviour trees: YAML files validated into a ``TreeSpec`` and compiled to py_trees.

See docs/trees.md. The pieces: ``Port``/``Leaf``/``register`` (writing behaviours), ``load_tree``/``build``/
``compile_tree`` (YAML -> py_trees), ``render`` (ascii, dot, BehaviorTree.CPP XML), ``TickLogger``/``replay``.
The names are imported on first use (PEP 562), so ``qdgrasp --help`` does not load py_trees and the parser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_MODULES = {
    "build": "compile",
    "compile_tree": "compile",
    "Failure": "leaf",
    "Leaf": "leaf",
    "TickLogger": "log",
    "replay": "log",
    "TreeValidationError": "parse",
    "load_tree": "parse",
    "builtin_tree_dir": "paths",
    "Key": "ports",
    "Port": "ports",
    "get": "registry",
    "names": "registry",
    "register": "registry",
    "TreeSpec": "spec",
}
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

if TYPE_CHECKING:
    from qdgrasp.skills.tree.compile import build, compile_tree
    from qdgrasp.skills.tree.leaf import Failure, Leaf
    from qdgrasp.skills.tree.log import TickLogger, replay
    from qdgrasp.skills.tree.parse import TreeValidationError, load_tree
    from qdgrasp.skills.tree.paths import builtin_tree_dir
    from qdgrasp.skills.tree.ports import Key, Port
    from qdgrasp.skills.tree.registry import get, names, register
    from qdgrasp.skills.tree.spec import TreeSpec


def __getattr__(name: str) -> Any:
    if name not in _MODULES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_MODULES[name]}"), name)
    globals()[name] = value
    return value
