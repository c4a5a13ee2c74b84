"""Generic behaviours every tree may use: Wait, SetBlackboard, CheckBlackboard, Fail, Log."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import Any, ClassVar

from py_trees.common import Status

from qdgrasp.skills.tree import codes
from qdgrasp.skills.tree.leaf import Leaf
from qdgrasp.skills.tree.ports import Key, Port
from qdgrasp.skills.tree.registry import register
from qdgrasp.skills.tree.spec import Condition

_log = logging.getLogger("qdgrasp.tree")


@register("Wait")
class Wait(Leaf):
    """Succeed after some seconds without blocking the tick (let the arm settle, pace a retry)."""

    inputs: ClassVar[dict[str, Port]] = {"seconds": Port(float, required=True, doc="how long to wait, s")}

    def initialise(self) -> None:
        seconds = self.read("seconds")
        self._until = time.monotonic() + seconds
        self.feedback_message = f"waiting {seconds:g} s"

    def update(self) -> Status:
        if time.monotonic() < self._until:
            return Status.RUNNING
        self.feedback_message = "waited"
        return Status.SUCCESS


@register("SetBlackboard")
class SetBlackboard(Leaf):
    """Write a value (a literal, or another key's value) to a key: seed defaults, reset flags."""

    inputs: ClassVar[dict[str, Port]] = {"value": Port(doc="the value to write (literal or '{key}')")}
    outputs: ClassVar[dict[str, Port]] = {"key": Port(required=True, doc="where to write it: '{key}'")}

    def update(self) -> Status:
        self.write("key", self.read("value"))
        return Status.SUCCESS


@register("CheckBlackboard")
class CheckBlackboard(Leaf):
    """SUCCESS when a blackboard entry passes one test (equals, not_equals, or exists: true/false), else FAILURE
    with reason "check_failed". The entry may be absent, so ``key`` is not a required input."""

    category = "Condition"
    inputs: ClassVar[dict[str, Port]] = {
        "key": Port(doc="the entry to test, bound as '{key}'"),
        "equals": Port(doc="SUCCESS if the entry equals this"),
        "not_equals": Port(doc="SUCCESS if the entry differs from this"),
        "exists": Port(bool, doc="SUCCESS if the entry's presence is this (the default test: exists: true)"),
    }

    @classmethod
    def check(cls, bindings: Mapping[str, Any]) -> list[str]:
        problems = []
        if not isinstance(bindings.get("key"), Key):
            problems.append("input 'key' must be bound to the blackboard entry to test, written '{name}'")
        tests = [op for op in ("equals", "not_equals", "exists") if op in bindings]
        if len(tests) > 1:
            problems.append(f"give one test (equals, not_equals or exists); found {', '.join(tests)}")
        return problems

    def condition(self) -> Condition:
        for op in ("equals", "not_equals", "exists"):
            if op in self.bindings:
                return Condition(self.bindings["key"], op, self.read(op))
        return Condition(self.bindings["key"], "exists", True)

    def update(self) -> Status:
        test = self.condition()
        present = self.has("key")
        if test.holds(present, self.read("key") if present else None):
            self.feedback_message = f"{test}"
            return Status.SUCCESS
        return self.fail("check_failed", f"{test} does not hold")


@register("Fail")
class Fail(Leaf):
    """Fail with a given reason: the explicit 'give up' branch at the end of a fallback."""

    inputs: ClassVar[dict[str, Port]] = {
        "code": Port(str, default="failed", doc="reason code"),
        "message": Port(str, default="", doc="what happened, for people"),
    }

    @classmethod
    def check(cls, bindings: Mapping[str, Any]) -> list[str]:
        code = bindings.get("code", "failed")
        if isinstance(code, str) and not codes.is_registered(code):
            return [f"input 'code': {codes.unknown(code)}"]
        return []

    def update(self) -> Status:
        return self.fail(self.read("code"), self.read("message"))


@register("Log")
class Log(Leaf):
    """Log a message (or a key's value) to the 'qdgrasp.tree' logger and show it as feedback; always SUCCESS."""

    inputs: ClassVar[dict[str, Port]] = {
        "message": Port(required=True, doc="text, or '{key}' to log a value"),
        "level": Port(str, default="info", doc="debug, info, warning or error"),
    }

    @classmethod
    def check(cls, bindings: Mapping[str, Any]) -> list[str]:
        level = bindings.get("level", "info")
        if isinstance(level, str) and level not in ("debug", "info", "warning", "error"):
            return [f"input 'level': expected debug, info, warning or error; found {level!r}"]
        return []

    def update(self) -> Status:
        message = str(self.read("message"))
        _log.log(logging.getLevelName(self.read("level").upper()), "%s: %s", self.name, message)
        self.feedback_message = message
        return Status.SUCCESS
