"""BehaviorTree.CPP v4's ``Groot2Publisher`` protocol in Python, so Groot2 monitors a py_trees tree as a C++ one.

Checked against BT.CPP's ``groot2_protocol.h`` and ``groot2_publisher.cpp``. Requests are ZMQ multipart messages
on port P (default 1667); a PUB socket is bound on P + 1 (BT.CPP sends breakpoint notifications there; there are
none here). A request's first part is the 6-byte header ``uint8 protocol (2), uint8 type, uint32 unique_id``
(little-endian); a reply's first part is that header echoed plus the tree's 16-byte UUID (22 bytes), and an error
is the two parts ``["error", message]``. Types: ``T`` the tree XML (``render.monitor_xml``: every element with a
``_uid``), ``S`` the statuses (3 bytes per node: uint16 uid, uint8 status, idle sent as 10 + the last status),
``B`` the blackboards named in part 2 (``name1;name2``: the main tree's ID or a subtree instance's path) as msgpack
of ``{name: {key: value}}``, ``r``/``t`` transition recording, ``D``/``A``/``X`` hooks (there are none). Hooks and
breakpoints (``I``, ``R``, ``U``) are not supported and get an error, as does anything unknown; any request is a
heartbeat. A new tree (``attach``) gets a new UUID, so Groot2 can tell it is another tree. One deviation: BT.CPP
ignores the protocol byte; here a protocol other than 2 gets an error (its layout may differ).

The server socket is a ROUTER, not BT.CPP's REP; Groot2's REQ socket cannot tell them apart. libzmq drops a reply
to a peer that is gone or does not read (it never blocks a REP or ROUTER send), so what can wedge a REP server is
the application: a receive not followed by exactly one send leaves REP refusing every later receive. Every path
here replies (errors included), and a ROUTER has no such state at all, so not even a failed send can stop it.

Ticks are never blocked: a post-tick handler turns the tree's statuses into the status reply's bytes (one list pass)
and the server thread only reads the latest bytes; blackboard values are copied and made JSON-safe in the server
thread, on request.
"""

from __future__ import annotations

import contextlib
import random
import struct
import threading
import time
import uuid
from collections import deque
from typing import Any

import py_trees

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.monitor.status import TreeStatuses
from qdgrasp.skills.tree.log import json_safe
from qdgrasp.skills.tree.parse import instance_namespace
from qdgrasp.skills.tree.spec import Subtree, TreeSpec

PROTOCOL = 2
DEFAULT_PORT = 1667
REQUEST = struct.Struct("<BBI")  # protocol, request type, unique id
HEARTBEAT_S = 5.0  # BT.CPP's default max heartbeat delay: a client is "connected" this long after its last request
MAX_TRANSITIONS = 1000  # BT.CPP keeps the last 1000 recorded transitions
_POLL_MS = 100  # how often the server thread checks whether it should stop


def _zmq():
    try:
        import msgpack
        import zmq
    except ImportError as exc:
        raise QDGraspError(
            f"Groot2 monitoring needs pyzmq and msgpack ({exc.name} is missing): pip install 'qdgrasp[monitor]'"
        ) from exc
    return zmq, msgpack


def parse_endpoint(text: str | int | None) -> tuple[str, int]:
    """``"1667"`` -> ("127.0.0.1", 1667); ``"0.0.0.0:1667"`` -> all interfaces. Loopback unless a host is given."""
    host, _, port = str(text if text is not None else DEFAULT_PORT).rpartition(":")
    try:
        number = int(port)
        if not 0 <= number < 65535:
            raise ValueError
    except ValueError:
        raise QDGraspError(f"--groot {text!r}: expected PORT or HOST:PORT (a port below 65535)") from None
    return host or "127.0.0.1", number


