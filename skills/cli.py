"""The ``qdgrasp`` command line.

Each command imports what it needs inside its function: ``--help`` and the tree commands do not pay for torch,
OMPL or pybullet (tests/test_cli.py checks it).
"""

from __future__ import annotations

import argparse
import json
import os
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
    print(f"  driver: {c.driver.class_}" + (f" options {c.driver.options}" if c.driver.options else ""))
    for name, t in c.driver.transports.items():
        print(f"    {name}: {t.model_dump(exclude_none=True)}")
    for name, cam in c.cameras.items():
        at = cam.T_W_C.xyz if cam.T_W_C else f"{cam.T_L_C.xyz} on link {cam.link}"
        print(f"  camera {name}: {cam.width}x{cam.height} fx={cam.fx} fy={cam.fy}, at {at}")
    print(f"  training: object at {c.training.object_xy}, yaw {c.training.object_yaw}")
    return 0


def _platform_validate(args) -> int:
    from qdgrasp.platforms import discover, load_platform
    from qdgrasp.platforms.report import findings, kinematics_report

    names = [args.name] if args.name else sorted(discover())
    failed = 0
    for name in names:
        try:
            p = load_platform(name)
        except QDGraspError as exc:
            print(f"{name}: INVALID\n  {exc}")
            failed += 1
            continue
        problems = findings(p)
        if problems:
            print(f"{p.name}: INVALID ({p.folder / 'platform.yaml'} loads, but)")
            print("\n".join(f"  {line}" for line in problems))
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


def _shipped(path: Path) -> str | None:
    """The platform whose folder holds ``path`` (a shipped file: repertoires, descriptions), else None."""
    from qdgrasp.platforms import discover

    resolved = path.resolve()
    return next((name for name, folder in discover().items() if resolved.is_relative_to(folder)), None)


def _writable(path: Path, force: bool) -> Path:
    """``path``, unless writing it would overwrite a file a platform ships and ``--force`` was not given."""
    owner = _shipped(path) if path.exists() else None
    if owner and not force:
        raise QDGraspError(f"{path} ships with platform '{owner}': pass --force to overwrite it, or --out another file")
    return path


def _train(args) -> int:
    from qdgrasp.platforms import load_platform
    from qdgrasp.skills.grasp.train.build import build_repertoire
    from qdgrasp.skills.grasp.train.search import TrainConfig, print_progress, train

    platform = load_platform(args.platform)
    stem = args.object if args.face is None else f"{args.object}@{args.face}"
    out = Path(args.out) if args.out else Path("runs") / "repertoires" / platform.name / f"{stem}.npz"
    _writable(out, args.force)  # before hours of search, not after
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = TrainConfig(
        args.platform,
        args.object,
        args.budget,
        args.algorithm,
        seed=args.seed,
        workers=args.workers,
        cluster=args.cluster,
        checkpoint=args.checkpoint or str(out.with_suffix(".ckpt")),
        checkpoint_every=args.checkpoint_every,
        cell_size=args.cell_size,
        target_cells=args.target_cells,
        stance=args.stance,
        init=args.init,
        encoding=args.encoding,
        object_xy=args.object_xy,
        object_yaw=args.object_yaw,
        face=args.face,
        seed_from=args.seed_from,
    )
    result = train(cfg, resume=args.resume, progress=print_progress)
    print(file=sys.stderr)
    rep, stats = build_repertoire(result, args.robustness, progress=print_progress, workers=args.workers)
    print(file=sys.stderr)
    if not len(rep):
        raise QDGraspError(
            f"{platform.name}/{args.object}: no grasp succeeded (and replayed) in {result.evaluations} evaluations; "
            "nothing written: raise --budget, try --init topdown, or --seed-from another face's repertoire"
        )
    rep.save(_writable(out, args.force))
    Path(cfg.checkpoint).unlink(missing_ok=True)
    print(
        f"{out}: {stats['kept']} verified trajectories ({stats['dropped']} dropped on replay) from "
        f"{result.evaluations} evaluations in {result.history[-1][3]:.0f} s"
    )
    shipped = platform.folder / "repertoires" / f"{stem}.npz"
    if out.resolve() != shipped.resolve():
        print(f"missions use {shipped}: copy it there, or train with --out {shipped} (--force replaces one)")
    return 0


