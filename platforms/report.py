"""What `qdgrasp platform validate` checks beyond loading, and the health report of ``--report``.

``findings``: what loads but simulates or tests wrongly, which no schema sees: a link without inertia (pybullet
silently gives it 1 kg and 1 kg m^2: the xArm's flange did), an absurd one, and a ``folded`` configuration that
is not in self-collision (the tests that rely on it would check nothing). The report: FK at home, IK success and
timing on random reachable targets, and the collision model's verdict at home, so a newcomer sees at once that the
kinematic and collision models of a new platform behave.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from qdgrasp.platforms.platform import Platform

MAX_LINK_MASS = 500.0  # kg: heavier than any arm link
MAX_GYRATION = 0.5  # m: sqrt(I / m) of a link; a uniform 1 m rod has 0.29 m (pybullet's default gives 1 m)
MOVABLE = ("revolute", "prismatic", "continuous", "planar", "floating")


def inertia_findings(urdf: ET.Element) -> list[str]:
    """Links of the (merged) URDF whose inertia pybullet would get wrong; the fixed root link is not simulated."""
    parent_joint = {j.find("child").get("link"): j.get("type") for j in urdf.findall("joint")}
    out = []
    for link in urdf.findall("link"):
        name = link.get("name")
        if name not in parent_joint:
            continue  # the root: fixed to the world
        inertial = link.find("inertial")
        if inertial is None:
            out.append(
                f"link '{name}' has no <inertial>: pybullet gives it 1 kg and 1 kg m^2; give its mass and inertia"
            )
            continue
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        try:
            mass = float(mass_el.get("value")) if mass_el is not None else math.nan
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            i = {k: float(inertia_el.get(k, 0.0)) for k in keys} if inertia_el is not None else {}
        except (TypeError, ValueError):
            out.append(f"link '{name}': <inertial> values are not numbers")
            continue
        if mass_el is None or inertia_el is None:
            missing = [t for t, e in (("mass", mass_el), ("inertia", inertia_el)) if e is None]
            out.append(f"link '{name}': <inertial> has no <{'> or <'.join(missing)}>")
            continue
        movable = parent_joint[name] in MOVABLE
        if not (math.isfinite(mass) and all(math.isfinite(v) for v in i.values())):
            out.append(f"link '{name}': non-finite mass or inertia")
            continue
        if mass < 0 or mass > MAX_LINK_MASS:
            out.append(f"link '{name}': mass {mass:g} kg is outside [0, {MAX_LINK_MASS:g}] kg")
            continue
        if mass == 0:
            if movable:
                out.append(f"link '{name}' moves on joint type {parent_joint[name]} but has zero mass")
            continue
        tensor = np.array(
            [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
        )
        moments = np.linalg.eigvalsh(tensor)
        if moments[0] <= 0:
            out.append(
                f"link '{name}': inertia is not positive definite (principal moments {moments.round(6).tolist()})"
            )
        elif moments[0] + moments[1] < moments[2] * (1 - 1e-6):
            out.append(
                f"link '{name}': principal moments {moments.round(6).tolist()} break the triangle inequality "
                "(no rigid body has them)"
            )
        elif math.sqrt(moments[2] / mass) > MAX_GYRATION:
            out.append(
                f"link '{name}': {mass:g} kg with {moments[2]:.3g} kg m^2 is a radius of gyration of "
                f"{math.sqrt(moments[2] / mass):.2f} m (above {MAX_GYRATION} m): a placeholder inertia?"
            )
    return out


def folded_finding(platform: Platform) -> str | None:
    """Why the ``folded`` configuration does not do its job (be in self-collision), or None."""
    if "folded" not in platform.config.arm.configurations:
        return None
    rep = platform.collision().check(platform.configuration("folded"))
    if rep.self_pairs:
        return None
    return (
        "configuration 'folded' is not in self-collision: the tests that check the collision model with it would "
        "check nothing; choose one where two links overlap (qdgrasp platform validate NAME --report shows it)"
    )


def findings(platform: Platform) -> list[str]:
    """Everything ``platform validate`` flags on a platform that loads."""
    out = inertia_findings(ET.parse(platform.description.urdf_path).getroot())
    folded = folded_finding(platform)
    return [*out, *([folded] if folded else [])]


@dataclass
class KinematicsReport:
    platform: str
    dof: int
    tcp_home: np.ndarray
    ik_success: float
    ik_median_ms: float
    ik_targets: int
    home_collision: str
    folded_collision: str | None

    def lines(self) -> list[str]:
        x, y, z = self.tcp_home
        out = [
            f"  {self.dof} arm joints; TCP at home: ({x:+.3f}, {y:+.3f}, {z:+.3f}) m",
            f"  IK on {self.ik_targets} random reachable targets: {100 * self.ik_success:.1f}% solved, "
            f"median {self.ik_median_ms:.3f} ms per solve",
            f"  collision at home (with table): {self.home_collision}",
        ]
        if self.folded_collision is not None:
            out.append(f"  collision at 'folded': {self.folded_collision}")
        return out


def kinematics_report(platform: Platform, targets: int = 200, seed: int = 0) -> KinematicsReport:
    kin = platform.kinematics()
    rng = np.random.default_rng(seed)
    T = kin.fk(rng.uniform(kin.lower, kin.upper, (targets, kin.n)))
    kin.ik(T[0])  # first call may compile the kernels
    times, ok = [], []
    for Ti in T:
        t0 = time.perf_counter()
        ok.append(kin.ik(Ti).success)
        times.append(time.perf_counter() - t0)
    checker = platform.collision()
    checker.add_table(0.0)
    folded = None
    if "folded" in platform.config.arm.configurations:
        rep = checker.check(platform.configuration("folded"))
        folded = f"{len(rep.self_pairs)} self-colliding pair(s)" if rep.self_pairs else "NO self-collision"
    return KinematicsReport(
        platform.name,
        kin.n,
        kin.fk(platform.home)[:3, 3],
        float(np.mean(ok)),
        float(np.median(times) * 1e3),
        targets,
        checker.check(platform.home).reason,
        folded,
    )
