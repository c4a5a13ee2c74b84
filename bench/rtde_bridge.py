"""UR RTDE bridge benchmark: command-to-controller latency and servoJ rate through ``qdgrasp bridge ur-rtde``, against
the fake UR controller of the tests (tests/ur_fake.py, another process; ur-rtde 1.6.5 unmodified), on this machine.

Ours: joint commands published on LCM at the platform's command rate (as the ur5_sih driver streams them) -> the
bridge process -> servoJ over RTDE -> the fake controller. Baseline, same run, same controller: servoJ called
directly from this process through ur-rtde (what a hand-written RTDE client gets, no LCM and no bridge).

Latency: from publishing (or calling servoJ with) a command whose first joint encodes its index to an independent
RTDE receive interface seeing that value as the controller's ``target_q``: both include the controller's 125 Hz
tick and its 125 Hz output, so their difference is the bridge's cost. Rate: servoJ calls the controller received
per second, over commands sent per second.

    python bench/rtde_bridge.py [--seconds 10] [--out docs/bench/rtde_bridge.json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import threading
import time
from datetime import date
from pathlib import Path

import numpy as np
import rtde_control
import rtde_receive

from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.sim.process import private_endpoints

ROOT = Path(__file__).resolve().parents[1]
STEP = 1e-4  # rad per command on the first joint: the command's index, readable in target_q


def start(args: list[str], ready: str) -> subprocess.Popen:
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if ready in line:
            threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()  # drain
            return proc
    proc.kill()
    raise RuntimeError(f"{args[:3]} did not start")


def stream(send, observer, q0: np.ndarray, rate: float, seconds: float) -> dict:
    """Send ``rate`` commands/s for ``seconds`` with ``send(q)``; latencies from the observer's target_q."""
    n = int(rate * seconds)
    sent = np.full(n, np.nan)
    seen = np.full(n, np.nan)
    stop = threading.Event()

    def watch():
        last = None
        while not stop.is_set():
            v = observer.getTargetQ()[0]
            if v != last:
                last, k = v, round((v - q0[0]) / STEP)
                if 0 <= k < n and np.isnan(seen[k]):
                    seen[k] = time.perf_counter()
            time.sleep(0.0002)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0 = time.perf_counter()
    for k in range(n):
        time.sleep(max(0.0, t0 + k / rate - time.perf_counter()))
        q = q0.copy()
        q[0] += k * STEP
        sent[k] = time.perf_counter()
        send(q)
    elapsed = time.perf_counter() - t0
    time.sleep(0.2)
    stop.set()
    watcher.join()
    lat = (seen - sent)[~np.isnan(seen)] * 1e3
    return {
        "commands": n,
        "commands_per_s": n / elapsed,
        "seen_by_controller": int(lat.size),
        "latency_ms_p50": float(np.percentile(lat, 50)),
        "latency_ms_p99": float(np.percentile(lat, 99)),
    }


def servo_count(lines: list[str]) -> int:
    counts = [int(line.split()[1]) for line in lines if line.startswith("servo ")]
    return counts[-1] if counts else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "rtde_bridge.json"))
    args = ap.parse_args()

    platform = private_endpoints(load_platform("ur5_sih"))
    arm = platform.config.driver.transports["arm"]
    rate = platform.config.driver.command_rate
    rng = random.Random(os.getpid())
    host = f"127.{rng.randrange(16, 250)}.{rng.randrange(1, 250)}.{rng.randrange(2, 250)}"
    fake = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "ur_fake.py"), "--parent", str(os.getpid()), "arm", "--host", host],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    fake_lines: list[str] = []
    threading.Thread(target=lambda: [fake_lines.append(x) for x in fake.stderr], daemon=True).start()
    bridge = None
    try:
        assert fake.stdout.readline().strip() == "ready"
        observer = rtde_receive.RTDEReceiveInterface(host, -1.0, ["timestamp", "target_q", "actual_q"])
        q0 = np.array(observer.getActualQ())

        # baseline: ur-rtde's servoJ from this process
        control = rtde_control.RTDEControlInterface(host)
        before = servo_count(fake_lines)
        baseline = stream(
            lambda q: control.servoJ(list(q), 0.0, 0.0, 0.008, 0.1, 300.0), observer, q0, rate, args.seconds
        )
        time.sleep(0.2)
        baseline["servoj_received_per_s"] = (servo_count(fake_lines) - before) / (args.seconds)
        control.servoStop()
        control.stopScript()
        control.disconnect()
        time.sleep(0.5)

        # ours: LCM -> the bridge process -> servoJ
        q0 = np.array(observer.getActualQ())
        bridge = start(
            [
                sys.executable,
                "-m",
                "qdgrasp.platforms.bridges.ur_rtde",
                "--platform",
                str(platform.folder),
                "--robot-ip",
                host,
                "--lcm-url",
                arm.url,
            ],
            "ur-rtde bridge: ready",
        )
        client = open_link(arm, platform.n_arm)
        before = servo_count(fake_lines)
        ours = stream(lambda q: client.send(q, np.zeros(6)), observer, q0, rate, args.seconds)
        time.sleep(0.2)
        ours["servoj_received_per_s"] = (servo_count(fake_lines) - before) / args.seconds
        client.close()
        bridge.wait(timeout=30)  # commands stopped: it stops the script and exits
        observer.disconnect()
    finally:
        for p in (bridge, fake):
            if p is not None and p.poll() is None:
                p.kill()
    result = {
        "date": date.today().isoformat(),
        "load": os.getloadavg(),
        "cpus": os.cpu_count(),
        "seconds": args.seconds,
        "command_rate": rate,
        "bridge": ours,
        "baseline_direct_ur_rtde": baseline,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
