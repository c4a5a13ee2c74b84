"""py_trees decorators that also record *why* they fail, so a failure's reason survives to the executive.

Thin subclasses of py_trees' own: ``Retry`` (optionally only for given failure codes), ``Timeout`` (records code
"timeout"), ``Guard`` (an ``EternalGuard`` over a blackboard condition; records code "guard"), and ``Subtree`` (a
pass-through that marks where a subtree instance starts, for displays and tick logs).
"""

from __future__ import annotations

from collections.abc import Iterable

import py_trees
from py_trees.common import Access, Status

from qdgrasp.skills.tree.leaf import FAILURE_KEY, FAILURES_KEY, record_failure
from qdgrasp.skills.tree.spec import Condition


def _failure_client(node: py_trees.behaviour.Behaviour) -> py_trees.blackboard.Client:
    client = node.attach_blackboard_client(name=node.name)
    client.register_key(FAILURE_KEY, Access.WRITE)
    client.register_key(FAILURES_KEY, Access.WRITE)
    return client


class Retry(py_trees.decorators.Retry):
    """Up to ``attempts`` tries of the child. With ``codes``, only failures whose reason (the last one the attempt
    recorded in ``/failures``) has one of those codes are retried; any other failure gives up at once, keeping its
    reason.
    """

    def __init__(
        self, name: str, child: py_trees.behaviour.Behaviour, attempts: int, codes: Iterable[str] | None = None
    ):
        super().__init__(name=name, child=child, num_failures=attempts)
        self.codes = frozenset(codes) if codes is not None else None
        self.blackboard = _failure_client(self)
        self._seen = 0

    def _failures(self) -> list[dict]:
        return self.blackboard.get(FAILURES_KEY) if self.blackboard.exists(FAILURES_KEY) else []

    def initialise(self) -> None:
        super().initialise()
        self._seen = len(self._failures())

    def update(self) -> Status:
        status = super().update()
        if self.decorated.status != Status.FAILURE or status != Status.RUNNING:
            return status
        failures = self._failures()
        if self.codes is not None:
            new = failures[self._seen :]
            code = new[-1]["code"] if new else None
            if code not in self.codes:
                self.feedback_message = f"gave up: '{code}' is not retried (retries {', '.join(sorted(self.codes))})"
                return Status.FAILURE
        self._seen = len(failures)
        return status


class Timeout(py_trees.decorators.Timeout):
    """py_trees' Timeout; when it fires it halts the child and records the reason code "timeout"."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, seconds: float):
        super().__init__(name=name, child=child, duration=seconds)
        self.blackboard = _failure_client(self)

    def update(self) -> Status:
        status = super().update()
        if status == Status.RUNNING:  # py_trees' own message counts down every tick: too chatty for a tick log
            self.feedback_message = f"running; times out after {self.duration:g} s"
        # py_trees halts (INVALID) the child only when the timeout fires; a child that failed by itself is FAILURE
        if status == Status.FAILURE and self.decorated.status == Status.INVALID:
            message = f"'{self.decorated.name}' still running after {self.duration:g} s"
            self.feedback_message = f"timeout: {message}"
            record_failure(self.blackboard, self.name, "timeout", message)
        return status


class Guard(py_trees.decorators.EternalGuard):
    """Runs the child only while a blackboard condition holds, checked before *every* tick (py_trees' eternal guard
    semantics): false before the child starts -> FAILURE without ticking it; false while it runs -> the child is
    halted (its ``cancel()`` runs) and the guard fails. The reason code is "guard".
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, condition: Condition):
        self.test = condition
        super().__init__(name=name, child=child, condition=self._check, blackboard_keys=[condition.key.path])
        self.blackboard.register_key(FAILURE_KEY, Access.WRITE)
        self.blackboard.register_key(FAILURES_KEY, Access.WRITE)

    def _check(self) -> bool:
        key = self.test.key.path
        present = self.blackboard.exists(key)
        if self.test.holds(present, self.blackboard.get(key) if present else None):
            return True
        message = f"condition {self.test} does not hold"
        self.feedback_message = f"guard: {message}"
        record_failure(self.blackboard, self.name, "guard", message)
        return False


class Subtree(py_trees.decorators.PassThrough):
    """Where a subtree instance starts: ticks its body and reports its status unchanged."""
