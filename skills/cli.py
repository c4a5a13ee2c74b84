"""The ``qdgrasp`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from qdgrasp.errors import QDGraspError


def _platform_list(args) -> int:
    from qdgrasp.platforms import discover, load_platform

    found = discover()
    if not found:
        print("no platforms found")
        return 0
    print(f"{'name':<14}{'dof':>4}  {'gripper':<9}{'ik':<11}description")
    status = 0
    for name, folder in sorted(found.items()):
        try:
            p = load_platform(folder)
            print(f"{name:<14}{p.n_arm:>4}  {p.config.gripper.kind:<9}{p.config.ik.backend:<11}{p.config.description}")
        except QDGraspError as exc:
            print(f"{name:<14}   !  INVALID: {exc}")
            status = 1
    return status


def _platform_show(args) -> int:
    from qdgrasp.platforms import load_platform

    p = load_platform(args.name)
    c = p.config
    print(f"{p.name}: {c.description}\n  folder: {p.folder}\n  description: {p.description.urdf_path}")
    print(f"  base pose T_W_B xyz: {c.robot.base_pose.xyz}\n  TCP: {c.arm.tcp.link} + {c.arm.tcp.offset.xyz}")
    print("  arm joints (lower, upper rad | velocity rad/s | acceleration rad/s^2):")
    lim = p.limits
    for i, j in enumerate(p.arm_joints):
        print(
            f"    {j:<22}[{lim.lower[i]:+8.4f}, {lim.upper[i]:+8.4f}] | {lim.velocity[i]:6.3f} | "
            f"{lim.acceleration[i]:6.2f}"
        )
    for name, q in c.arm.configurations.items():
        print(f"  configuration {name}: {q}")
    print(f"  IK backend: {c.ik.backend}")
    g = p.gripper
    print(f"  gripper ({g.kind}): actuated {g.actuated}; mimic {sorted(g.mimics)}")
    for syn in g.synergy_names:
        print(
            f"    synergy {syn}: preshape {g.actuated_targets(syn, 'preshape')} -> close "
            f"{g.actuated_targets(syn, 'close')}"
        )
    print(f"  driver: {c.driver.class_}")
    for name, t in c.driver.transports.items():
        print(f"    {name}: {t.model_dump(exclude_none=True)}")
    for name, cam in c.cameras.items():
        print(f"  camera {name}: {cam.width}x{cam.height} fx={cam.fx} fy={cam.fy}, at {cam.T_W_C.xyz}")
    return 0


def _platform_validate(args) -> int:
    from qdgrasp.platforms import discover, load_platform
    from qdgrasp.platforms.report import kinematics_report

    names = [args.name] if args.name else sorted(discover())
    failed = 0
    for name in names:
        try:
            p = load_platform(name)
        except QDGraspError as exc:
            print(f"{name}: INVALID\n  {exc}")
            failed += 1
            continue
        print(f"{p.name}: valid ({p.folder / 'platform.yaml'})")
        if args.report:
            for line in kinematics_report(p, targets=args.targets).lines():
                print(line)
    print(f"{len(names) - failed} valid, {failed} invalid")
    return 1 if failed else 0


def _platform_new(args) -> int:
    from qdgrasp.platforms.scaffold import new_platform

    dest = new_platform(args.name, args.source, Path(args.dir) if args.dir else None)
    print(
        f"created {dest} (from {args.source}); it validates.\n"
        f"next: edit {dest / 'platform.yaml'} and {dest / 'driver.py'}, then "
        f"`qdgrasp platform validate {args.name} --report`"
    )
    return 0


def _platform_schema(args) -> int:
    from qdgrasp.platforms.config import PlatformConfig

    text = json.dumps(PlatformConfig.model_json_schema(by_alias=True), indent=2) + "\n"
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def _sim_server(args) -> int:
    from qdgrasp.platforms import load_platform
    from qdgrasp.sim.server import serve

    platform = load_platform(args.platform).with_endpoints(args.lcm_url, args.can_channel, args.can_interface)
    serve(platform, gui=args.gui, seed=args.seed, duration=args.duration)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qdgrasp", description="Plug-and-play vision-based grasping.")
    sub = parser.add_subparsers(dest="command", required=True)
    plat = sub.add_parser("platform", help="list, inspect, validate and create robot platforms")
    psub = plat.add_subparsers(dest="action", required=True)
    psub.add_parser("list", help="every discovered platform").set_defaults(func=_platform_list)
    show = psub.add_parser("show", help="one platform in detail")
    show.add_argument("name")
    show.set_defaults(func=_platform_show)
    val = psub.add_parser("validate", help="validate one or every platform")
    val.add_argument("name", nargs="?")
    val.add_argument("--report", action="store_true", help="also print a kinematics and collision report")
    val.add_argument("--targets", type=int, default=200, help="random IK targets for the report")
    val.set_defaults(func=_platform_validate)
    new = psub.add_parser("new", help="create a platform folder from the template or another platform")
    new.add_argument("name")
    new.add_argument("--from", dest="source", default="template", help="template (default) or a platform name")
    new.add_argument("--dir", help="parent folder (default: first QDGRASP_PLATFORM_PATH entry, else platforms/)")
    new.set_defaults(func=_platform_new)
    schema = psub.add_parser("schema", help="the JSON Schema of platform.yaml")
    schema.add_argument("--out", help="write to this file instead of stdout")
    schema.set_defaults(func=_platform_schema)
    srv = sub.add_parser("sim-server", help="a simulated robot speaking the platform's real wire protocols")
    srv.add_argument("--platform", required=True)
    srv.add_argument("--gui", action="store_true")
    srv.add_argument("--seed", type=int, default=0)
    srv.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    srv.add_argument("--lcm-url", help="override the platform's LCM URL (e.g. another udpm port)")
    srv.add_argument("--can-channel", help="override the platform's CAN channel")
    srv.add_argument("--can-interface", help="override the platform's python-can interface")
    srv.set_defaults(func=_sim_server)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except QDGraspError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
