"""How long a robot side simulated on this machine goes quiet: the gaps between a sim-server's arm statuses (1 kHz,
its camera process rendering, a mug on the table), heard by a listener in this process at real-time priority where
allowed, with the robot side at normal priority (what `world: sim-server` runs) and, the baseline, at SCHED_RR
(``--rt-priority``). The drivers of a sim-server world allow 0.5 s (``SHARED_HOST_STATUS_TIMEOUT``), a real arm's
150 ms: the counts above each say which would have stopped the arm.

    python bench/status_gaps.py [--platform ur5_sih] [--seconds 30] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform as host
import re
import time
from datetime import date
from pathlib import Path

import lcm
import numpy as np
from camera_stream import streaming_platforms  # bench/ is the script's folder

from qdgrasp.sim.process import RT_PRIORITY, SHARED_HOST_STATUS_TIMEOUT, SimServerProcess, private_endpoints, realtime

LIMITS_MS = (150, 250, 1e3 * SHARED_HOST_STATUS_TIMEOUT)  # the arms', the hands' and a sim-server world's timeouts


def listen(platform, rt_priority: int, seconds: float) -> dict:
    """Start a sim-server for ``platform`` at ``rt_priority`` and stamp its arm statuses for ``seconds``."""
    arm = platform.config.driver.transports["arm"]
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.05]
    camera = next(iter(platform.config.cameras))
    server = SimServerProcess(platform, objects={"mug": T}, cameras=[camera], rt_priority=rt_priority).start()
    stamps: list[float] = []
    lc = lcm.LCM(arm.url)
    lc.subscribe(arm.status_channel, lambda *_: stamps.append(time.monotonic()))
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            lc.handle_timeout(100)
    finally:
        said = server.stop()
    gaps = 1e3 * np.diff(stamps) if len(stamps) > 1 else np.zeros(1)
    m = re.search(r'"longest_gap_ms": ([0-9.]+)', said)
    return {
        "rt_priority": rt_priority,
        "statuses_per_s": len(stamps) / seconds,
        "gap_p50_ms": float(np.median(gaps)),
        "gap_p999_ms": float(np.percentile(gaps, 99.9)),
        "gap_max_ms": float(gaps.max()),
        **{f"gaps_over_{limit:g}_ms": int((gaps > limit).sum()) for limit in LIMITS_MS},
        "server_longest_gap_ms": float(m.group(1)) if m else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", action="append", help="only these (default: every one with a camera, LCM arm)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    listener_rt = realtime(50)  # the listener must not be the one starved
    load = os.getloadavg()[0]
    rows = []
    for p in streaming_platforms(args.platform):
        name = p.name
        for prio in (0, RT_PRIORITY):
            row = {"platform": name, **listen(private_endpoints(p), prio, args.seconds)}
            rows.append(row)
            print(
                f"{name:8s} robot side {'SCHED_RR ' + str(prio) if prio else 'normal':12s} "
                f"{row['statuses_per_s']:6.0f} statuses/s, gaps p50 {row['gap_p50_ms']:.1f} ms, p99.9 "
                f"{row['gap_p999_ms']:.1f} ms, max {row['gap_max_ms']:.0f} ms; over 150 / 250 / 500 ms: "
                + " / ".join(str(row[f"gaps_over_{limit:g}_ms"]) for limit in LIMITS_MS),
                flush=True,
            )
    if args.out:
        result = {
            "date": date.today().isoformat(),
            "machine": f"{host.machine()}, {os.cpu_count()} cores",
            "load_before": load,
            "load_after": os.getloadavg()[0],
            "seconds": args.seconds,
            "listener_real_time": listener_rt,
            "rows": rows,
        }
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
