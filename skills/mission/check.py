"""The names a mission uses, checked before any simulation opens: objects against the catalogue, the camera against
the platform, random poses against the platform's repertoires. Every problem at once, each with its line and a
"did you mean" where a name is close to one that exists: a typo costs a second, not a simulation start per typo."""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path

from qdgrasp.errors import NotFoundError, PerceptionError
from qdgrasp.yamlio import LineMap, load_yaml

Problem = tuple[tuple[str | int, ...], str]


def check_mission(mission, path: Path | None = None) -> None:
    """Raise one ConfigError listing every unknown object, camera or missing repertoire of ``mission``
    (a ``Mission``; ``path``, its file, locates the problems by line)."""
    from qdgrasp.platforms import load_platform

    platform = load_platform(mission.platform)
    problems = [*_objects(mission, platform), *_camera(mission, platform), *_source(mission), *_task_objects(mission)]
    if problems:
        lines = load_yaml(path)[1] if path is not None else LineMap("mission", {})
        raise lines.problems(sorted(problems, key=lambda p: lines.line(p[0]) or 0))


def _no_such_face(placed) -> str:
    """Why ``placed`` cannot rest on its ``face`` (the object lacks it), or ''."""
    from qdgrasp.objects.faces import stable_faces

    n = len(stable_faces(placed.name))
    if placed.face >= n:
        return f"'{placed.name}' has {n} stable faces (0..{n - 1}; qdgrasp repertoire faces {placed.name})"
    return ""


def _no_repertoire(platform, placed) -> str:
    """Why a random pose of ``placed`` cannot be drawn: no repertoire file of the object (for its ``face``, the
    default file or that face's; which face the default covers is the grasp skill's to say, when the session draws
    the pose), or ''."""
    folder = platform.folder / "repertoires"
    face = "" if placed.face is None else f"@{placed.face}"
    if any((folder / f).is_file() for f in {f"{placed.name}.npz", f"{placed.name}{face}.npz"}):
        return ""
    on = "" if placed.face is None else f" on face {placed.face}"
    train = "" if placed.face is None else f" --face {placed.face}"
    return (
        f"a random pose{on} is one a repertoire of {platform.name} reaches, and it has none for '{placed.name}'; "
        f"give the pose as [x, y, yaw], or train one: qdgrasp train --platform {platform.name} --object "
        f"{placed.name}{train} --out {folder / f'{placed.name}{face}.npz'}"
    )


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """`` did you mean 'mug'?`` for a close match, else ''."""
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    return f" did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _objects(mission, platform) -> list[Problem]:
    from qdgrasp.objects.catalogue import discover

    catalogue = discover()
    problems = []
    for i, placed in enumerate(mission.world.objects):
        loc = ("world", "objects", i, "name")
        if placed.name not in catalogue:
            problems.append((loc, _unknown_object(placed.name, catalogue)))
        elif placed.face is not None and (why := _no_such_face(placed)):
            problems.append(((*loc[:-1], "face"), why))
        elif placed.pose == "random" and (why := _no_repertoire(platform, placed)):
            problems.append(((*loc[:-1], "pose"), why))
    return problems


def _unknown_object(name: str, catalogue: dict[str, Path]) -> str:
    from qdgrasp.objects.catalogue import lookup_key, name_index

    index = name_index(catalogue)
    if lookup_key(name) in index:  # an alias or YCB id: the world needs the catalogue name
        return f"'{name}' is another name of '{index[lookup_key(name)]}': the world names objects by catalogue name"
    hint = did_you_mean(name, catalogue) or did_you_mean(lookup_key(name), index)
    return f"unknown object '{name}';{hint} catalogue: {', '.join(sorted(catalogue))}"


def _source(mission) -> list[Problem]:
    """Where frames come from must be knowable before anything connects (``session.camera_source_kind``)."""
    from qdgrasp.errors import QDGraspError
    from qdgrasp.skills.mission.session import camera_source_kind

    try:
        camera_source_kind(mission)
    except QDGraspError as exc:
        return [(("world", "camera_source") if mission.world.camera_source else ("world", "kind"), str(exc))]
    return []


def _camera(mission, platform) -> list[Problem]:
    cameras = platform.config.cameras
    camera = mission.world.camera
    if camera is None:
        return [] if cameras else [(("world",), f"platform '{platform.name}' has no camera: perception needs one")]
    if camera in cameras:
        return []
    hint = did_you_mean(camera, cameras)
    return [
        (
            ("world", "camera"),
            f"platform '{platform.name}' has no camera '{camera}';{hint} its cameras: {', '.join(cameras) or 'none'}",
        )
    ]


def _task_objects(mission) -> list[Problem]:
    """A task's ``object`` parameter must name a catalogue object, and one the world holds when it lists any."""
    from qdgrasp.objects.catalogue import discover
    from qdgrasp.perception.names import resolve_name

    placed = {o.name for o in mission.world.objects}
    problems = []
    for i, task in enumerate(mission.tasks):
        text = task.params.get("object")
        if not isinstance(text, str):
            continue
        loc = ("tasks", i, "params", "object")
        try:
            name = resolve_name(text)
        except NotFoundError:
            hint = did_you_mean(text, discover())
            problems.append((loc, f"no catalogue object is called '{text}';{hint} catalogue: {', '.join(discover())}"))
            continue
        except PerceptionError as exc:  # ambiguous: the message lists the candidates
            problems.append((loc, str(exc)))
            continue
        if placed and name not in placed:
            problems.append((loc, f"'{text}' is {name}, which is not in the world ({', '.join(sorted(placed))})"))
    return problems