def _repertoire_show(args) -> int:
    import numpy as np

    from qdgrasp.objects.faces import stable_faces
    from qdgrasp.skills.grasp.repertoire import Repertoire

    rep = Repertoire.load(args.file)
    q = np.array([t.quality for t in rep]) if len(rep) else np.zeros(1)
    rob = np.array([t.robustness for t in rep]) if len(rep) else np.full(1, np.nan)
    cells = rep.cells()
    print(f"{args.file}: platform {rep.platform}, object {rep.object}, {len(rep)} trajectories in {len(cells)} cells")
    print(
        f"  made by {rep.meta.get('algorithm')} with {rep.meta.get('evaluations')} evaluations "
        f"({rep.meta.get('encoding', 'compact')} genome, seed {rep.meta.get('seed')}), {rep.meta.get('created')}"
    )
    print(f"  quality: min {q.min():.3f}, median {np.median(q):.3f}, max {q.max():.3f}")
    faces = stable_faces(rep.object)
    f = faces[rep.face]
    print(
        f"  face {rep.face} of {len(faces)} (support normal {np.round(f.normal, 2).tolist()} in the object frame, "
        f"probability {f.probability:.2f}); the object's faces: qdgrasp repertoire faces {rep.object}"
    )
    if np.isfinite(rob).any():
        lo, _ = rep.robustness_interval()
        each = np.asarray(rep.meta.get("robustness_trials_each") or [0])
        more = each[each > each.min()]
        confirmed = f", {len(more)} best confirmed with {more.max() - each.min()} more" if len(more) else ""
        hist = np.histogram(rob[np.isfinite(rob)], bins=[0, 0.5, 0.8, 0.9, 1.0 - 1e-9, 1.0])[0]
        print(
            f"  robustness ({rep.meta.get('robustness_trials')} randomised replays each{confirmed}): "
            f"min {np.nanmin(rob):.2f}, median {np.nanmedian(rob):.2f}, mean {np.nanmean(rob):.2f}; "
            f"Wilson 95 % lower bound median {np.nanmedian(lo):.2f}"
        )
        print(
            f"  robustness distribution: <0.5: {hist[0]}, 0.5-0.8: {hist[1]}, 0.8-0.9: {hist[2]}, "
            f"0.9-<1: {hist[3]}, 1.0: {hist[4]}"
        )
        rnd = rep.meta.get("robustness_randomisation") or {}
        along_filter = rep.meta.get("robustness_execution") == "filter path"
        how = "executed along the filter's path" if along_filter else "IK re-solved from home"
        print(
            f"  robustness trials: the object moved up to {100 * rnd.get('shift_m', float('nan')):.0f} cm and "
            f"{rnd.get('shift_deg', float('nan')):.0f} deg, {how} "
            f"(scored {rep.meta.get('robustness_scored', '?')})"
        )
    else:
        print(f"  robustness: not measured (qdgrasp repertoire score {args.file})")
    for syn in rep.synergies:
        print(f"  synergy {syn}: {sum(t.synergy == syn for t in rep)}")
    lengths = [len(t.tcp_poses) for t in rep]
    if lengths:
        print(f"  poses per trajectory: {min(lengths)}..{max(lengths)}")
    print(f"  T_W_Osim translation: {np.round(rep.T_W_Osim[:3, 3], 4).tolist()}")
    return 0


def _repertoire_faces(args) -> int:
    import numpy as np

    from qdgrasp.objects import load_object
    from qdgrasp.objects.faces import stable_faces
    from qdgrasp.platforms import discover, load_platform
    from qdgrasp.skills.grasp.repertoire import Repertoire, repertoire_files

    obj = load_object(args.object)
    names = [args.platform] if args.platform else sorted(discover())
    covered: dict[int, list[str]] = {}
    for name in names:
        for path in repertoire_files(load_platform(name), obj.name):
            covered.setdefault(Repertoire.load(path).face, []).append(f"{name}:{path.name}")
    print(f"{obj.name}: stable faces (probability >= 5 %, up to its symmetry), support normal in the object frame")
    for f in stable_faces(obj):
        print(
            f"  face {f.index}: normal {np.round(f.normal, 2).tolist()}, probability {f.probability:.2f}; "
            f"repertoires: {', '.join(covered.get(f.index, [])) or 'none'}"
        )
    return 0


