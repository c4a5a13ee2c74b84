"""Discovery and loading of platform plugins.

A platform is a folder with a ``platform.yaml``. Folders are found under the built-in ``platforms/`` directory
(unless ``QDGRASP_BUILTIN_PLATFORMS=0``), under every directory of ``QDGRASP_PLATFORM_PATH`` (os.pathsep-separated),
and through the ``qdgrasp.platforms`` entry-point group (each entry point names a module whose folder holds the
platform). The folder ``template`` is what ``qdgrasp platform new`` copies and is not itself a platform.
"""

from __future__ import annotations

import importlib.metadata
import os
import xml.etree.ElementTree as ET
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, create_model

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.platforms.config import PlatformConfig
from qdgrasp.platforms.description import build_description, resolve
from qdgrasp.platforms.driver import Driver
from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.registry import GRIPPER_KINDS
from qdgrasp.yamlio import LineMap, load_yaml, validate

BUILTIN_DIR = Path(__file__).resolve().parent
TEMPLATE_DIR = BUILTIN_DIR / "template"
CONFIG_FILE = "platform.yaml"


def search_dirs() -> list[Path]:
    """The built-in folder (unless ``QDGRASP_BUILTIN_PLATFORMS=0``: a deployment with only its own robots, or a
    check that nothing needs the shipped ones), then ``QDGRASP_PLATFORM_PATH``."""
    dirs = [] if os.environ.get("QDGRASP_BUILTIN_PLATFORMS", "1") == "0" else [BUILTIN_DIR]
    dirs += [Path(p) for p in os.environ.get("QDGRASP_PLATFORM_PATH", "").split(os.pathsep) if p]
    return dirs


def _entry_point_folders() -> list[Path]:
    folders = []
    for ep in importlib.metadata.entry_points(group="qdgrasp.platforms"):
        module = ep.load()
        folders.append(Path(module.__file__).resolve().parent)
    return folders


def discover() -> dict[str, Path]:
    """Map every discoverable platform name (its folder name) to its folder."""
    found: dict[str, Path] = {}
    candidates = []
    for d in search_dirs():
        if (d / CONFIG_FILE).is_file():
            candidates.append(d)
        elif d.is_dir():
            candidates += sorted(p.parent for p in d.glob(f"*/{CONFIG_FILE}"))
    candidates += _entry_point_folders()
    for folder in candidates:
        folder = folder.resolve()
        if folder == TEMPLATE_DIR or folder.name.startswith(("_", ".")):
            continue
        name = folder.name
        if name in found and found[name] != folder:
            raise ConfigError(
                f"platform '{name}' is defined twice: {found[name]} and {folder}", file=str(folder / CONFIG_FILE)
            )
        found[name] = folder
    return found


def available() -> list[str]:
    return sorted(discover())


def first_platform(need: str = "", where: Callable[[Platform], bool] | None = None) -> str:
    """The first discovered platform (by name) that loads and satisfies ``where``: the default of commands and
    bench scripts that need some robot but no particular one. ``need`` says what ``where`` asks, for the error."""
    for name in available():
        try:
            platform = load_platform(name)
        except ConfigError:
            continue
        if where is None or where(platform):
            return name
    raise NotFoundError(
        f"no discovered platform {need or 'loads'}; found: {', '.join(available()) or 'none'} "
        "(add folders with QDGRASP_PLATFORM_PATH or create one with `qdgrasp platform new`)"
    )


def with_repertoires(*objects: str) -> Callable[[Platform], bool]:
    """``first_platform``'s test for a platform that ships trained repertoires of ``objects``."""
    return lambda p: all((p.folder / "repertoires" / f"{o}.npz").is_file() for o in objects)