class _View:
    """One attached tree: what the server sends about it. The tick thread writes, the server thread reads."""

    def __init__(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec):
        self.statuses = TreeStatuses(tree, spec)
        self.tree = tree
        self.xml = self.statuses.xml.encode()
        self.uuid = uuid.uuid4().bytes
        self.buffer = self.statuses.tracker.groot2_buffer()
        # blackboard name (BT.CPP: the main tree's ID, a subtree's instance path) -> its namespace
        self.blackboards = {spec.id: "/"} | {
            node.name: instance_namespace(node.name) for node in spec.walk() if isinstance(node, Subtree)
        }

    def blackboard(self, name: str, storage: dict[str, Any]) -> dict[str, Any]:
        """The entries of one blackboard (keys relative to its namespace; a nested instance's keys are its own)."""
        own = self.blackboards[name].rstrip("/") + "/"
        nested = [ns + "/" for ns in self.blackboards.values() if ns + "/" != own and (ns + "/").startswith(own)]
        return {
            key[len(own) :]: json_safe(value)
            for key, value in storage.items()
            if key.startswith(own) and not any(key.startswith(ns) for ns in nested)
        }


class Groot2Publisher:
    """Serve a py_trees tree to Groot2 from a background thread: ``Groot2Publisher(tree, spec, port)``, or
    ``Groot2Publisher(port=...)`` and ``attach(tree, spec)`` per tree (the mission executive's monitors).
    ``port=0`` picks a free pair of ports (P and P + 1); ``close()`` (or a ``with`` block) stops it.
    """

    def __init__(
        self,
        tree: py_trees.trees.BehaviourTree | None = None,
        spec: TreeSpec | None = None,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
    ):
        zmq, self._msgpack = _zmq()
        self._zmq = zmq
        self._context = zmq.Context()
        self._server = self._context.socket(zmq.ROUTER)
        self._publisher = self._context.socket(zmq.PUB)
        for socket in (self._server, self._publisher):
            socket.setsockopt(zmq.LINGER, 0)
            socket.setsockopt(zmq.SNDTIMEO, 1000)
        try:
            self.host, self.port = host, self._bind(host, port)
        except BaseException:
            self._context.destroy(linger=0)
            raise
        self._view: _View | None = None
        self._recording: deque[tuple[int, int, int]] | None = None
        self._recording_start = 0.0
        self._lock = threading.Lock()  # guards the recorded transitions only
        self.last_request = float("-inf")  # time.monotonic() of the last request (the heartbeat)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"groot2-{self.port}", daemon=True)
        self._thread.start()
        if tree is not None:
            if spec is None:
                raise QDGraspError("Groot2Publisher(tree, spec): the tree's spec gives the XML and the uids")
            self.attach(tree, spec)

    def _bind(self, host: str, port: int) -> int:
        zmq = self._zmq
        candidates = [port] if port else [random.randrange(20000, 60000, 2) for _ in range(100)]
        for candidate in candidates:
            try:
                self._server.bind(f"tcp://{host}:{candidate}")
            except zmq.ZMQError as exc:
                if exc.errno != zmq.EADDRINUSE or port:
                    raise QDGraspError(f"Groot2 publisher: cannot bind {host}:{candidate} ({exc})") from exc
                continue
            try:
                self._publisher.bind(f"tcp://{host}:{candidate + 1}")
                return candidate
            except zmq.ZMQError as exc:
                self._server.unbind(f"tcp://{host}:{candidate}")
                if exc.errno != zmq.EADDRINUSE or port:
                    raise QDGraspError(f"Groot2 publisher: cannot bind {host}:{candidate + 1} ({exc})") from exc
        raise QDGraspError("Groot2 publisher: found no two free ports in 100 tries")

    # ---- the tick side ---------------------------------------------------------------------------------------------

    def attach(self, tree: py_trees.trees.BehaviourTree, spec: TreeSpec) -> None:
        """Serve this tree from now on (a new UUID); its ticks update the statuses."""
        view = _View(tree, spec)
        view.statuses.attach()
        tree.add_post_tick_handler(self._ticked)
        self._view = view

    def detach(self, tree: py_trees.trees.BehaviourTree) -> None:
        """Stop following ``tree`` after recording its final states (halted nodes); they stay served."""
        view = self._view
        if view is None or view.tree is not tree:
            return
        self._changed(view, view.statuses.detach())
        if self._ticked in tree.post_tick_handlers:
            tree.post_tick_handlers.remove(self._ticked)

    def _ticked(self, tree: py_trees.trees.BehaviourTree) -> None:
        view = self._view
        if view is not None and view.tree is tree:
            self._changed(view, view.statuses.step())

    def _changed(self, view: _View, changes: list[tuple[int, int]]) -> None:
        if not changes:
            return
        view.buffer = view.statuses.tracker.groot2_buffer()
        if self._recording is not None:
            stamp = round(1e6 * (time.time() - self._recording_start))
            with self._lock:
                if self._recording is not None:
                    self._recording.extend((stamp, uid, status) for uid, status in changes)

    @property
    def connected(self) -> bool:
        """Whether a client sent a request in the last HEARTBEAT_S seconds."""
        return time.monotonic() - self.last_request < HEARTBEAT_S

    # ---- the server side -------------------------------------------------------------------------------------------

    def _serve(self) -> None:
        zmq, socket = self._zmq, self._server
        while not self._stop.is_set():
            try:
                if not socket.poll(_POLL_MS):
                    continue
                frames = socket.recv_multipart(zmq.NOBLOCK)
            except zmq.ZMQError:
                continue  # EAGAIN after a spurious wake-up; a closed socket ends with _stop set
            # ROUTER: [peer id, (routing frames...), b"" from a REQ, request parts...]
            cut = next((i for i, frame in enumerate(frames[1:], 1) if not frame), 0)
            envelope, request = frames[: cut + 1], frames[cut + 1 :]
            self.last_request = time.monotonic()
            try:
                reply = self._reply(request)
            except Exception as exc:  # a bug of ours must not end the server: the client gets the reason
                reply = _error(f"{type(exc).__name__}: {exc}")
            with contextlib.suppress(zmq.ZMQError):  # the peer is gone or does not read its replies: dropped
                socket.send_multipart(envelope + reply, zmq.NOBLOCK)

    def _reply(self, request: list[bytes]) -> list[bytes]:
        if not request or len(request[0]) != REQUEST.size:
            return _error("wrong request header")  # BT.CPP's words
        protocol, kind, unique_id = REQUEST.unpack(request[0])
        if protocol != PROTOCOL:
            return _error(f"protocol {protocol} is not supported (this publisher speaks protocol {PROTOCOL})")
        view = self._view
        if view is None:
            return _error("no tree yet: the mission has not started one")
        header = REQUEST.pack(PROTOCOL, kind, unique_id) + view.uuid
        match chr(kind):
            case "T":
                return [header, view.xml]
            case "S":
                return [header, view.buffer]
            case "B":
                if len(request) != 2:
                    return _error("must be 2 parts message")
                storage = dict(py_trees.blackboard.Blackboard.storage)  # one C-level copy: ticks may write meanwhile
                names = [n for n in request[1].decode(errors="replace").split(";") if n in view.blackboards]
                dump = {name: view.blackboard(name, storage) for name in names}
                return [header, self._msgpack.packb(dump or None, use_bin_type=True)]  # BT.CPP: nil when none match
            case "r":
                if len(request) != 2:
                    return _error("must be 2 parts message")
                return [header, *self._toggle_recording(request[1])]
            case "t":
                with self._lock:
                    taken = list(self._recording or ())
                    if self._recording is not None:
                        self._recording.clear()
                return [header, b"".join(_transition(*t) for t in taken)]
            case "D":
                return [header, b"[]"]  # no hooks
            case "A" | "X":
                return [header]  # remove / disable all hooks: there are none
            case "I" | "R" | "U":
                return _error("breakpoints and hooks are not supported by the qdgrasp publisher")
        return _error("Request not recognized")  # BT.CPP's words

    def _toggle_recording(self, command: bytes) -> list[bytes]:
        with self._lock:
            if command == b"start":
                self._recording_start = time.time()
                self._recording = deque(maxlen=MAX_TRANSITIONS)
                return [str(round(1e6 * self._recording_start)).encode()]
            if command == b"stop":
                self._recording = None
        return []

    # ---- lifetime --------------------------------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the server thread and release the ports."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5 * _POLL_MS / 1000)
        self._context.destroy(linger=0)

    def __enter__(self) -> Groot2Publisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _transition(usec: int, uid: int, status: int) -> bytes:
    """BT.CPP's 9-byte transition record: 6 bytes of microseconds (little-endian), uint16 uid, uint8 status."""
    return usec.to_bytes(8, "little")[:6] + struct.pack("<HB", uid, status)


def _error(message: str) -> list[bytes]:
    return [b"error", message.encode()]
