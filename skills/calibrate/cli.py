"""``qdgrasp calibrate``: hand-eye calibration of a platform's world-fixed camera, in simulation."""

from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path


def _calibrate(args) -> int:
    from qdgrasp.platforms import load_platform
    from qdgrasp.skills.calibrate.run import calibrate_in_sim, save, write_result

    platform = load_platform(args.platform)
    calibration = calibrate_in_sim(platform, args.camera, views=args.views, seed=args.seed, progress=print)
    print(calibration.summary())
    for line in calibration.skipped:
        print(f"  skipped {line}")
    folder = Path(args.out) / f"{platform.name}_{args.camera}_{datetime.now():%Y%m%d_%H%M%S}"
    print(f"views and result: {save(calibration, folder)}")
    if args.write:
        print(f"wrote cameras.{args.camera}.T_W_C in {write_result(platform, calibration)}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="hand-eye calibration of a world-fixed camera from a ChArUco board carried by the arm (simulation)",
        description=(
            "Moves the arm through collision-free poses that show a ChArUco board on its flange to the camera, pairs "
            "each arm pose with the board pose seen, and solves for the camera's pose T_W_C. This command runs the "
            "procedure in simulation, where the camera's configured pose is the truth the result is compared with."
        ),
    )
    cal.add_argument("--platform", required=True)
    cal.add_argument("--camera", required=True, help="one of the platform's cameras")
    cal.add_argument("--views", type=int, default=15, help="arm poses (at least 8 recommended)")
    cal.add_argument("--seed", type=int, default=0)
    cal.add_argument("--out", default="runs/calibrate", help="folder for the views and the result")
    cal.add_argument("--write", action="store_true", help="write the result into the platform's platform.yaml")
    cal.set_defaults(func=_calibrate)
