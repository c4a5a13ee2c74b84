"""Transport benchmark: the LCM status stream and command stream between a driver and ``qdgrasp sim-server``,
and the CAN round trip on python-can's udp_multicast interface, across processes on this machine.

LCM: the server publishes status at 1 kHz while the driver streams commands at its command rate for ``--seconds``;
loss = 1 - received / sent on each stream; latency = receive time - the message's utime (same clock). The stream
runs twice in the same run: with the platform's ``driver.realtime`` (the receive threads under SCHED_FIFO when the
OS allows it; the listener is scheduled as the driver's own receivers are) and with ``realtime: off``.
CAN: a second process echoes each command frame as a status frame; round trip = send -> echo received.
Baseline in the same run: LCM's in-process memq:// transport (the floor of the LCM stack itself).

    python bench/transport.py [--seconds 10] [--frames 2000] [--out docs/bench/transport.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
import time
from datetime import date

import can
import lcm
import numpy as np

from qdgrasp import realtime
from qdgrasp.platforms import first_platform, load_platform
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_status
from qdgrasp.sim.process import SimServerProcess, private_endpoints


def lcm_stream(seconds: float, realtime_mode: str | None = None) -> dict:
    """Listen for the server's whole life, so 'sent' and 'received' cover the same span."""
    name = first_platform(
        "streams drake_panda on its arm",
        lambda p: getattr(p.config.driver.transports.get("arm"), "protocol", None) == "drake_panda",
    )
    platform = private_endpoints(load_platform(name))
    if realtime_mode is not None:
        platform = platform.with_driver(realtime=realtime_mode)
    arm = platform.config.driver.transports["arm"]
    mode = platform.config.driver.realtime
    latencies, received = [], 0

    def on_status(data):
        nonlocal received
        received += 1
        latencies.append(time.time() - lcmt_panda_status.decode(data).utime * 1e-6)

    with realtime.inherited(mode, "listener") as listener_refused:  # scheduled as the driver's own receivers
        listener = LcmBus(arm.url)
        listener.lc.subscribe(arm.status_channel, lambda _ch, data: on_status(data))
        listener.start()
    server = SimServerProcess(platform).start()
    t0 = time.monotonic()
    with platform.driver_class()(platform) as driver:
        time.sleep(seconds)
        sent_cmd = driver.arm.bus.sent[arm.command_channel]
        refused = listener_refused or driver.realtime_refused
    stats = json.loads(server.stop().split("stopped: ", 1)[1])
    span = time.monotonic() - t0
    time.sleep(0.2)
    listener.close()
    lat = np.array(latencies) * 1e3
    cmd_rx = stats["commands_received"].get(arm.command_channel, 0)
    return {
        "realtime": mode,
        "scheduling": refused or "SCHED_FIFO",
        "seconds": seconds,
        "status_sent": stats["status_sent"],
        "status_received": received,
        "status_rate_hz": stats["status_sent"] / span,
        "status_loss": 1 - received / stats["status_sent"],
        "command_sent": sent_cmd,
        "command_received": cmd_rx,
        "command_rate_hz": sent_cmd / seconds,
        "command_loss": 1 - cmd_rx / sent_cmd,
        "latency_ms_median": float(np.median(lat)),
        "latency_ms_p99": float(np.percentile(lat, 99)),
        "latency_ms_max": float(lat.max()),
    }


def memq_baseline(n: int = 20000) -> dict:
    lc = lcm.LCM("memq://")
    msg = lcmt_panda_status()
    msg.num_joints = 7
    for f in (
        "joint_position",
        "joint_position_desired",
        "joint_velocity",
        "joint_velocity_desired",
        "joint_acceleration_desired",
        "joint_torque",
        "joint_torque_desired",
        "joint_torque_external",
    ):
        setattr(msg, f, [0.0] * 7)
    got = []
    lc.subscribe("s", lambda _c, d: got.append(time.perf_counter() - lcmt_panda_status.decode(d).utime * 1e-9))
    for _ in range(n):
        msg.utime = int(time.perf_counter() * 1e9)
        lc.publish("s", msg.encode())
        lc.handle()
    lat = np.array(got) * 1e3
    return {"messages": n, "latency_ms_median": float(np.median(lat)), "latency_ms_p99": float(np.percentile(lat, 99))}


ECHO = """
import can, sys
bus = can.Bus(interface="udp_multicast", channel={channel!r})
print("ready", flush=True)
while True:
    m = bus.recv(1.0)
    if m is not None and m.arbitration_id == 0x101:
        bus.send(can.Message(arbitration_id=0x181, data=m.data, is_extended_id=False))
"""


def can_round_trip(frames: int) -> dict:
    channel = "239.74.163.77"
    echo = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(ECHO).format(channel=channel)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert echo.stdout.readline().strip() == "ready"
        bus = can.Bus(interface="udp_multicast", channel=channel)
        rtts, lost = [], 0
        for i in range(frames):
            data = i.to_bytes(4, "little") + bytes(4)
            t0 = time.perf_counter()
            bus.send(can.Message(arbitration_id=0x101, data=data, is_extended_id=False))
            while True:
                m = bus.recv(0.1)
                if m is None:
                    lost += 1
                    break
                if m.arbitration_id == 0x181 and bytes(m.data[:4]) == data[:4]:
                    rtts.append(time.perf_counter() - t0)
                    break
        bus.shutdown()
    finally:
        echo.kill()
    r = np.array(rtts) * 1e3
    return {
        "frames": frames,
        "lost": lost,
        "rtt_ms_median": float(np.median(r)),
        "rtt_ms_p99": float(np.percentile(r, 99)),
        "rtt_ms_max": float(r.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--out")
    args = ap.parse_args()
    result = {
        "date": str(date.today()),
        "cpus": os.cpu_count(),
        "lcm_stream": lcm_stream(args.seconds),
        "lcm_stream_normal": lcm_stream(args.seconds, "off"),
        "lcm_memq_baseline": memq_baseline(),
        "can_udp_multicast": can_round_trip(args.frames),
    }
    print(json.dumps(result, indent=2))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
