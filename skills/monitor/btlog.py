"""A JSONL tick log as BehaviorTree.CPP's file-logger format, for offline replay in Groot2 (``.btlog``).

The format, as ``bt_file_logger_v2.cpp`` writes it: the 18 characters ``BTCPP4-FileLogger2``, one byte protocol
(1), an int32 (little-endian) XML length N, N bytes of XML (the tree with ``_uid``s, as ``WriteTreeToXML``), an int64
first timestamp (microseconds since the epoch), then 9 bytes per status transition: 6 bytes of microseconds since
that first timestamp, uint16 uid, uint8 new status (IDLE 0, RUNNING 1, SUCCESS 2, FAILURE 3; a transition to IDLE
is recorded like any other).

The tick log names nodes, the file numbers them: the executive writes the tree's monitor XML and uids beside each
tick log (``taskN_tree.json``, ``save_tree``) so that a finished run converts without its tree files.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator
from pathlib import Path

from qdgrasp.errors import ConfigError
from qdgrasp.skills.monitor.status import CODES, StatusTracker
from qdgrasp.skills.tree.log import read_log
from qdgrasp.skills.tree.render import Uid, monitor_xml
from qdgrasp.skills.tree.spec import TreeSpec

MAGIC = b"BTCPP4-FileLogger2"
PROTOCOL = 1
TRANSITION = 9


def save_tree(spec: TreeSpec, path: str | os.PathLike) -> Path:
    """Write the tree's monitor XML and its uids (name, part) as JSON: what a tick log needs to become a .btlog."""
    xml, uids = monitor_xml(spec)
    path = Path(path)
    path.write_text(json.dumps({"tree": spec.id, "xml": xml, "uids": [[u.uid, u.name, u.part] for u in uids]}))
    return path


def load_tree(path: str | os.PathLike) -> tuple[str, list[Uid]]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        return data["xml"], [Uid(int(uid), str(name), str(part)) for uid, name, part in data["uids"]]
    except OSError as exc:
        raise ConfigError(
            f"cannot read the tree record ({exc.strerror}); `qdgrasp run` writes it beside each tick log",
            file=str(path),
        ) from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"not a tree record: {exc}", file=str(path)) from None


def steps(records: list[dict], uids: list[Uid]) -> Iterator[tuple[dict, list[tuple[int, int]]]]:
    """Per tick record, the status transitions ``(uid, status)`` it shows (states carried between records)."""
    tracker = StatusTracker(uids)
    state: dict[str, str] = {}
    for record in records:
        visited = set()
        for node in record["nodes"]:
            state[node["name"]] = node["status"]
            if node.get("visited", True):
                visited.add(node["name"])
        codes = [None if u.part else CODES.get(state.get(u.name, "INVALID"), 0) for u in uids]
        yield record, tracker.step(codes, visited)


def transitions(records: list[dict], uids: list[Uid]) -> list[tuple[int, int, int]]:
    """(microseconds since the first tick, uid, status) for every status change the tick records show."""
    start = records[0].get("time", 0.0) if records else 0.0
    out = []
    for record, changes in steps(records, uids):
        usec = max(0, round(1e6 * (record.get("time", start) - start)))
        out += [(usec, uid, status) for uid, status in changes]
    return out


def write_btlog(log_path: str | os.PathLike, out: str | os.PathLike, tree_path: str | os.PathLike | None = None) -> int:
    """Convert one tick log (its tree record: ``tree_path``, by default ``taskN_tree.json`` beside
    ``taskN_ticks.jsonl``) to ``out`` (.btlog); returns the number of transitions written."""
    log_path, out = Path(log_path), Path(out)
    if out.suffix != ".btlog":
        raise ConfigError("Groot2 opens file logs by their extension: name the output *.btlog", file=str(out))
    xml, uids = load_tree(tree_path or tree_record(log_path))
    records = read_log(log_path)
    moves = transitions(records, uids)
    first = round(1e6 * records[0].get("time", 0.0)) if records else 0
    data = xml.encode()
    with out.open("wb") as f:
        f.write(MAGIC + bytes([PROTOCOL]) + struct.pack("<i", len(data)) + data + struct.pack("<q", first))
        for usec, uid, status in moves:
            f.write(usec.to_bytes(8, "little")[:6] + struct.pack("<HB", uid, status))
    return len(moves)


def read_btlog(path: str | os.PathLike) -> tuple[str, int, list[tuple[int, int, int]]]:
    """(XML, first timestamp in microseconds, transitions) of a .btlog; a malformed file is a ConfigError."""
    path = Path(path)
    data = path.read_bytes()
    head = len(MAGIC) + 1 + 4
    if len(data) < head or data[: len(MAGIC)] != MAGIC:
        raise ConfigError(f"not a BT.CPP file log: it does not start with {MAGIC.decode()}", file=str(path))
    if data[len(MAGIC)] != PROTOCOL:
        raise ConfigError(f"file-logger protocol {data[len(MAGIC)]}; expected {PROTOCOL}", file=str(path))
    (size,) = struct.unpack_from("<i", data, len(MAGIC) + 1)
    body = head + size + 8
    if size < 0 or len(data) < body or (len(data) - body) % TRANSITION:
        raise ConfigError(f"truncated: {len(data)} bytes for an XML of {size} and 9-byte records", file=str(path))
    xml = data[head : head + size].decode()
    (first,) = struct.unpack_from("<q", data, head + size)
    records = []
    for offset in range(body, len(data), TRANSITION):
        usec = int.from_bytes(data[offset : offset + 6], "little")
        uid, status = struct.unpack_from("<HB", data, offset + 6)
        records.append((usec, uid, status))
    return xml, first, records


def task_logs(run: str | os.PathLike) -> list[Path]:
    """The tick logs of a run folder in task order, or ``[run]`` for one log."""
    run = Path(run)
    if not run.is_dir():
        return [run]
    logs = sorted(run.glob("task*_ticks.jsonl"), key=lambda p: int(p.name[4:].split("_")[0]))
    if not logs:
        raise ConfigError("no tick logs (task*_ticks.jsonl) in this run folder", file=str(run))
    return logs


def tree_record(log: Path) -> Path:
    """``taskN_tree.json`` beside ``taskN_ticks.jsonl``."""
    return log.with_name(log.name.replace("_ticks.jsonl", "_tree.json"))


def convert(run: str | os.PathLike, out: str | os.PathLike) -> list[tuple[Path, int]]:
    """``qdgrasp replay RUN --btlog OUT``: RUN a tick log or a run folder (one .btlog per task: ``OUT``, or
    ``OUT_taskN.btlog`` when there are several). Returns (file, transitions) per file written."""
    out = Path(out)
    logs = task_logs(run)
    written = []
    for log in logs:
        target = out if len(logs) == 1 else out.with_name(f"{out.stem}_{log.name.split('_')[0]}{out.suffix}")
        written.append((target, write_btlog(log, target)))
    return written
