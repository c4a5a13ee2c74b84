"""The console table of a mission report: one row per task, with what was retried on the way to the result
(a second grasp needed every time is worth knowing even when the task succeeded)."""

from __future__ import annotations

import math
from collections import Counter


def retried(failures: list[dict], final_code: str = "") -> str:
    """``"grasp_failed, no_plan x2"``: the failures recorded on the way, without the one that ended the task."""
    codes = [f.get("code", "?") for f in failures]
    if final_code and codes and codes[-1] == final_code:
        codes = codes[:-1]
    return ", ".join(code if n == 1 else f"{code} x{n}" for code, n in Counter(codes).items()) or "-"


def placement_error(params: dict, final_poses: dict[str, list]) -> float | None:
    """How far (m, on the table) the task's ``object`` ended from its ``place`` target, by the simulation's truth;
    None for a task without a place or without a final pose to measure."""
    place, obj = params.get("place"), params.get("object")
    T = final_poses.get(obj) if isinstance(obj, str) else None
    if not isinstance(place, list | tuple) or len(place) < 2 or T is None:
        return None
    return math.dist(place[:2], (T[0][3], T[1][3]))


def table(results) -> str:
    """Aligned columns: task, tree, status, reason, retried failures, time, the simulation's verdict (and how far
    from its target the object was set down, for tasks that place one)."""
    placing = any(r.placement_error is not None for r in results)
    rows = [("task", "tree", "status", "reason", "retried", "time", "held (sim truth)")]
    rows[0] += ("placed (sim truth)",) if placing else ()
    for r in results:
        held = "-" if r.held is None else ("yes" if r.held else "no")
        row = (r.task, r.tree, r.status, r.reason or "-", retried(r.failures, r.reason), f"{r.seconds:.1f} s", held)
        if placing:
            row += ("-" if r.placement_error is None else f"{100 * r.placement_error:.1f} cm from the target",)
        rows.append(row)
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
