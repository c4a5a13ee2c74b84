"""Where tree files are found: the including file's folder, the built-in ``trees/`` folder, then $QDGRASP_TREE_PATH."""

from __future__ import annotations

import os
from pathlib import Path

TREE_PATH_ENV = "QDGRASP_TREE_PATH"


def builtin_tree_dir() -> Path | None:
    """The repository's ``trees/`` folder, where the shipped trees live (None when not installed alongside)."""
    path = Path(__file__).resolve().parents[2] / "trees"
    return path if path.is_dir() else None


def search_path(first: Path | None = None) -> list[Path]:
    """Where tree files are looked up: ``first`` (the including file's folder), built-ins, $QDGRASP_TREE_PATH."""
    dirs = [first] if first is not None else []
    builtin = builtin_tree_dir()
    dirs += [builtin] if builtin is not None else []
    dirs += [Path(p) for p in os.environ.get(TREE_PATH_ENV, "").split(os.pathsep) if p]
    return dirs


def find_tree(name: str, first: Path | None = None) -> Path | None:
    """The file for a tree name (``grasp``, ``lib/detect``, ``detect.yaml``) on the search path, or None."""
    candidates = [name] if name.endswith((".yaml", ".yml")) else [f"{name}.yaml", f"{name}.yml"]
    for folder in search_path(first):
        for candidate in candidates:
            path = folder / candidate
            if path.is_file():
                return path
    return None


def available_trees(first: Path | None = None) -> list[str]:
    names: set[str] = set()
    for folder in search_path(first):
        if folder.is_dir():
            names |= {p.stem for p in folder.glob("*.y*ml") if p.suffix in (".yaml", ".yml")}
    return sorted(names)