def _repertoire_verify(args) -> int:
    from qdgrasp.skills.grasp.repertoire import Repertoire
    from qdgrasp.skills.grasp.train.build import verify_repertoire
    from qdgrasp.skills.grasp.train.search import print_progress

    rep = Repertoire.load(args.file)
    kept, failed = verify_repertoire(rep, progress=print_progress)
    print(file=sys.stderr)
    print(f"{args.file}: {len(kept)}/{len(rep)} trajectories replay successfully; failed: {failed or 'none'}")
    if args.write and failed:
        kept.save(args.file)
        print(f"wrote {args.file} without the {len(failed)} that failed ({len(kept.cells())} cells left)")
    return 0 if not failed or args.write else 1


def _repertoire_score(args) -> int:
    from qdgrasp.skills.grasp.repertoire import Repertoire
    from qdgrasp.skills.grasp.train.robustness import score_repertoire
    from qdgrasp.skills.grasp.train.search import print_progress

    rep = Repertoire.load(args.file)
    out = Path(args.out or args.file)
    _writable(out, args.force or out.resolve() == Path(args.file).resolve())  # rescoring in place is the point
    scored = score_repertoire(rep, args.trials, args.workers, args.seed, progress=print_progress, confirm=args.confirm)
    print(file=sys.stderr)
    scored.save(out)
    n = scored.meta["robustness_trials_each"]
    print(f"wrote {out}: robustness of {len(scored)} trajectories over {min(n)}-{max(n)} randomised executions each")
    return 0


def _repertoire_plot(args) -> int:
    from qdgrasp.skills.grasp.plot import plot_repertoire
    from qdgrasp.skills.grasp.repertoire import Repertoire

    rep = Repertoire.load(args.file)
    out = Path(args.out) if args.out else Path("runs") / "repertoires" / f"{rep.platform}_{rep.object}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    print(f"wrote {plot_repertoire(rep, str(_writable(out, args.force)))}")
    return 0


def _bench_adapt(args) -> int:
    from qdgrasp.platforms import available, first_platform, load_platform, with_repertoires
    from qdgrasp.skills.grasp.experiment import run_experiment
    from qdgrasp.skills.grasp.select import DEFAULT_STRATEGY
    from qdgrasp.skills.grasp.simcheck import parse_tolerance

    heights = tuple(float(h) for h in args.heights.split(","))
    if args.platform == "all":
        platforms = [p for p in available() if any((load_platform(p).folder / "repertoires").glob("*.npz"))]
    else:
        need = [] if args.objects == "shipped" else [o.split("@")[0] for o in args.objects.split(",")]
        platforms = [args.platform or first_platform(f"ships repertoires of {need}", with_repertoires(*need))]
    for name in platforms:
        folder = load_platform(name).folder / "repertoires"
        objects = (
            sorted(p.stem for p in folder.glob("*.npz") if "@" not in p.stem)
            if args.objects == "shipped"
            else args.objects.split(",")
        )
        out = Path(args.out) / name if len(platforms) > 1 else Path(args.out)
        run_experiment(
            name,
            objects,
            out,
            args.grid,
            args.trajectories,
            heights,
            args.execute,
            args.seed,
            strategy=args.strategy or DEFAULT_STRATEGY,
            sim_check=args.sim_check,
            estimate_error=parse_tolerance(args.estimate_error),
        )
        print(f"wrote {out}/adaptation.csv, adaptation.json and the heatmaps")
    return 0


def _bench_perception(args) -> int:
    from qdgrasp.platforms import first_platform, load_platform
    from qdgrasp.skills.bench.benchmark import run_benchmark

    name = args.platform or first_platform("has a camera", lambda p: bool(p.config.cameras))
    camera = args.camera or next(iter(load_platform(name).config.cameras), None)
    if camera is None:
        raise QDGraspError(f"platform '{name}' has no camera; pick one with --platform")
    s = run_benchmark(args.scenes, Path(args.out), name, camera, args.seed, args.track_frames)
    print(
        f"top-1 {s['top1']:.1%}, top-K {s['topk']:.1%}, median {s['runtime_median_s']:.2f} s per estimate "
        f"(PCA+ICP baseline top-1 {s['pca_icp']:.1%}; Open3D: "
        f"{'not installed' if s['open3d'] is None else format(s['open3d'], '.1%')})"
    )
    if s["tracking"]:
        t = s["tracking"]
        print(f"tracking: {t['rate_hz']:.0f} Hz, mean drift {t['mean_drift_mm']:.1f} mm over {t['frames']} frames")
    print(f"wrote {args.out}/summary.json, scenes.jsonl and perception.png")
    return 0


