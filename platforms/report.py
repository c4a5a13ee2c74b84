"""A short health report of a platform: what `qdgrasp platform validate --report` prints.

FK at home, IK success and timing on random reachable targets, and the collision model's verdict at home, so a
newcomer sees at once that the kinematic and collision models of a new platform behave.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from qdgrasp.platforms.platform import Platform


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
