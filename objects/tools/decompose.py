"""Precompute convex decompositions, so that loading an object never runs V-HACD.

    python objects/tools/decompose.py [NAME_OR_FOLDER ...]

writes ``<folder>/collision.obj`` (one ``o`` group per convex part) from the object's visual mesh with
``pybullet.vhacd`` and the ``collision.vhacd`` parameters of its object.yaml. pybullet.vhacd is deterministic for
fixed parameters, so rerunning reproduces the committed files. Without arguments: every catalogue object whose
``collision.method`` is ``decomposition``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pybullet

from qdgrasp.objects.catalogue import COLLISION_FILE, discover, load_config, resolve, visual_mesh
from qdgrasp.objects.geometry import convex_part, read_parts, write_obj


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """V-HACD prints its progress from C to file descriptor 1: silence it there, not just sys.stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def decompose(folder: Path) -> Path:
    """Write ``folder/collision.obj``; returns its path."""
    cfg, _ = load_config(folder)
    mesh, source = visual_mesh(cfg, folder)
    p = cfg.collision.vhacd
    with tempfile.TemporaryDirectory() as tmp:
        src, out, log = (Path(tmp) / n for n in ("in.obj", "out.obj", "log.txt"))
        write_obj(src, [(mesh.vertices, mesh.faces)])
        with _quiet():
            pybullet.vhacd(
                str(src),
                str(out),
                str(log),
                resolution=p.resolution,
                concavity=p.concavity,
                gamma=p.gamma,
                maxNumVerticesPerCH=p.max_vertices_per_hull,
            )
        parts = [convex_part(v) for v in read_parts(out)]
    header = (
        f"{len(parts)} convex parts of {source.name} (scale {cfg.scale}) by pybullet.vhacd"
        f" (pybullet {importlib.metadata.version('pybullet')}) with {p.model_dump()}\n"
        f"regenerate with: python objects/tools/decompose.py {cfg.name}"
    )
    target = Path(folder) / COLLISION_FILE
    write_obj(target, [(q.vertices, q.faces) for q in parts], header=header)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("objects", nargs="*", help="names or folders (default: every decomposed object)")
    args = parser.parse_args(argv)
    if args.objects:
        folders = [Path(o) if os.sep in o else resolve(o) for o in args.objects]
    else:
        folders = [f for f in discover().values() if load_config(f)[0].collision.method == "decomposition"]
    for folder in folders:
        target = decompose(folder)
        print(f"{target}: {len(read_parts(target))} parts, {target.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
