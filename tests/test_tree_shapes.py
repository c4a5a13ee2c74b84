# ruff: noqa: E501 (a table of whole files and messages, one line each)
"""Tree files of the wrong shape: each problem is named in words, with its file, line and field.

One case per kind of mistake the node shapes (skills/tree/nodes.py) and the binding pass catch; the first problem
of each file is compared whole (its words are the interface people read).
"""

from __future__ import annotations

import pytest

from qdgrasp.skills.tree import TreeValidationError, load_tree

CASES = {
    "top_not_map": (
        "- 1\n",
        1,
        None,
        "expected a mapping with 'tree:' (and optional description, params, subtrees, tree); found list [1]",
    ),
    "subtree_unknown_key": (
        "subtrees:\n  s: {tree: {behaviour: Log, inputs: {message: hi}}, foo: 1}\ntree: {subtree: s}\n",
        2,
        "subtrees.s.foo",
        "unknown key 'foo' of a subtree; expected: description, params, tree",
    ),
    "tree_none": ("tree:\n", 1, "tree", "expected the root node of the tree under 'tree:'; found no value"),
    "desc_not_text": (
        "description: 5\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        1,
        "description",
        "expected text; found int 5",
    ),
    "params_not_map": (
        "params: 5\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        1,
        "params",
        "expected a mapping of parameter names to {type: ..., default: ...}; found int 5",
    ),
    "param_not_map": (
        "params:\n  a: 5\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        2,
        "params.a",
        "expected {type: ..., required: ..., default: ..., doc: ...}; found int 5",
    ),
    "param_unknown_key": (
        "params:\n  a: {type: str, default: x, foo: 1}\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        2,
        "params.a.foo",
        "unknown key 'foo'; expected: type, required, default, doc",
    ),
    "param_bad_type": (
        "params:\n  a: {type: flot, default: 1}\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        2,
        "params.a.type",
        "expected a parameter type, one of str, int, float, bool, list, dict, any, key; found str 'flot'",
    ),
    "param_no_type": (
        "params:\n  a: {default: 1}\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        2,
        "params.a",
        "missing 'type': a parameter type, one of str, int, float, bool, list, dict, any, key",
    ),
    "param_required_and_default": (
        "params:\n  a:\n    type: str\n    required: true\n    default: x\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        5,
        "params.a.default",
        "a required parameter has no default (drop one of the two)",
    ),
    "param_required_not_bool": (
        "params:\n  a: {type: str, required: yes please}\ntree: {behaviour: Log, inputs: {message: hi}}\n",
        2,
        "params.a.required",
        "expected true or false; found str 'yes please'",
    ),
    "node_not_map": (
        "tree:\n  sequence:\n    memory: true\n    children: [5]\n",
        4,
        "tree.sequence.children[0]",
        "expected a node: a mapping with one of sequence, selector, parallel, retry, timeout, inverter, guard, behaviour, subtree; found int 5",
    ),
    "node_two_kinds": (
        "tree: {sequence: {memory: true, children: [{behaviour: Log}]}, selector: {}}\n",
        1,
        "tree",
        "a node has one kind; found sequence and selector (nest one inside the other)",
    ),
    "next_to": (
        "tree:\n  sequence: {memory: true, children: [{behaviour: Log, inputs: {message: hi}}]}\n  memory: true\n",
        3,
        "tree.memory",
        "unexpected key 'memory' next to 'sequence': the settings of a sequence go inside it (sequence: {memory: ...})",
    ),
    "settings_not_map": (
        "tree:\n  sequence: 5\n",
        2,
        "tree.sequence",
        "expected the sequence's settings (name, memory, children) as a mapping; found int 5",
    ),
    "unknown_setting": (
        "tree:\n  sequence: {memory: true, kids: 1, children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.sequence.kids",
        "unknown setting 'kids' of sequence; expected: name, memory, children",
    ),
    "leaf_unknown_key": (
        "tree:\n  behaviour: Log\n  inputs: {message: hi}\n  foo: 1\n",
        4,
        "tree.foo",
        "unknown key 'foo' of a behaviour node; expected: behaviour, name, inputs, outputs",
    ),
    "bad_name": (
        "tree:\n  behaviour: Log\n  name: a/b\n  inputs: {message: hi}\n",
        3,
        "tree.name",
        "expected a non-empty node name without '/'; found str 'a/b'",
    ),
    "name_not_str": (
        "tree:\n  behaviour: Log\n  name: 5\n  inputs: {message: hi}\n",
        3,
        "tree.name",
        "expected a non-empty node name without '/'; found int 5",
    ),
    "memory_not_bool": (
        "tree:\n  sequence: {memory: yes, children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.sequence.memory",
        "expected true or false; found str 'yes'",
    ),
    "children_not_list": (
        "tree:\n  sequence: {memory: true, children: 5}\n",
        2,
        "tree.sequence.children",
        "expected a non-empty list of nodes; found int 5",
    ),
    "child_list": (
        "tree:\n  inverter:\n    child: [{behaviour: Log, inputs: {message: hi}}]\n",
        3,
        "tree.inverter.child",
        "expected one node (wrap several in a sequence); found a list",
    ),
    "child_none": (
        "tree:\n  inverter:\n    child:\n",
        3,
        "tree.inverter.child",
        "missing 'child': the one node this decorates",
    ),
    "policy_missing": (
        "tree:\n  parallel: {children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.parallel",
        "missing 'policy': a parallel policy, one of success_on_all, success_on_one, success_on_selected",
    ),
    "selected_missing": (
        "tree:\n  parallel: {policy: success_on_selected, children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.parallel",
        "success_on_selected needs 'selected': a non-empty list of child names; found NoneType None",
    ),
    "selected_other_policy": (
        "tree:\n  parallel: {policy: success_on_all, selected: [a], children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.parallel.selected",
        "'selected' applies only to policy success_on_selected",
    ),
    "sync_not_bool": (
        "tree:\n  parallel: {policy: success_on_all, synchronise: 3, children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.parallel.synchronise",
        "expected true or false; found int 3",
    ),
    "sync_on_one": (
        "tree:\n  parallel: {policy: success_on_one, synchronise: true, children: [{behaviour: Log, inputs: {message: hi}}]}\n",
        2,
        "tree.parallel.synchronise",
        "success_on_one has no 'synchronise' (it ends at the first success)",
    ),
    "attempts_missing": (
        "tree:\n  retry: {child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.retry",
        "missing 'attempts': the number of attempts, an integer >= 1",
    ),
    "attempts_big": (
        "tree:\n  retry: {attempts: 5000, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.retry.attempts",
        "expected the number of attempts, an integer >= 1, at most 1000; found 5000",
    ),
    "attempts_float": (
        "tree:\n  retry: {attempts: 2.5, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.retry.attempts",
        "expected the number of attempts, an integer >= 1; found float 2.5",
    ),
    "codes_bad": (
        "tree:\n  retry: {attempts: 2, codes: 5, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.retry.codes",
        "expected a list of failure codes to retry; found int 5",
    ),
    "seconds_inf": (
        "tree:\n  timeout: {seconds: .inf, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.timeout.seconds",
        "expected a duration in seconds, > 0, at most 604800; found inf",
    ),
    "seconds_neg": (
        "tree:\n  timeout: {seconds: -1, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.timeout.seconds",
        "expected a duration in seconds, > 0; found int -1",
    ),
    "cond_missing": (
        "tree:\n  guard: {child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard",
        "missing 'condition': {key: '{name}', exists: true | equals: V | not_equals: V}",
    ),
    "cond_not_map": (
        "tree:\n  guard: {condition: 5, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard.condition",
        "expected 'condition': {key: '{name}', exists: true | equals: V | not_equals: V}; found int 5",
    ),
    "cond_unknown": (
        "tree:\n  guard: {condition: {key: '{a}', exists: true, foo: 1}, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard.condition.foo",
        "unknown key 'foo' of a condition; expected: key, exists, equals, not_equals",
    ),
    "cond_two_ops": (
        "tree:\n  guard: {condition: {key: '{a}', exists: true, equals: 1}, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard.condition",
        "a condition tests one thing: exactly one of exists, equals, not_equals; found exists, equals",
    ),
    "cond_no_key": (
        "tree:\n  guard: {condition: {exists: true}, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard.condition",
        "expected the blackboard key to test, written '{name}'; found NoneType None",
    ),
    "cond_exists_not_bool": (
        "tree:\n  guard: {condition: {key: '{a}', exists: 3}, child: {behaviour: Log, inputs: {message: hi}}}\n",
        2,
        "tree.guard.condition.exists",
        "expected true or false; found int 3",
    ),
    "behaviour_not_str": ("tree:\n  behaviour: 5\n", 2, "tree.behaviour", "expected a behaviour name; found int 5"),
    "inputs_not_map": (
        "tree:\n  behaviour: Log\n  inputs: 5\n",
        3,
        "tree.inputs",
        "expected a mapping of port names to bindings; found int 5",
    ),
    "input_inf": (
        "tree:\n  behaviour: Wait\n  inputs: {seconds: .inf}\n",
        3,
        "tree.inputs.seconds",
        "input 'seconds' of Wait: expected finite numbers; found inf",
    ),
    "subtree_not_str": (
        "tree:\n  subtree: 5\n",
        2,
        "tree.subtree",
        "expected the name of a subtree or tree file; found int 5",
    ),
    "subtree_params_not_map": (
        "subtrees:\n  s: {tree: {behaviour: Log, inputs: {message: hi}}}\ntree:\n  subtree: s\n  params: 5\n",
        5,
        "tree.params",
        "expected a mapping of parameter names to values; found int 5",
    ),
    "malformed_ref": (
        "tree:\n  behaviour: Log\n  inputs: {message: 'a ${b'}\n",
        3,
        "tree.inputs.message",
        "malformed parameter reference in 'a ${b': write ${name}",
    ),
    "empty_node": (
        "tree:\n  sequence:\n    memory: true\n    children: [{}]\n",
        4,
        "tree.sequence.children[0]",
        "unknown node kind an empty mapping; expected one of: sequence, selector, parallel, retry, timeout, inverter, guard, behaviour, subtree",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_tree_names_the_problem_file_line_and_field(tmp_path, case):
    text, line, field, message = CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    with pytest.raises(TreeValidationError) as info:
        load_tree(path)
    first = info.value.problems[0]
    assert (first.file, first.line, first.field, first.message) == (str(path), line, field, message)


def test_a_malformed_node_still_has_its_children_checked(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("tree:\n  sequence:\n    children:\n      - behaviour: Wait\n        inputs: {seconds: slow}\n")
    with pytest.raises(TreeValidationError) as info:
        load_tree(path)
    assert [(p.line, p.field) for p in info.value.problems] == [
        (2, "tree.sequence"),
        (5, "tree.sequence.children[0].inputs.seconds"),
    ]
