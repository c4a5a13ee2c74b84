"""The base class of every leaf behaviour: typed port bindings, failure reasons, and work that never blocks a tick.

A ``Leaf`` follows the py_trees lifecycle: ``__init__`` does only what offline rendering needs, ``setup`` connects to
middleware, ``initialise`` runs on the first tick of an activity, ``update`` never blocks, and a halt
(``terminate(INVALID)`` while RUNNING: a higher priority took over, a timeout fired, the mission was aborted) calls
``cancel()``, where a subclass stops the robot. Long work goes to ``start_work``, which runs it in a thread and is
polled with ``work_status()``.

Why a behaviour failed is data, not a log line: ``fail(code, message)`` sets ``feedback_message`` and writes
``{"node", "code", "message"}`` to the blackboard key ``/failure`` (and appends it to ``/failures``), so retry
policies and the mission executive can act on the reason.
"""

from __future__ import annotations

import functools
import inspect
import logging
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, ClassVar

import py_trees
from py_trees.common import Access, Status

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.tree import codes
from qdgrasp.skills.tree.ports import Key, Port, as_binding

FAILURE_KEY = "/failure"
FAILURES_KEY = "/failures"

_log = logging.getLogger(__name__)


class Failure(QDGraspError):
    """Raise from ``initialise``, ``update`` or a work function to fail the behaviour with a reason code."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def record_failure(client: py_trees.blackboard.Client, node: str, code: str, message: str) -> None:
    """Write the reason of a failure to ``/failure`` and append it to ``/failures`` (the client needs WRITE)."""
    record = {"node": node, "code": code, "message": message}
    client.set(FAILURE_KEY, record, overwrite=True)
    previous = client.get(FAILURES_KEY) if client.exists(FAILURES_KEY) else []
    client.set(FAILURES_KEY, [*previous, record], overwrite=True)


def failure_reason(exc: BaseException) -> tuple[str, str]:
    """(code, message) for an exception: a Failure's own code, "error" otherwise; qdgrasp messages verbatim."""
    if isinstance(exc, Failure):
        return exc.code, str(exc)
    if isinstance(exc, QDGraspError):
        return "error", str(exc)
    return "error", f"{type(exc).__name__}: {exc}"


class Work:
    """One function running in its own worker thread; the tick thread polls it and never waits for it.

    ``fn`` receives, when its signature names them, ``progress`` (a callable taking a message, shown as the
    behaviour's feedback) and ``cancelled`` (a ``threading.Event`` set when the behaviour is halted: long loops
    should check it, since a Python thread cannot be killed).
    """

    def __init__(self, fn: Callable[..., Any], args: tuple, kwargs: dict[str, Any], name: str):
        self.cancelled = threading.Event()
        self.status: Status | None = None  # SUCCESS / FAILURE once the result has been seen by the tick thread
        self._progress: str | None = None
        try:
            params = inspect.signature(fn).parameters
        except (TypeError, ValueError):
            params = {}
        if "progress" in params:
            kwargs = {**kwargs, "progress": self._report}
        if "cancelled" in params:
            kwargs = {**kwargs, "cancelled": self.cancelled}
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"work:{name}")
        self.future: Future = pool.submit(fn, *args, **kwargs)
        pool.shutdown(wait=False)  # the thread ends with fn; nothing else will be submitted

    def _report(self, message: Any) -> None:
        self._progress = str(message)

    def take_progress(self) -> str | None:
        message, self._progress = self._progress, None
        return message

    def abandon(self) -> None:
        self.cancelled.set()
        self.future.cancel()


def _guarded(hook: Callable[[Leaf], Any]) -> Callable[[Leaf], Any]:
    """``initialise``/``update`` with a qdgrasp error recorded as the failure's reason (other exceptions are bugs).

    Only the outermost call catches (a subclass's hook calling ``super()``'s keeps plain exception semantics). A
    failed ``initialise`` makes the ``update`` py_trees calls next return FAILURE without running.
    """

    @functools.wraps(hook)
    def guarded(self: Leaf) -> Any:
        if self._in_hook:
            return hook(self)
        if hook.__name__ == "update" and self._failed_early:
            self._failed_early = False
            return Status.FAILURE
        self._in_hook = True
        try:
            return hook(self)
        except QDGraspError as exc:
            status = self.fail(*failure_reason(exc))
            self._failed_early = hook.__name__ == "initialise"
            return status
        finally:
            self._in_hook = False

    guarded._guarded = True  # type: ignore[attr-defined]
    return guarded