def load_platform(name_or_path: str | Path) -> Platform:
    """Load a platform by registered name, by folder, or by path to its platform.yaml."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        return _load(path.resolve())
    if (path / CONFIG_FILE).is_file():
        return _load((path / CONFIG_FILE).resolve())
    platforms = discover()
    if str(name_or_path) not in platforms:
        raise NotFoundError(
            f"unknown platform '{name_or_path}'; available: {', '.join(sorted(platforms)) or 'none'}"
            f" (add folders with QDGRASP_PLATFORM_PATH or create one with `qdgrasp platform new`)"
        )
    return _load(platforms[str(name_or_path)] / CONFIG_FILE)


def _load(config_file: Path) -> Platform:
    return _load_cached(config_file, config_file.stat().st_mtime_ns)


@lru_cache(maxsize=64)
def _load_cached(config_file: Path, _mtime: int) -> Platform:
    data, lines = load_yaml(config_file)
    if not isinstance(data, dict):
        raise ConfigError(
            f"expected a mapping at the top level; found {type(data).__name__}", file=str(config_file), line=1
        )
    cfg = validate(PlatformConfig, data, lines)
    folder = config_file.parent
    if cfg.name != folder.name and folder != TEMPLATE_DIR:
        raise lines.error(("name",), f"expected the folder name '{folder.name}'; found '{cfg.name}'")
    _check_consistency(cfg, lines)
    _check_limit_overrides(cfg, folder, lines)
    description = build_description(cfg.name, folder, cfg.robot, lines, cfg.arm.limits)
    platform = Platform(cfg, folder, lines, description)
    _check_against_description(platform, lines)
    return platform


def _check_consistency(cfg: PlatformConfig, lines: LineMap) -> None:
    """Fields that must agree with each other."""
    arm, g = cfg.arm, cfg.gripper
    if "home" not in arm.configurations:
        raise lines.error(("arm", "configurations"), "expected a 'home' configuration; found none")
    for name, q in arm.configurations.items():
        if len(q) != len(arm.joints):
            raise lines.error(
                ("arm", "configurations", name),
                f"expected {len(arm.joints)} values (one per arm joint); found {len(q)}",
            )
    kind = GRIPPER_KINDS.get(g.kind)
    if kind.needs_options and g.kind_options is None:
        block = "parallel" if g.kind == "parallel" else "options"
        fields = ", ".join(kind.Options.model_fields) if kind.Options is not None else ""
        raise lines.error(("gripper", "kind"), f"a {g.kind} gripper needs a '{block}' block ({fields}); found none")
    behaviour = kind(g.kind_options, list(g.joints))
    allowed = set(g.joints) | behaviour.keys()
    for name, syn in g.synergies.items():
        for phase in ("preshape", "close"):
            targets = getattr(syn, phase)
            for key in targets:
                if key not in allowed:
                    raise lines.error(
                        ("gripper", "synergies", name, phase, key),
                        f"expected a gripper joint {sorted(allowed)}; found '{key}'",
                    )
            problem = behaviour.problem(targets)
            if problem:
                raise lines.error(("gripper", "synergies", name, phase), problem)
    if g.default_synergy is not None and g.default_synergy not in g.synergies:
        raise lines.error(
            ("gripper", "default_synergy"), f"expected one of {sorted(g.synergies)}; found '{g.default_synergy}'"
        )


def _urdf_joints(cfg: PlatformConfig, folder: Path) -> dict[str, tuple[str, ET.Element | None, Path]]:
    """Type, ``<limit>`` element and file of every joint in the platform's URDF and attachments, as written there."""
    joints: dict[str, tuple[str, ET.Element | None, Path]] = {}
    for ref in (cfg.robot.urdf, *(a.urdf for a in cfg.robot.attach)):
        path = resolve(ref, folder)
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError):
            continue  # build_description reports it, located
        for j in root.findall("joint"):  # not the <joint> references inside <transmission>
            joints[j.get("name")] = (j.get("type", ""), j.find("limit"), path)
    return joints


def _check_limit_overrides(cfg: PlatformConfig, folder: Path, lines: LineMap) -> None:
    """``arm.limits`` may only narrow the URDF's limits: a robot whose limits are wider than its description's ships
    its own URDF (fr3.urdf), so that no file can widen what the description says the joints can do."""
    joints = _urdf_joints(cfg, folder)
    for name, o in cfg.arm.limits.items():
        if name not in joints:
            continue  # reported against arm.joints later
        kind, lim, urdf = joints[name]
        keys = ("velocity",) if kind == "continuous" else ("lower", "upper", "velocity")
        urdf_value = {k: float(lim.get(k)) for k in keys if lim is not None and lim.get(k) is not None}
        for key in urdf_value:
            value, limit = getattr(o, key), urdf_value[key]
            if value is not None and (value < limit - 1e-9 if key == "lower" else value > limit + 1e-9):
                raise lines.error(
                    ("arm", "limits", name, key),
                    f"joint '{name}': {key} {value} is wider than the URDF's {limit} ({urdf}); "
                    "an override may only narrow the URDF's limits",
                )


def _driver_file(p: Platform, lines: LineMap) -> Path:
    """The file of ``driver.class``: it must lie inside the platform folder (symlinks resolved)."""
    file = p.config.driver.class_.split(":")[0]
    folder = p.folder.resolve()
    path = (folder / file).resolve()
    if Path(file).is_absolute() or ".." in Path(file).parts or not path.is_relative_to(folder):
        raise lines.error(
            ("driver", "class"),
            f"expected a file inside the platform folder {folder}; found '{file}' (resolves to {path}): "
            "driver code runs only from the platform's own folder",
        )
    if not path.is_file():
        raise lines.error(("driver", "class"), f"driver file not found: {path}")
    return path


