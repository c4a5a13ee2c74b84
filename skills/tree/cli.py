"""``qdgrasp tree validate|render|export-xml`` and ``qdgrasp replay``: trees checked and drawn without a robot."""

from __future__ import annotations

import argparse
from pathlib import Path

from qdgrasp.errors import ConfigError, NotFoundError


def _params(items: list[str]) -> dict[str, str]:
    """``["object=mug", "attempts=3"]`` -> dict; the tree's declared types convert the strings."""
    params = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--param expects KEY=VALUE; found {item!r}")
        params[key.strip()] = value
    return params


def _load(args: argparse.Namespace):
    from qdgrasp.skills.tree.parse import load_tree

    return load_tree(args.file, _params(args.param))


def _validate(args: argparse.Namespace) -> int:
    tree = _load(args)
    nodes = sum(1 for _ in tree.walk())
    print(f"{tree.file}: valid ({nodes} nodes, {len(tree.templates) - 1} subtree definition(s))")
    for warning in tree.warnings:
        print(f"  warning: {warning}")
    return 0


def _render(args: argparse.Namespace) -> int:
    from qdgrasp.skills.tree import render

    tree = _load(args)
    print(render.dot(tree) if args.format == "dot" else render.ascii(tree), end="\n" if args.format == "ascii" else "")
    return 0


def _export_xml(args: argparse.Namespace) -> int:
    from qdgrasp.skills.tree.render import export_xml

    xml = export_xml(_load(args))
    if args.out:
        Path(args.out).write_text(xml)
        print(f"wrote {args.out}")
    else:
        print(xml, end="")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from qdgrasp.skills.tree.log import replay

    logs = tick_logs(Path(args.log))
    run = logs[0] if Path(args.log).is_file() else logs[0].parent
    if args.btlog:  # Groot2's file-logger format (qdgrasp.skills.monitor.btlog)
        from qdgrasp.skills.monitor.btlog import convert

        for path, count in convert(run, args.btlog):
            print(f"wrote {path} ({count} transitions): open it in Groot2's Log Replay")
    if args.rerun:  # a Rerun recording (qdgrasp.skills.monitor.rrd)
        from qdgrasp.skills.monitor.rrd import replay_to_rrd

        print(f"wrote {args.rerun} ({replay_to_rrd(run, args.rerun)} ticks): rerun {args.rerun}")
    if args.btlog or args.rerun:
        return 0
    for log in logs:
        if len(logs) > 1 or log != Path(args.log):
            print(f"== {log}")
        print(replay(log))
    return 0


def tick_logs(path: Path) -> list[Path]:
    """The tick logs ``path`` means: a log file itself; a run folder's logs, task by task; in a folder of runs
    (``runs``), the latest run's."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise NotFoundError(f"{path}: no such tick log or run folder")
    logs = sorted(path.glob("*_ticks.jsonl"), key=_task_order)
    if logs:
        return logs
    runs = [d for d in path.iterdir() if d.is_dir() and any(d.glob("*_ticks.jsonl"))]
    if not runs:
        raise NotFoundError(f"{path}: no tick logs (*_ticks.jsonl) in it or in its subfolders")
    return tick_logs(max(runs, key=lambda d: d.stat().st_mtime))


def _task_order(log: Path) -> tuple[int, str]:
    """task2 before task10."""
    digits = "".join(c for c in log.name.split("_")[0] if c.isdigit())
    return (int(digits) if digits else 0, log.name)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``tree`` (validate, render, export-xml) and ``replay`` to the ``qdgrasp`` subcommands."""
    tree = sub.add_parser("tree", help="validate, draw and export declarative behaviour trees (YAML)")
    tsub = tree.add_subparsers(dest="action", required=True)

    def command(name: str, text: str, func) -> argparse.ArgumentParser:
        p = tsub.add_parser(name, help=text)
        p.add_argument("file", help="a tree file, or the name of a tree on the search path")
        p.add_argument(
            "--param", action="append", default=[], metavar="KEY=VALUE", help="a tree parameter (repeatable)"
        )
        p.set_defaults(func=func)
        return p

    command("validate", "check a tree file and the subtrees it uses; print warnings", _validate)
    render = command("render", "draw the tree as indented text or Graphviz dot", _render)
    render.add_argument("--format", choices=("ascii", "dot"), default="ascii")
    export = command("export-xml", "BehaviorTree.CPP v4 XML (for Groot2)", _export_xml)
    export.add_argument("--out", help="write to this file instead of standard output")

    rep = sub.add_parser("replay", help="the timeline of a run: its tick logs, written by TickLogger")
    rep.add_argument(
        "log",
        nargs="?",
        default="runs",
        help="a tick log (.jsonl), a run's folder, or a folder of runs: its latest (default: runs)",
    )
    rep.add_argument("--btlog", metavar="OUT.btlog", help="write Groot2's file log instead of printing the timeline")
    rep.add_argument("--rerun", metavar="OUT.rrd", help="write a Rerun recording instead of printing the timeline")
    rep.set_defaults(func=_replay)
