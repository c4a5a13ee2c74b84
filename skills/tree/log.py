"""A tick log: one JSON line per tick of a py_trees tree, and ``replay`` to read it back as a timeline.

Each line holds the tick number, the wall time, the root status, the state (status, feedback) of every node visited
by the tick plus any node whose state changed without a visit (halted), and the blackboard entries that changed
since the previous tick (values made JSON-safe: numbers rounded, small arrays as lists, other objects as their type
and identity). ``qdgrasp replay LOG`` prints the timeline.
"""

from __future__ import annotations

import enum
import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import py_trees

from qdgrasp.errors import ConfigError
from qdgrasp.skills.tree.leaf import Leaf

MAX_ITEMS = 64  # longer arrays / lists are summarised, not logged in full
MAX_TEXT = 200


def json_safe(value: Any, digits: int = 4) -> Any:
    """A JSON-serialisable stand-in for ``value``, stable enough to compare between ticks."""
    if value is None or isinstance(value, bool | str):
        return value if not isinstance(value, str) or len(value) <= MAX_TEXT else value[: MAX_TEXT - 3] + "..."
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return round(value, digits) if math.isfinite(value) else str(value)
    if isinstance(value, np.generic):
        return json_safe(value.item(), digits)
    if isinstance(value, np.ndarray):
        if value.size > MAX_ITEMS or value.dtype == object:
            return f"ndarray(shape={value.shape}, dtype={value.dtype})"
        return json_safe(value.tolist(), digits)
    if isinstance(value, enum.Enum):
        return json_safe(value.value, digits)
    if isinstance(value, dict):
        return {str(k): json_safe(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        items = list(value)
        out = [json_safe(v, digits) for v in items[:MAX_ITEMS]]
        return [*out, f"... {len(items) - MAX_ITEMS} more"] if len(items) > MAX_ITEMS else out
    # anything else (frames, repertoires, plans): its type and identity. A full repr of such objects can be megabytes
    # and would hold the GIL against the behaviours' worker threads on every tick.
    return f"<{type(value).__name__} {id(value):#x}>"


def node_kind(node: py_trees.behaviour.Behaviour) -> str:
    """The behaviour name of a leaf, the lower-case class name of anything else (sequence, retry, subtree...)."""
    return node.kind() if isinstance(node, Leaf) else type(node).__name__.lower()


def _preorder(node: py_trees.behaviour.Behaviour) -> Iterator[py_trees.behaviour.Behaviour]:
    yield node
    for child in node.children:
        yield from _preorder(child)


class TickLogger(py_trees.visitors.VisitorBase):
    """Write one JSON line per tick of a BehaviourTree to ``path``.

    ``TickLogger(path).attach(tree)`` registers it as a visitor (to see which nodes a tick visits) and as a
    post-tick handler (to write the line). Lines are flushed as written, so a crash keeps the log; ``close()``
    (or a ``with`` block) ends it.
    """

    def __init__(self, path: str | os.PathLike, digits: int = 4):
        super().__init__(full=False)
        self.path = Path(path)
        self.digits = digits
        self._file: TextIO = self.path.open("w")
        self._visited: dict[Any, py_trees.behaviour.Behaviour] = {}
        self._state: dict[Any, tuple[str, str]] = {}
        self._blackboard: dict[str, Any] = {}
        self.ticks = 0

    def attach(self, tree: py_trees.trees.BehaviourTree) -> TickLogger:
        tree.add_visitor(self)
        tree.add_post_tick_handler(self.record)
        return self

    # visitor protocol: called by BehaviourTree.tick
    def initialise(self) -> None:
        self._visited = {}

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self._visited[behaviour.id] = behaviour

    def record(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Write the line for the tick that just ended (the post-tick handler)."""
        self.ticks += 1
        nodes = []
        for node in _preorder(tree.root):
            state = (node.status.value, node.feedback_message)
            visited = node.id in self._visited
            if visited or self._state.get(node.id, ("INVALID", "")) != state:
                entry = {"name": node.name, "kind": node_kind(node), "status": state[0], "feedback": state[1]}
                nodes.append(entry if visited else {**entry, "visited": False})
            self._state[node.id] = state
        snapshot = {key: json_safe(value, self.digits) for key, value in py_trees.blackboard.Blackboard.storage.items()}
        changed = {k: v for k, v in snapshot.items() if k not in self._blackboard or self._blackboard[k] != v}
        removed = sorted(set(self._blackboard) - set(snapshot))
        self._blackboard = snapshot
        line = {
            "tick": self.ticks,
            "time": round(time.time(), 6),
            "root": tree.root.status.value,
            "nodes": nodes,
            "blackboard": changed,
        }
        if removed:
            line["removed"] = removed
        self._file.write(json.dumps(line) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TickLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_log(path: str | os.PathLike) -> list[dict]:
    """The tick records of a log; a line that is not one is a ConfigError naming the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read the tick log ({exc.strerror})", file=str(path)) from exc
    records = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or "tick" not in record or "nodes" not in record:
                raise ValueError("expected an object with 'tick' and 'nodes'")
        except ValueError as exc:
            raise ConfigError(f"not a tick record: {exc}", file=str(path), line=number) from None
        records.append(record)
    return records


def replay(log_path: str | os.PathLike) -> str:
    """A readable timeline: per tick, the nodes whose status or feedback changed, and the blackboard changes."""
    records = read_log(log_path)
    if not records:
        return f"{log_path}: no ticks"
    start = records[0].get("time", 0.0)
    seen: dict[str, tuple[str, str]] = {}
    out: list[str] = []
    quiet: list[int] = []

    def flush_quiet() -> None:
        if quiet:
            span = f"tick {quiet[0]}" if len(quiet) == 1 else f"ticks {quiet[0]}-{quiet[-1]}"
            out.append(f"  ... {span}: no change")
            quiet.clear()

    width = max((len(n["name"]) for r in records for n in r["nodes"]), default=4)
    kind_width = max((len(n["kind"]) for r in records for n in r["nodes"]), default=4)
    for record in records:
        lines = []
        for node in record["nodes"]:
            state = (node["status"], node.get("feedback", ""))
            if seen.get(node["name"]) == state:
                continue
            seen[node["name"]] = state
            feedback = f"  {state[1]}" if state[1] else ""
            halted = "  (not ticked)" if node.get("visited") is False else ""
            lines.append(
                f"    {node['name']:<{width}}  {node['kind']:<{kind_width}}  {state[0]:<8}{feedback}{halted}".rstrip()
            )
        for key, value in record.get("blackboard", {}).items():
            lines.append(f"    {key} = {summarise(value)}")
        for key in record.get("removed", []):
            lines.append(f"    {key} removed")
        if not lines:
            quiet.append(record["tick"])
            continue
        flush_quiet()
        elapsed = record.get("time", start) - start
        out.append(f"tick {record['tick']}  +{elapsed:.3f} s  root {record.get('root', '?')}")
        out.extend(lines)
    flush_quiet()
    return "\n".join(out)


REPLAY_WIDTH = 160  # characters of a blackboard value on a replay line; the log keeps it whole


def summarise(value: Any, width: int = REPLAY_WIDTH) -> str:
    """A value as JSON, cut to ``width`` characters with what was left out: a candidate list or a repertoire
    summary must not make a timeline line of 17,000 characters."""
    text = json.dumps(value)
    if len(text) <= width:
        return text
    size = f"{len(value)} items, " if isinstance(value, list | dict) else ""
    return f"{text[: width - 30]}... ({size}{len(text):,} characters)"
