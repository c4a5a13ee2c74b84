"""From a validated TreeSpec to py_trees behaviours, using py_trees' own composites and decorators."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import Any

import py_trees
from py_trees.common import ParallelPolicy

from qdgrasp.skills.tree import decorators, registry, spec
from qdgrasp.skills.tree.parse import load_tree


def build(tree: spec.TreeSpec, context: Any = None) -> py_trees.behaviour.Behaviour:
    """The root behaviour of ``tree``; every leaf gets ``context`` (platform, driver, world, ...)."""
    return _build(tree.root, context)


def _build(node: spec.Node, context: Any) -> py_trees.behaviour.Behaviour:
    children = [_build(child, context) for child in node.children]
    match node:
        case spec.Sequence():
            return py_trees.composites.Sequence(node.name, memory=node.memory, children=children)
        case spec.Selector():
            return py_trees.composites.Selector(node.name, memory=node.memory, children=children)
        case spec.Parallel():
            return py_trees.composites.Parallel(node.name, policy=_policy(node, children), children=children)
        case spec.Retry():
            return decorators.Retry(node.name, children[0], node.attempts, node.codes)
        case spec.Timeout():
            return decorators.Timeout(node.name, children[0], node.seconds)
        case spec.Inverter():
            return py_trees.decorators.Inverter(node.name, children[0])
        case spec.Guard():
            return decorators.Guard(node.name, children[0], node.condition)
        case spec.Subtree():
            return decorators.Subtree(node.name, children[0])
        case spec.Action():
            cls = registry.get(node.behaviour)
            return cls(node.name, {**node.inputs, **node.outputs}, context)
    raise TypeError(f"cannot build a {type(node).__name__}")


def _policy(node: spec.Parallel, children: list[py_trees.behaviour.Behaviour]) -> ParallelPolicy.Base:
    if node.policy == "success_on_one":
        return ParallelPolicy.SuccessOnOne()
    if node.policy == "success_on_selected":
        chosen = [child for child in children if child.name in node.selected]
        return ParallelPolicy.SuccessOnSelected(chosen, synchronise=node.synchronise)
    return ParallelPolicy.SuccessOnAll(synchronise=node.synchronise)


def compile_tree(
    path_or_name: str | os.PathLike,
    params: Mapping[str, Any] | None = None,
    context: Any = None,
    *,
    blackboard: Iterable[str] = (),
) -> py_trees.behaviour.Behaviour:
    """``build(load_tree(path_or_name, params), context)``: validate everything, then construct."""
    return build(load_tree(path_or_name, params, blackboard=blackboard), context)
