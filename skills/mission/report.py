"""The console table of a mission report: one row per task, with what was retried on the way to the result
(a second grasp needed every time is worth knowing even when the task succeeded)."""

from __future__ import annotations

from collections import Counter


def retried(failures: list[dict], final_code: str = "") -> str:
    """``"grasp_failed, no_plan x2"``: the failures recorded on the way, without the one that ended the task."""
    codes = [f.get("code", "?") for f in failures]
    if final_code and codes and codes[-1] == final_code:
        codes = codes[:-1]
    return ", ".join(code if n == 1 else f"{code} x{n}" for code, n in Counter(codes).items()) or "-"


def table(results) -> str:
    """Aligned columns: task, tree, status, reason, retried failures, time, the simulation's verdict."""
    rows = [("task", "tree", "status", "reason", "retried", "time", "held (sim truth)")]
    for r in results:
        held = "-" if r.held is None else ("yes" if r.held else "no")
        rows.append(
            (r.task, r.tree, r.status, r.reason or "-", retried(r.failures, r.reason), f"{r.seconds:.1f} s", held)
        )
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
