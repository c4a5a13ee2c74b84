"""The sim-server's camera stream: frames/s, latency from capture to receipt (p50/p99) and loss of drake image arrays
on LCM, per platform camera, beside the baseline in the same run: the same camera rendered in-process (what a
``world: sim`` mission reads, with no transport at all).

    python bench/camera_stream.py [--seconds 20] [--rate 30] [--moving] [--out FILE.json]

``--rate`` is the requested ceiling; the CPU renderer sets the real rate. ``--moving``: the arm moves back and forth
through its own driver meanwhile, so that every frame is drawn anew (a still scene is drawn once and re-sent with
fresh depth noise). Each row also says what the camera process did (arrays sent, dropped as stale, drawings) and
the CPU it used per frame received: the measure that the machine's load does not change. Run it with another
checkout's interpreter (``/other/.venv/bin/python bench/camera_stream.py``) for that checkout's camera process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import re
import threading
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms import available, load_platform
from qdgrasp.platforms.trajectory import JointTrajectory, TrajectoryError
from qdgrasp.platforms.transports.images import channel, image_url
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_image_array
from qdgrasp.platforms.transports.network import with_receive_buffer
from qdgrasp.sim.process import SimServerProcess, private_endpoints
from qdgrasp.sim.world import World


def in_process(platform, camera: str, n: int = 10) -> float:
    """Seconds per frame of the same camera rendered in this process (noise included)."""
    with World(platform) as world:
        world.render(camera)
        t = time.perf_counter()
        for _ in range(n):
            world.render(camera)
        return (time.perf_counter() - t) / n


def _move(platform, stop: threading.Event) -> None:
    """The arm back and forth (two joints, 0.4 rad) through its own driver until ``stop``."""
    driver = platform.driver_class()(platform)
    driver.connect()
    try:
        lim = platform.limits
        home = driver.read_state().q
        away = np.clip(home + np.r_[0.4, -0.2, np.zeros(platform.n_arm - 2)], lim.lower + 0.05, lim.upper - 0.05)
        goal = away
        while not stop.is_set():
            try:
                q = driver.read_state().q
                driver.execute(JointTrajectory.linear(q, goal, lim.velocity, lim.acceleration, scale=0.3))
            except (DriverError, TrajectoryError) as exc:  # a stalled robot side: the motion aborted, try the next
                print(f"  (motion aborted: {exc})", flush=True)
                stop.wait(0.5)
            goal = home if goal is away else away
    finally:
        driver.close()


def _cpu(pid: int | None) -> float:
    """CPU seconds a process has used (0 where it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stream(platform, camera: str, seconds: float, rate: float, moving: bool = False) -> dict:
    endpoints = private_endpoints(platform)
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.05]
    server = SimServerProcess(endpoints, objects={"mug": T}, cameras=[camera], camera_rate=rate).start()
    records = []
    bus = LcmBus(with_receive_buffer(image_url(endpoints)))
    bus.subscribe(
        channel(camera), lcmt_image_array, lambda m: records.append((time.time(), m.header.utime / 1e6, m.header.seq))
    )
    bus.start()
    stop = threading.Event()
    mover = threading.Thread(target=_move, args=(endpoints, stop), daemon=True) if moving else None
    children = Path(f"/proc/{server.pid}/task/{server.pid}/children").read_text().split()
    child = int(children[0]) if children else None  # the camera process
    cpu = _cpu(child)
    try:
        if mover:
            mover.start()
        time.sleep(seconds)
        cpu = _cpu(child) - cpu
    finally:
        stop.set()
        if mover:
            mover.join(timeout=60)
        bus.close()
        said = server.stop()
    m = re.search(r"(\d+) image arrays sent, (\d+) dropped as stale, (\d+) drawings", said)
    camera_process = dict(zip(("sent", "dropped", "drawings"), map(int, m.groups()), strict=True)) if m else {}
    if len(records) < 2:
        return {"received": len(records), "camera_process": camera_process}
    receipt, stamp, seq = map(np.array, zip(*records, strict=True))
    latency = receipt - stamp
    expected = seq.max() - seq.min() + 1
    return {
        "received": len(records),
        "fps": (len(records) - 1) / (receipt[-1] - receipt[0]),
        "latency_p50_ms": 1e3 * float(np.percentile(latency, 50)),
        "latency_p99_ms": 1e3 * float(np.percentile(latency, 99)),
        "loss": float(1 - len(records) / expected),
        "rejected": int(sum(bus.rejected.values())),
        "age_max_ms": 1e3 * float(latency.max()),
        "camera_cpu_cores": cpu / seconds,
        "camera_cpu_ms_per_frame": 1e3 * cpu / len(records),
        "camera_process": camera_process,
    }


def streaming_platforms(names: list[str] | None = None) -> list:
    """The platforms (``names``, default every discovered one but the test scaffold) whose sim-server streams
    cameras beside an LCM arm."""
    out = []
    for name in names or available():
        p = load_platform(name)
        arm = p.config.driver.transports.get("arm")
        if name != "scaffolded_from_template" and p.config.cameras and arm is not None and arm.kind == "lcm":
            out.append(p)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--moving", action="store_true", help="the arm moves meanwhile: every frame drawn anew")
    ap.add_argument("--platform", action="append", help="only these platforms (default: every one with a camera)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    rows = []
    for p in streaming_platforms(args.platform):
        name = p.name
        camera = next(iter(p.config.cameras))
        row = {"platform": name, "camera": camera, **stream(p, camera, args.seconds, args.rate, args.moving)}
        row["in_process_fps"] = 1.0 / in_process(p, camera)
        rows.append(row)
        nan = float("nan")
        print(
            f"{name:8s} {camera:9s} stream {row.get('fps', 0):5.2f} frames/s "
            f"(in-process render {row['in_process_fps']:5.2f}), latency p50 {row.get('latency_p50_ms', nan):6.1f} ms "
            f"p99 {row.get('latency_p99_ms', nan):6.1f} ms, loss {100 * row.get('loss', 1):.1f} %, "
            f"max age {row.get('age_max_ms', nan):6.1f} ms, rejected {row.get('rejected', 0)}, "
            f"camera CPU {row.get('camera_cpu_ms_per_frame', nan):5.0f} ms per frame received, "
            f"camera process {row['camera_process']}",
            flush=True,
        )
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "date": date.today().isoformat(),
                    "machine": f"{host.node()} {os.cpu_count()} cores",
                    "load_before": load,
                    "load_after": os.getloadavg()[0],
                    "command": "python bench/camera_stream.py " + " ".join(argv or []),
                    "rows": rows,
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