def _run(args) -> int:
    from qdgrasp.skills.mission.stop import StopRequest

    stop = StopRequest()  # first: a Ctrl-C or SIGTERM from here on stops the mission, even during the imports below
    stop.install()
    monitors = []
    try:
        from qdgrasp.skills.mission import Executive, load_mission

        mission, path = load_mission(args.mission)
        monitors = _monitors(args)  # --groot, --rerun: live views of the trees (qdgrasp.skills.monitor)
        executive = Executive(
            mission,
            path.stem,
            path=path,  # the executive checks the names (objects, camera, repertoires) by line before the world opens
            gui=args.gui,
            seed=args.seed,
            runs=args.runs,
            stop=stop,
            monitors=monitors,
        )
        report = executive.run()
    finally:
        for monitor in monitors:
            monitor.close()
        stop.restore()
    print()
    print(report.table())
    verdict = "mission succeeded" if report.ok else f"mission FAILED{f' ({report.stopped})' if report.stopped else ''}"
    print(
        f"\n{verdict} in {report.seconds:.1f} s; "
        f"logs, frames and plots in {report.run_dir} (qdgrasp replay {report.run_dir}/task1_ticks.jsonl)"
    )
    if report.signal:
        return 128 + report.signal  # the shell's convention for a process ended by a signal
    return 0 if report.ok else 1


def _monitors(args) -> list:
    monitors = []
    if args.rerun:
        from qdgrasp.skills.monitor.rrd import RerunRecorder

        monitors.append(RerunRecorder(args.rerun))
    if args.groot is not None:
        from qdgrasp.skills.monitor.groot2 import Groot2Publisher, parse_endpoint

        host, port = parse_endpoint(args.groot)
        monitors.append(Groot2Publisher(port=port, host=host))
        print(f"Groot2: connect its monitor to {host}:{monitors[-1].port} (and {monitors[-1].port + 1})")
    if args.monitor is not None:
        from qdgrasp.skills.monitor.web import WebMonitor, parse_endpoint

        host, port = parse_endpoint(args.monitor)
        monitors.append(WebMonitor(port=port, host=host, source=str(args.mission)))
        print(f"web monitor: {monitors[-1].url} (until the mission ends; then: qdgrasp monitor RUN_DIR)")
    return monitors


def _monitor(args) -> int:
    import time

    from qdgrasp.skills.monitor.web import Server, latest_run, load_run, parse_endpoint

    run = Path(args.run) if args.run else latest_run(Path(args.runs))
    host, port = parse_endpoint(args.port)
    server = Server(load_run(run), port, host)
    print(f"{run}: {server.url} (Ctrl-C to stop)", flush=True)
    try:
        time.sleep(args.duration or 1e9)  # Ctrl-C ends it
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


def _xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres (e.g. 0.5,0.1); found {text!r}") from None
    return x, y


def _bridge_ur_rtde(args) -> int:
    from qdgrasp.platforms.bridges import ur_rtde

    return ur_rtde.main(args.bridge_args, prog="qdgrasp bridge ur-rtde")


