"""Can a face be trained: how many of another face's grasps work at once on it (the seeds ``train --seed-from``
starts from), and whether top-down grasps at the object's centre can hold it there (faces the gripper cannot span).

Seeds: each genome of ``--seeds`` (a repertoire of the object) evaluated with the object resting on ``--face``.
Centre grid (``--grid``): top-down TCPs above the object's centre, 12 yaws x 3 depths below its top, every synergy.

    python bench/face_seeds.py --platform fr3 --object mug --face 1 --seeds platforms/fr3/repertoires/mug.npz
    python bench/face_seeds.py --platform fr3 --object pudding_box --face 0 --grid [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter

import numpy as np
from scipy.spatial.transform import Rotation

from qdgrasp.skills.grasp.repertoire import Repertoire
from qdgrasp.skills.grasp.train.evaluate import Evaluator
from qdgrasp.skills.grasp.train.genome import TOP_DOWN


def centre_grid(ev: Evaluator) -> list[np.ndarray]:
    """Genomes of top-down grasps above the object's centre (its oriented box's), at 0, 1.5 and 3 cm below its top."""
    R_WO = ev.T_W_Osim[:3, :3]
    top = float((ev.obj.mesh.vertices @ R_WO.T)[:, 2].max())
    centre_W = R_WO @ ev.obj.mesh.bounding_box_oriented.centroid
    genomes = []
    for synergy in ev.space.synergies:
        for yaw in np.radians(np.arange(0, 180, 15)):
            for dz in (0.0, -0.015, -0.03):
                P = np.eye(4)
                P[:3, :3] = R_WO.T @ Rotation.from_euler("z", yaw).as_matrix() @ TOP_DOWN
                P[:3, 3] = R_WO.T @ np.array([centre_W[0], centre_W[1], top + dz])
                genomes.append(ev.space.encode(P, synergy=synergy))
    return genomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--platform", default="fr3")
    ap.add_argument("--object", default="mug")
    ap.add_argument("--face", type=int, required=True)
    ap.add_argument("--seeds", help="a repertoire file of the object whose genomes are tried")
    ap.add_argument("--grid", action="store_true", help="top-down grasps at the object's centre instead")
    ap.add_argument("--out")
    args = ap.parse_args()
    ev = Evaluator(args.platform, args.object, face=args.face)
    try:
        genomes = centre_grid(ev) if args.grid else [t.genome for t in Repertoire.load(args.seeds).trajectories]
        c0, reasons = time.process_time(), Counter()
        for g in genomes:
            reasons[ev.evaluate(g).reason] += 1
    finally:
        ev.close()
    result = {
        "platform": args.platform,
        "object": args.object,
        "face": args.face,
        "tried": "centre grid" if args.grid else args.seeds,
        "genomes": len(genomes),
        "succeeded": reasons.get("success", 0),
        "reasons": dict(reasons),
        "cpu_s": time.process_time() - c0,
        "load": os.getloadavg(),
    }
    print(json.dumps(result))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