def _check_against_description(p: Platform, lines: LineMap) -> None:
    """What the schema alone cannot know: names and values that must agree with the URDF and the folder."""
    cfg, desc = p.config, p.description

    root = ET.parse(desc.urdf_path).getroot()
    links = {link.get("name") for link in root.findall("link")}
    joints = {j.get("name"): j.get("type") for j in root.findall("joint")}
    movable = {j for j, t in joints.items() if t in ("revolute", "prismatic", "continuous")}

    for i, j in enumerate(cfg.arm.joints):
        if j not in movable:
            raise lines.error(
                ("arm", "joints", i),
                f"expected a movable joint of the URDF; found '{j}' (movable joints: {sorted(movable)})",
            )
    for j in cfg.arm.limits:
        if j not in cfg.arm.joints:
            raise lines.error(("arm", "limits", j), f"expected one of arm.joints {cfg.arm.joints}; found '{j}'")
    if cfg.arm.tcp.link not in links:
        raise lines.error(("arm", "tcp", "link"), f"expected a link of the URDF; found '{cfg.arm.tcp.link}'")
    for name, cam in cfg.cameras.items():
        if cam.link is not None and cam.link not in links:
            raise lines.error(("cameras", name, "link"), f"expected a link of the URDF; found '{cam.link}'")
    for i, link in enumerate(cfg.robot.base_links):
        if link not in links:
            raise lines.error(("robot", "base_links", i), f"expected a link of the URDF; found '{link}'")
    for i, j in enumerate(cfg.gripper.joints):
        if j not in movable:
            raise lines.error(("gripper", "joints", i), f"expected a movable joint of the URDF; found '{j}'")
        if j in cfg.arm.joints:
            raise lines.error(("gripper", "joints", i), f"joint '{j}' is listed in both arm.joints and gripper.joints")

    lim = p.limits
    for i, j in enumerate(cfg.arm.joints):
        if not lim.lower[i] < lim.upper[i]:
            raise lines.error(("arm", "limits", j), f"expected lower < upper; found [{lim.lower[i]}, {lim.upper[i]}]")
    for name, q in cfg.arm.configurations.items():
        bad = np.flatnonzero(~((np.array(q) >= lim.lower) & (np.array(q) <= lim.upper)))
        if bad.size:
            k = int(bad[0])
            raise lines.error(
                ("arm", "configurations", name, k),
                f"expected a value within [{lim.lower[k]}, {lim.upper[k]}] for joint "
                f"'{cfg.arm.joints[k]}'; found {q[k]}",
            )

    g = p.gripper
    for syn in g.synergy_names:
        for phase in ("preshape", "close"):
            for j, v in g.expand(g.actuated_targets(syn, phase)).items():
                lo, hi, _ = desc.joint_limits.get(j, (-np.inf, np.inf, np.inf))
                if not lo - 1e-9 <= v <= hi + 1e-9:
                    raise lines.error(
                        ("gripper", "synergies", syn, phase), f"expected joint '{j}' within [{lo}, {hi}]; found {v:.4g}"
                    )

    cls = cfg.driver.class_.split(":")[1]
    path = _driver_file(p, lines)
    try:
        driver_cls = p.driver_class()
    except AttributeError:
        raise lines.error(("driver", "class"), f"class '{cls}' is not defined in {path}") from None
    except SystemExit as exc:  # a module that exits must not make `platform validate` succeed (or end the caller)
        raise lines.error(("driver", "class"), f"importing {path} called sys.exit({exc.code!r})") from None
    except Exception as exc:
        raise lines.error(("driver", "class"), f"importing {path} failed: {exc!r}") from exc
    if not (isinstance(driver_cls, type) and issubclass(driver_cls, Driver)):
        raise lines.error(
            ("driver", "class"), f"expected a subclass of qdgrasp.platforms.driver.Driver; found {driver_cls!r}"
        )
    _check_driver_options(p, driver_cls, lines)


def _check_driver_options(p: Platform, driver_cls: type, lines: LineMap) -> None:
    """``driver.options`` by the driver class's own ``Options`` model (pydantic), located in the file; a class
    without one takes its options as they are."""
    model = getattr(driver_cls, "Options", None)
    if model is None:
        return
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        raise lines.error(
            ("driver", "class"), f"{driver_cls.__name__}.Options must be a pydantic model; found {model!r}"
        )
    located = create_model(
        "Options",
        __config__=ConfigDict(extra="ignore"),
        driver=(create_model("Driver", __config__=ConfigDict(extra="ignore"), options=(model, {})), ...),
    )
    validate(located, {"driver": {"options": p.config.driver.options}}, lines)