class Leaf(py_trees.behaviour.Behaviour):
    """Base class of registered behaviours (register one with ``@register("Name")``).

    Subclasses declare ``inputs`` / ``outputs`` as ``{port: Port(...)}`` and implement ``update()`` (and usually
    ``initialise()``). ``context`` is whatever the executive passes (platform, driver, world, ...).
    ``category`` is the BehaviorTree.CPP node category used by the XML export ("Action" or "Condition").
    """

    inputs: ClassVar[dict[str, Port]] = {}
    outputs: ClassVar[dict[str, Port]] = {}
    category: ClassVar[str] = "Action"
    behaviour_name: ClassVar[str] = ""  # set by @register; the class name otherwise

    def __init__(self, name: str, bindings: Mapping[str, Any] | None = None, context: Any = None):
        super().__init__(name)
        self.context = context
        self.bindings: dict[str, Any] = self.normalise(bindings or {})
        self.blackboard = self.attach_blackboard_client(name=name)
        for port, binding in self.bindings.items():
            if isinstance(binding, Key):
                self.blackboard.register_key(binding.path, Access.WRITE if port in self.outputs else Access.READ)
        self.blackboard.register_key(FAILURE_KEY, Access.WRITE)
        self.blackboard.register_key(FAILURES_KEY, Access.WRITE)
        self._work: Work | None = None
        self._in_hook = False  # inside a guarded initialise/update (see _guarded)
        self._failed_early = False  # initialise failed: the next update returns FAILURE

    # ---- declaration ----------------------------------------------------------------------------------------------

    @classmethod
    def kind(cls) -> str:
        return cls.behaviour_name or cls.__name__

    @classmethod
    def normalise(cls, bindings: Mapping[str, Any]) -> dict[str, Any]:
        """Bindings as stored: ``"{key}"`` -> Key, literals coerced to their port's type; bad bindings raise.

        The tree loader reports the same problems with file and line before it ever gets here.
        """
        out: dict[str, Any] = {}
        for port, value in bindings.items():
            if port not in cls.inputs and port not in cls.outputs:
                raise ValueError(f"{cls.kind()} has no port '{port}' (ports: {sorted({**cls.inputs, **cls.outputs})})")
            binding = as_binding(value)
            if port in cls.outputs and not isinstance(binding, Key):
                raise ValueError(f"output '{port}' of {cls.kind()} must be bound to a blackboard key; found {value!r}")
            out[port] = binding if isinstance(binding, Key) else cls.inputs[port].coerce(binding)
        missing = [p for p, spec in {**cls.inputs, **cls.outputs}.items() if spec.required and p not in out]
        if missing:
            raise ValueError(f"{cls.kind()} needs port(s) {missing} bound")
        return out

    @classmethod
    def check(cls, bindings: Mapping[str, Any]) -> list[str]:
        """Extra validation of a node's bindings (Keys and literals) at load time; return problems as sentences."""
        return []

    # ---- lifecycle ------------------------------------------------------------------------------------------------

    def setup(self, **kwargs: Any) -> None:
        """Connect to middleware; ``tree.setup(context=...)`` also hands over a context not given at build time."""
        if self.context is None and "context" in kwargs:
            self.context = kwargs["context"]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Guard the hooks a subclass defines, so a Failure raised in them fails the behaviour with its reason.

        py_trees' ``tick()`` and ``stop()`` are not to be overridden: the guard lives in the hooks instead.
        """
        super().__init_subclass__(**kwargs)
        for hook in ("initialise", "update"):
            fn = cls.__dict__.get(hook)
            if fn is not None and not getattr(fn, "_guarded", False):
                setattr(cls, hook, _guarded(fn))

    @_guarded
    def initialise(self) -> None:
        """Start an activity (first tick after not RUNNING); raise Failure to fail with a reason."""

    @_guarded
    def update(self) -> Status:
        """One non-blocking step: RUNNING, SUCCESS or FAILURE (``fail(...)``); raise Failure to fail with a reason."""
        return Status.INVALID

    def terminate(self, new_status: Status) -> None:
        """Abandon work still in flight; on a halt (INVALID while RUNNING) call ``cancel()`` and say so.

        A subclass extending ``terminate`` calls ``super().terminate(new_status)``.
        """
        halted = new_status == Status.INVALID and self.status == Status.RUNNING
        work, self._work = self._work, None
        in_flight = work is not None and not work.future.done()
        if work is not None and in_flight:
            work.abandon()
        if halted or in_flight:
            self.cancel()
            if halted:
                self.feedback_message = "halted"

    def cancel(self) -> None:
        """Override to stop what this behaviour started (robot motion, a planner) when it is halted."""

    # ---- ports ----------------------------------------------------------------------------------------------------

    def read(self, port: str) -> Any:
        """The value of an input: its literal, its blackboard entry, or its default when unbound.

        A required input whose key is not on the blackboard raises Failure("missing_input"), which fails the
        behaviour with that reason when raised from initialise/update.
        """
        spec = self.inputs.get(port)
        if spec is None:
            raise KeyError(f"{self.kind()} has no input port '{port}'")
        if port not in self.bindings:
            return spec.default
        binding = self.bindings[port]
        if not isinstance(binding, Key):
            return binding
        if not self.blackboard.exists(binding.path):
            if spec.required:
                raise Failure("missing_input", f"input '{port}' reads {binding}, which is not on the blackboard")
            return spec.default
        value = self.blackboard.get(binding.path)
        try:
            return spec.coerce(value)
        except TypeError as exc:
            raise Failure("bad_input", f"input '{port}' reads {binding}: {exc}") from None

    def has(self, port: str) -> bool:
        """Whether an input has a value: bound to a literal, or to a key present on the blackboard."""
        binding = self.bindings.get(port)
        if binding is None:
            return False
        return not isinstance(binding, Key) or self.blackboard.exists(binding.path)

    def write(self, port: str, value: Any) -> None:
        """Write an output to its key (an unbound optional output is dropped); a wrong type raises TypeError."""
        spec = self.outputs.get(port)
        if spec is None:
            raise KeyError(f"{self.kind()} has no output port '{port}'")
        try:
            value = spec.coerce(value)
        except TypeError as exc:
            raise TypeError(f"{self.kind()} '{self.name}' output '{port}': {exc}") from None
        binding = self.bindings.get(port)
        if binding is not None:
            self.blackboard.set(binding.path, value, overwrite=True)

    # ---- failure --------------------------------------------------------------------------------------------------

    def fail(self, code: str, message: str) -> Status:
        """Record why this behaviour fails (feedback, ``/failure``, ``/failures``) and return FAILURE.

        ``code`` must be registered (skills/tree/codes.py): an unknown one is a bug and raises ValueError.
        """
        if not codes.is_registered(code):
            raise ValueError(f"{self.kind()} '{self.name}' fails with {codes.unknown(code)}")
        self.feedback_message = f"{code}: {message}"
        record_failure(self.blackboard, self.name, code, message)
        return Status.FAILURE

    # ---- non-blocking work ----------------------------------------------------------------------------------------

    def start_work(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Work:
        """Run ``fn(*args, **kwargs)`` in a worker thread (abandoning any previous work); poll with work_status()."""
        if self._work is not None:
            self._work.abandon()
        self._work = Work(fn, args, kwargs, self.name)
        return self._work

    def work_status(self) -> Status:
        """RUNNING while the work runs, SUCCESS when it returned, FAILURE (reason recorded) when it raised.

        Progress reported by the work becomes ``feedback_message``.
        """
        work = self._work
        if work is None:
            raise RuntimeError(f"{self.name}: work_status() before start_work()")
        message = work.take_progress()
        if message is not None:
            self.feedback_message = message
        if not work.future.done():
            return Status.RUNNING
        if work.status is None:
            exc = work.future.exception()
            if exc is None:
                work.status = Status.SUCCESS
            else:
                if not isinstance(exc, QDGraspError):
                    _log.warning("work of %s raised", self.name, exc_info=exc)
                work.status = self.fail(*failure_reason(exc))
        return work.status

    def work_result(self) -> Any:
        """What the finished work returned (call when work_status() is SUCCESS)."""
        if self._work is None or not self._work.future.done():
            raise RuntimeError(f"{self.name}: work_result() before the work finished")
        return self._work.future.result()
