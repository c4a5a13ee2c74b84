"""The sim-server's camera stream: frames/s, latency from capture to receipt (p50/p99) and loss of drake image arrays
on LCM, per platform camera, beside the baseline in the same run: the same camera rendered in-process (what a
``world: sim`` mission reads, with no transport at all).

    python bench/camera_stream.py [--seconds 20] [--rate 30] [--out FILE.json]

``--rate`` is the requested ceiling; the CPU renderer sets the real rate.
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import time
from datetime import date
from pathlib import Path

import numpy as np

from qdgrasp.platforms import available, load_platform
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


def stream(platform, camera: str, seconds: float, rate: float) -> dict:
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
    try:
        time.sleep(seconds)
    finally:
        bus.close()
        server.stop()
    if len(records) < 2:
        return {"received": len(records)}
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
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    rows = []
    for name in available():
        p = load_platform(name)
        arm = p.config.driver.transports.get("arm")
        if name == "scaffolded_from_template" or not p.config.cameras or arm is None or arm.kind != "lcm":
            continue
        camera = next(iter(p.config.cameras))
        row = {"platform": name, "camera": camera, **stream(p, camera, args.seconds, args.rate)}
        row["in_process_fps"] = 1.0 / in_process(p, camera)
        rows.append(row)
        nan = float("nan")
        print(
            f"{name:8s} {camera:9s} stream {row.get('fps', 0):5.2f} frames/s "
            f"(in-process render {row['in_process_fps']:5.2f}), latency p50 {row.get('latency_p50_ms', nan):6.1f} ms "
            f"p99 {row.get('latency_p99_ms', nan):6.1f} ms, loss {100 * row.get('loss', 1):.1f} %, "
            f"rejected {row.get('rejected', 0)}",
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