def build_parser() -> argparse.ArgumentParser:
    from qdgrasp.sim import process as sim_process  # light: the robot side's options; it serves on run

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
    sim_process.add_arguments(srv).set_defaults(func=sim_process.run)
    bridge = sub.add_parser("bridge", help="a real controller behind the platform's wire protocol (robot side)")
    kinds = bridge.add_subparsers(dest="bridge", required=True)
    # its options are parsed by the bridge itself (prefix '+': every '-' argument is passed on), so that building
    # this parser does not import the platforms package
    ur = kinds.add_parser(
        "ur-rtde",
        help="the 'joint' LCM protocol to a Universal Robots controller (RTDE servoJ)",
        add_help=False,
        prefix_chars="+",
    )
    ur.add_argument("bridge_args", nargs="*")
    ur.set_defaults(func=_bridge_ur_rtde)

    tr = sub.add_parser("train", help="generate a grasp repertoire by Quality-Diversity search in simulation")
    tr.add_argument("--platform", required=True)
    tr.add_argument("--object", required=True)
    tr.add_argument("--budget", type=int, default=20000, help="evaluations")
    tr.add_argument("--algorithm", default="me-scs", choices=["me-scs", "me-rand", "random"])
    tr.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    tr.add_argument("--cluster", help="run on Ray: 'auto', 'ray://HOST:PORT', or 'local' (a local Ray instance)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--cell-size", type=float, default=0.01, help="descriptor grid cell (m)")
    tr.add_argument(
        "--stance",
        default="mesh",
        choices=["mesh", "edge"],
        help="how the object rests at O_sim: its mesh's up axis, or a flat object on its long edge",
    )
    tr.add_argument(
        "--init",
        default="random",
        choices=["random", "topdown"],
        help="first population: random (as published) or top-down orientations (narrow objects)",
    )
    tr.add_argument(
        "--encoding",
        default="compact",
        choices=["compact", "published"],
        help="genome: compact (non-redundant, one orientation) or published (18 genes, 3 Euler angles per via-point)",
    )
    tr.add_argument(
        "--object-xy",
        type=_xy,
        help="X,Y (m): where the object rests while training (default: the platform's training.object_xy)",
    )
    tr.add_argument("--object-yaw", type=float, help="rad: its yaw (default: the platform's training.object_yaw)")
    tr.add_argument(
        "--face",
        type=int,
        help="the stable face the object rests on (qdgrasp repertoire faces OBJECT); overrides --stance",
    )
    tr.add_argument(
        "--seed-from",
        metavar="FILE",
        help="a repertoire of the same object (another face's) whose genomes are the first population",
    )
    tr.add_argument("--target-cells", type=int, help="stop early once this many successful cells are filled")
    tr.add_argument(
        "--robustness",
        type=int,
        default=0,
        help="randomised replays per kept trajectory, as repertoire score (0: skip)",
    )
    tr.add_argument("--out", help="repertoire file (default: runs/repertoires/PLATFORM/OBJECT.npz)")
    tr.add_argument("--force", action="store_true", help="overwrite a repertoire a platform ships")
    tr.add_argument("--checkpoint", help="checkpoint file (default: next to --out)")
    tr.add_argument("--checkpoint-every", type=int, default=1000, help="evaluations between checkpoints")
    tr.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    tr.set_defaults(func=_train)

    rep = sub.add_parser("repertoire", help="inspect repertoire files")
    rsub = rep.add_subparsers(dest="action", required=True)
    show = rsub.add_parser("show", help="counts, quality spread, coverage")
    show.add_argument("file")
    show.set_defaults(func=_repertoire_show)
    faces = rsub.add_parser("faces", help="an object's stable resting faces and the repertoires that cover them")
    faces.add_argument("object")
    faces.add_argument("--platform", help="only this platform's repertoires (default: every platform's)")
    faces.set_defaults(func=_repertoire_faces)
    verify = rsub.add_parser("verify", help="replay every trajectory in a fresh simulation at O_sim")
    verify.add_argument("file")
    verify.add_argument("--write", action="store_true", help="drop the trajectories that fail, in place")
    verify.set_defaults(func=_repertoire_verify)
    score = rsub.add_parser("score", help="robustness: each trajectory replayed under domain randomisation")
    score.add_argument("file")
    score.add_argument(
        "--trials", type=int, default=10, help="randomised executions per trajectory (0: keep the scores)"
    )
    score.add_argument(
        "--confirm", type=int, default=10, help="more executions for the best 20 %% (those `robust` runs first)"
    )
    score.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    score.add_argument("--seed", type=int, default=0)
    score.add_argument("--out", help="write here instead of in place")
    score.add_argument("--force", action="store_true", help="overwrite a repertoire a platform ships (--out)")
    score.set_defaults(func=_repertoire_score)
    plot = rsub.add_parser("plot", help="archive heatmaps and a 3-D view of the grasps (PNG)")
    plot.add_argument("file")
    plot.add_argument("--out", help="PNG file (default: runs/repertoires/PLATFORM_OBJECT.png)")
    plot.add_argument("--force", action="store_true", help="overwrite a file a platform ships")
    plot.set_defaults(func=_repertoire_plot)

    bench = sub.add_parser("bench", help="the paper's experiments")
    bsub = bench.add_subparsers(dest="experiment", required=True)
    ad = bsub.add_parser("adapt", help="the paper's adaptation heatmaps and an execution check")
    ad.add_argument(
        "--platform", help="'all': every platform that ships repertoires; default: the first with the objects'"
    )
    ad.add_argument(
        "--objects",
        default="mug,power_drill,pudding_box",
        help="names (NAME@FACE: on that resting face), or 'shipped': every one shipped",
    )
    ad.add_argument("--out", default="runs/bench_adapt")
    ad.add_argument("--grid", type=int, default=50, help="positions per axis (the rotation grid uses half)")
    ad.add_argument("--trajectories", type=int, default=5)
    ad.add_argument("--heights", default="0,0.2,0.4")
    ad.add_argument("--execute", type=int, default=20, help="feasible adapted grasps executed in simulation")
    ad.add_argument(
        "--strategy",
        choices=["quality", "robust", "diverse"],
        help="which feasible one to execute (default: the selection's default, skills/grasp/select.py)",
    )
    ad.add_argument(
        "--sim-check",
        type=int,
        default=0,
        metavar="TOP",
        help="check the first TOP candidates in a physics copy first, as a simulation world's mission does (0: off)",
    )
    ad.add_argument(
        "--estimate-error",
        default="5,5",
        metavar="MM,DEG",
        help="how far off the truth the sim check's object is (a pose estimate's error), in a random direction",
    )
    ad.add_argument("--seed", type=int, default=0)
    ad.set_defaults(func=_bench_adapt)
    pe = bsub.add_parser("perception", help="pose estimation and tracking on synthetic RGB-D scenes")
    pe.add_argument("--scenes", type=int, default=200)
    pe.add_argument("--out", default="runs/bench_perception")
    pe.add_argument("--platform", help="whose camera model the scenes use (default: the first one with a camera)")
    pe.add_argument("--camera", default=None, help="camera of that platform (default: its first)")
    pe.add_argument("--track-frames", type=int, default=300, help="frames of the tracking run (0: none)")
    pe.add_argument("--seed", type=int, default=0)
    pe.set_defaults(func=_bench_perception)

    run = sub.add_parser("run", help="run a mission: skill trees on a simulated or real robot")
    run.add_argument("mission", help="mission file, or the name of one in missions/ (demo)")
    run.add_argument("--gui", action="store_true", help="show the simulation (real time)")
    run.add_argument("--seed", type=int, default=0, help="random object poses, sensor noise")
    run.add_argument("--runs", default="runs", help="folder for the run's logs and artefacts")
    run.add_argument(
        "--groot",
        nargs="?",
        const="1667",
        metavar="[HOST:]PORT",
        help="serve the running tree to Groot2's live monitor (default 127.0.0.1:1667; needs qdgrasp[monitor])",
    )
    run.add_argument("--rerun", metavar="OUT.rrd", help="record the run for the Rerun viewer (needs qdgrasp[rerun])")
    run.add_argument(
        "--monitor",
        nargs="?",
        const="8765",
        metavar="[HOST:]PORT",
        help="serve the web monitor while the mission runs (default 127.0.0.1:8765; 0: a free port)",
    )
    run.set_defaults(func=_run)

    mon = sub.add_parser("monitor", help="the web monitor of a finished run (tree, camera, trajectories, report)")
    mon.add_argument("run", nargs="?", help="run folder or taskN_ticks.jsonl (default: the newest under --runs)")
    mon.add_argument("--port", default="8765", metavar="[HOST:]PORT", help="default 127.0.0.1:8765 (0: a free port)")
    mon.add_argument("--runs", default="runs", help="where to look for the newest run")
    mon.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    mon.set_defaults(func=_monitor)

    from qdgrasp.skills.calibrate.cli import add_commands as add_calibrate
    from qdgrasp.skills.tree.cli import add_commands

    add_commands(sub)
    add_calibrate(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except QDGraspError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `qdgrasp ... | head`: the reader left; not an error of ours (Python docs' recipe)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
