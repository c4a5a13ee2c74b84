"""The robot description of a platform: one URDF (plus SRDF) that every consumer reads.

A platform may mount other descriptions (a hand on a flange); they are merged here into a single URDF whose mesh
paths are absolute, written once to a cache file, so pinocchio, placo and pybullet all read the same robot.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.errors import ConfigError
from qdgrasp.platforms.config import Pose


@cache
def package_dirs() -> tuple[Path, ...]:
    """Directories that ``package://NAME/...`` resolves against: example-robot-data's share, then ROS_PACKAGE_PATH."""
    dirs = []
    try:
        share = Path(str(importlib.metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share")))
        dirs.append(share)
    except importlib.metadata.PackageNotFoundError:
        pass
    dirs += [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return tuple(dirs)


SHIPPED = Path(__file__).resolve().parent  # qdgrasp://grippers/franka_hand.urdf: the shipped gripper descriptions


def resolve(ref: str, folder: Path) -> Path:
    """Resolve a description reference: ``qdgrasp://rel`` (shipped with qdgrasp, e.g. ``qdgrasp://grippers/...``),
    ``package://pkg/rel``, absolute, or relative to ``folder``."""
    if ref.startswith("qdgrasp://"):
        return SHIPPED / ref[len("qdgrasp://") :]
    if ref.startswith("package://"):
        rel = ref[len("package://") :]
        for base in package_dirs():
            candidate = base / rel
            if candidate.exists():
                return candidate
        return package_dirs()[0] / rel if package_dirs() else Path(rel)
    path = Path(ref)
    return path if path.is_absolute() else folder / path


@dataclass(frozen=True)
class Mimic:
    joint: str
    source: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Description:
    """A merged, absolute-path URDF on disk plus what the SRDFs and mimic tags say."""

    urdf_path: Path
    disabled_pairs: frozenset[frozenset[str]]
    mimics: dict[str, Mimic] = field(default_factory=dict)
    joint_limits: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # lower, upper, velocity

    @property
    def srdf_xml(self) -> str:
        """The disabled pairs as an SRDF document (what pinocchio's pair filter reads)."""
        rows = "".join(
            f'<disable_collisions link1="{a}" link2="{b}"/>'
            for a, b in sorted(tuple(sorted(p)) for p in self.disabled_pairs)
        )
        return f'<?xml version="1.0"?><robot name="r">{rows}</robot>'


def _read_urdf(path: Path, where: tuple[str, int | None, str]) -> ET.Element:
    file, line, fld = where
    if not path.is_file():
        raise ConfigError(f"robot description not found: {path}", file=file, line=line, field=fld)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{path} is not valid XML ({exc})", file=file, line=line, field=fld) from exc
    if root.tag != "robot":
        raise ConfigError(f"{path} is not a URDF (root element <{root.tag}>)", file=file, line=line, field=fld)
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(resolve(mesh.get("filename", ""), path.parent)))
    return root


def _disabled_pairs(srdf: Path | None, where: tuple[str, int | None, str]) -> set[frozenset[str]]:
    if srdf is None:
        return set()
    file, line, fld = where
    if not srdf.is_file():
        raise ConfigError(f"SRDF not found: {srdf}", file=file, line=line, field=fld)
    try:
        root = ET.parse(srdf).getroot()
    except ET.ParseError as exc:
        raise ConfigError(f"{srdf} is not valid XML ({exc})", file=file, line=line, field=fld) from exc
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


def _origin(pose: Pose) -> dict[str, str]:
    T = pose.matrix()
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    return {"xyz": " ".join(f"{v:.12g}" for v in T[:3, 3]), "rpy": " ".join(f"{v:.12g}" for v in rpy)}


def _root_link(robot: ET.Element) -> str:
    children = {j.find("child").get("link") for j in robot.findall("joint")}
    roots = [link.get("name") for link in robot.findall("link") if link.get("name") not in children]
    return roots[0]


def build_description(name: str, folder: Path, robot_cfg, lines, limits: dict | None = None) -> Description:
    """Merge the platform's URDF and attachments, apply the platform's joint limit overrides (``limits``: joint ->
    JointLimit) so that every consumer of the file (pybullet, pinocchio, placo) sees the same robot; validate
    references; write the result to the cache."""
    main_where = (lines.file, lines.line(("robot", "urdf")), "robot.urdf")
    main_path = resolve(robot_cfg.urdf, folder)
    robot = _read_urdf(main_path, main_where)
    srdf_where = (lines.file, lines.line(("robot", "srdf")), "robot.srdf")
    disabled = _disabled_pairs(resolve(robot_cfg.srdf, folder) if robot_cfg.srdf else None, srdf_where)
    links = {link.get("name") for link in robot.findall("link")}

    for i, att in enumerate(robot_cfg.attach):
        loc = ("robot", "attach", i)
        where = (lines.file, lines.line((*loc, "urdf")), f"robot.attach[{i}].urdf")
        part = _read_urdf(resolve(att.urdf, folder), where)
        if att.parent_link not in links:
            raise lines.error(
                (*loc, "parent_link"),
                f"expected a link of the robot; found '{att.parent_link}' (links: {sorted(links)})",
            )
        part_links = {link.get("name") for link in part.findall("link")}
        clash = sorted(part_links & links)
        if clash:
            raise lines.error((*loc, "urdf"), f"link names already used by the robot: {clash}")
        root = _root_link(part)
        joint = ET.SubElement(robot, "joint", name=f"{att.parent_link}_to_{root}", type="fixed")
        ET.SubElement(joint, "parent", link=att.parent_link)
        ET.SubElement(joint, "child", link=root)
        ET.SubElement(joint, "origin", **_origin(att.pose))
        for element in list(part):
            if element.tag in ("link", "joint", "material"):
                robot.append(element)
        links |= part_links
        srdf_att = resolve(att.srdf, folder) if att.srdf else None
        disabled |= _disabled_pairs(srdf_att, (lines.file, lines.line((*loc, "srdf")), f"robot.attach[{i}].srdf"))
        disabled.add(frozenset((att.parent_link, root)))

    for j in robot.findall("joint"):
        override = (limits or {}).get(j.get("name"))
        lim = j.find("limit")
        if override is not None and lim is not None:
            for key in ("lower", "upper", "velocity"):
                if getattr(override, key, None) is not None:
                    lim.set(key, repr(float(getattr(override, key))))
            safety = j.find("safety_controller")
            if safety is not None:  # soft limits of the robot this file no longer describes
                j.remove(safety)

    mimics, limits = {}, {}
    for j in robot.findall("joint"):
        m = j.find("mimic")
        if m is not None:
            mimics[j.get("name")] = Mimic(
                j.get("name"), m.get("joint"), float(m.get("multiplier", 1.0)), float(m.get("offset", 0.0))
            )
        lim = j.find("limit")
        if lim is not None and j.get("type") in ("revolute", "prismatic"):
            limits[j.get("name")] = (
                float(lim.get("lower", -np.inf)),
                float(lim.get("upper", np.inf)),
                float(lim.get("velocity", np.inf)),
            )
    for joint, mimic in mimics.items():
        if mimic.source not in limits:
            raise lines.error(("robot", "urdf"), f"joint '{joint}' mimics unknown joint '{mimic.source}'")

    text = ET.tostring(robot, encoding="unicode")
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    cache_dir = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "qdgrasp" / "urdf"
    cache_dir.mkdir(parents=True, exist_ok=True)
    out = cache_dir / f"{name}-{digest}.urdf"
    if not out.exists():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(out)
    return Description(out, frozenset(disabled), mimics, limits)
