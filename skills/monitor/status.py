"""py_trees statuses as BehaviorTree.CPP sees them, per ``_uid`` of the monitor XML (``render.monitor_xml``).

BT.CPP's ``NodeStatus``: IDLE 0, RUNNING 1, SUCCESS 2, FAILURE 3; py_trees' INVALID is BT.CPP's IDLE. Groot2's
status reply sends an idle node as ``10 + its last active status`` (so it can draw "was SUCCESS" faded), and 0 for a
node that never ran. A guard is drawn as a ``ReactiveSequence`` and a ``CheckBlackboard`` condition; the condition
has no py_trees node: it SUCCEEDED when the tick went on to the guard's child, FAILED when the guard was ticked but
its child was not, and is IDLE once the guard is.
"""

from __future__ import annotations

import struct
from collections.abc import Container, Sequence

import py_trees
from py_trees.common import Status

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.tree.render import Uid, monitor_xml
from qdgrasp.skills.tree.spec import TreeSpec

IDLE, RUNNING, SUCCESS, FAILURE = 0, 1, 2, 3
CODES = {"INVALID": IDLE, "RUNNING": RUNNING, "SUCCESS": SUCCESS, "FAILURE": FAILURE}


class StatusTracker:
    """The BT.CPP status of every uid, advanced one tick at a time by ``step``."""

    def __init__(self, uids: Sequence[Uid]):
        if [u.uid for u in uids] != list(range(1, len(uids) + 1)):
            raise ValueError("uids must be 1..n in order")
        self.uids = list(uids)
        self.names = [u.name for u in uids]
        # a guard's condition: (index of the guard, name of the guard, name of its child: the next uid, depth first)
        self.conditions = {
            u.uid - 1: (self.names.index(u.name), u.name, self.names[u.uid]) for u in uids if u.part == "condition"
        }
        self.status = [IDLE] * len(uids)
        self.last_active = [IDLE] * len(uids)
        self._format = struct.Struct("<" + "HB" * len(uids))

    def step(self, codes: Sequence[int | None], visited: Container[str]) -> list[tuple[int, int]]:
        """Apply one tick: ``codes`` per uid (py_trees status as a BT.CPP code; None for a guard's condition),
        ``visited`` the names of the nodes the tick visited. Returns the transitions, ``(uid, new status)``."""
        changes = []
        for i, code in enumerate(codes):
            if code is None:
                guard, name, child = self.conditions[i]
                if name in visited:
                    code = SUCCESS if child in visited else FAILURE
                else:
                    code = IDLE if codes[guard] == IDLE else self.status[i]
            if code != self.status[i]:
                self.status[i] = code
                if code != IDLE:
                    self.last_active[i] = code
                changes.append((i + 1, code))
        return changes

    def groot2_buffer(self) -> bytes:
        """The reply to Groot2's status request: per node uint16 uid, uint8 status (little-endian)."""
        values = []
        for i, code in enumerate(self.status):
            values += (i + 1, code if code != IDLE or not self.last_active[i] else 10 + self.last_active[i])
        return self._format.pack(*values)


_CODE = {Status(name): code for name, code in CODES.items()}


class _Visited(py_trees.visitors.VisitorBase):
    """The names of the nodes a tick visits (a guard whose condition fails does not visit its child)."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.names: set[str] = set()

    def initialise(self) -> None:
        self.names = set()

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self.names.add(behaviour.name)


class TreeStatuses:
    """A StatusTracker fed by a live py_trees tree built from ``spec``: ``attach()`` adds the visitor it needs,
    ``step()`` (after each tick) returns the transitions, ``detach()`` takes the final (halted) states."""

    def __init__(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec):
        self.xml, self.uids = monitor_xml(spec)
        by_name = {node.name: node for node in tree.root.iterate()}
        missing = sorted({u.name for u in self.uids if not u.part} - set(by_name))
        extra = sorted(set(by_name) - {u.name for u in self.uids})
        if missing or extra:
            raise QDGraspError(f"{spec.file}: the tree does not match its spec (missing {missing}, extra {extra})")
        self.tree = tree
        self.nodes = [None if u.part else by_name[u.name] for u in self.uids]
        self.tracker = StatusTracker(self.uids)
        self.visitor = _Visited()

    def attach(self) -> None:
        self.tree.add_visitor(self.visitor)

    def step(self) -> list[tuple[int, int]]:
        return self.tracker.step([None if n is None else _CODE[n.status] for n in self.nodes], self.visitor.names)

    def detach(self) -> list[tuple[int, int]]:
        self.visitor.initialise()  # nothing visited: only the states a halt left
        changes = self.step()
        if self.visitor in self.tree.visitors:
            self.tree.visitors.remove(self.visitor)
        return changes
