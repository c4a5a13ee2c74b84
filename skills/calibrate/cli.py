"""``qdgrasp calibrate``: hand-eye calibration of a platform's camera, in simulation: a world-fixed camera from a
board on the flange (eye-to-hand), a wrist camera from a board on the table (eye-in-hand)."""

from __future__ import annotations

import argparse
from datetime import datetime
from pathlib import Path


def _calibrate(args) -> int:
    from qdgrasp.platforms import load_platform
    from qdgrasp.skills.calibrate.run import calibrate_in_sim, camera_config, save, write_result
    from qdgrasp.skills.calibrate.wrist import calibrate_wrist_in_sim

    platform = load_platform(args.platform)
    solve = calibrate_wrist_in_sim if camera_config(platform, args.camera).on_link else calibrate_in_sim
    calibration = solve(platform, args.camera, views=args.views, seed=args.seed, progress=print)
    print(calibration.summary())
    for line in calibration.skipped:
        print(f"  skipped {line}")
    folder = Path(args.out) / f"{platform.name}_{args.camera}_{datetime.now():%Y%m%d_%H%M%S}"
    print(f"views and result: {save(calibration, folder)}")
    if args.write:
        print(f"wrote cameras.{args.camera}.{calibration.key} in {write_result(platform, calibration)}")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser(
        "calibrate",
        help="hand-eye calibration of a camera: world-fixed (board on the flange) or on the wrist (board on the "
        "table), in simulation",
        description=(
            "A world-fixed camera (T_W_C): the arm shows a ChArUco board on its flange to the camera from "
            "collision-free poses, and the camera's pose T_W_C is solved for. A wrist camera (link and T_L_C): the arm "
            "moves the camera through collision-free views looking down at a board lying on the table, and the "
            "camera's pose on its link T_L_C is solved for (the board's pose comes with it). This command runs the "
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
