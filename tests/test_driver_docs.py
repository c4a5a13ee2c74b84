"""docs/drivers.md's hardware tables say what the code does: the SIH hand's CAN frames (against the codec in
platforms/transports/sih_can.py and the platform's ids) and the FR3's drake-franka-driver settings (against
platforms/fr3/platform.yaml and the bytes our drake_panda client sends)."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transport_driver import HAND_PERIOD_S
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.lcm_bus import LcmBus
from qdgrasp.platforms.transports.lcmtypes.drake import lcmt_panda_command
from qdgrasp.platforms.transports.links import DrakePandaClient, SihCanClient, open_link
from qdgrasp.sim.process import private_endpoints
from qdgrasp.sim.server import SimServer

DOC = Path(__file__).resolve().parents[1] / "docs" / "drivers.md"


def table_after(heading: str) -> list[dict[str, str]]:
    """The first markdown table under ``heading`` in docs/drivers.md, as rows of {header: cell}."""
    text = DOC.read_text()
    block = []
    for line in text[text.index(heading) :].splitlines():
        if line.startswith("|"):
            block.append(line)
        elif block:
            break
    assert block, f"no table under {heading!r} in {DOC}"
    cells = [[c.strip().strip("`") for c in row.strip("|").split("|")] for row in block]
    header, rows = cells[0], cells[2:]
    return [dict(zip(header, row, strict=True)) for row in rows]


def rate(cell: str) -> float:
    return float(re.fullmatch(r"([\d.]+) Hz", cell).group(1))


@pytest.fixture(scope="module")
def frames() -> dict[str, dict[str, str]]:
    return {row["frame"]: row for row in table_after("### SIH hand: the CAN frames")}


def test_the_documented_can_ids_are_the_platforms(frames):
    ids = load_platform("ur5_sih").config.driver.transports["hand"].node_ids
    assert set(frames) == set(ids) == {"command", "status", "heartbeat"}
    for name, row in frames.items():
        assert int(row["CAN id (ur5_sih)"], 16) == ids[name], name


def test_the_documented_directions_and_rates_are_the_codes(frames):
    assert frames["command"]["direction"] == "driver -> hand"
    assert frames["status"]["direction"] == frames["heartbeat"]["direction"] == "hand -> driver"
    assert rate(frames["command"]["rate"]) == pytest.approx(1.0 / HAND_PERIOD_S)  # the driver's hand stream
    assert rate(frames["status"]["rate"]) == SihCanClient.STATUS_RATE  # what the one-robot guard expects
    hand_rate = SimServer.__init__.__kwdefaults__["hand_rate"]
    assert rate(frames["status"]["rate"]) == hand_rate  # the sim-server's hand: a heartbeat every 10 statuses
    assert rate(frames["heartbeat"]["rate"]) == hand_rate / 10
    # the codec's own specification (its docstring table) says the same rates and directions
    for name, row in frames.items():
        spec = re.search(rf"^{name}\s+(\S+ -> \S+), (\d+) Hz", sih_can.__doc__, re.M)
        assert spec and spec.group(1) == row["direction"] and float(spec.group(2)) == rate(row["rate"]), name


def test_the_documented_byte_layout_is_what_the_codec_encodes(frames):
    lower, upper = np.zeros(5), np.full(5, 1.5)
    scaling = sih_can.Scaling(lower, upper)
    q = np.array([0.0, 0.3, 0.75, 1.2, 1.5])
    expected = [round(255 * v / 1.5) for v in q]

    cmd = sih_can.encode_command(scaling, q, speed=1.0, seq=0x42)
    assert "target of each actuated joint" in frames["command"]["bytes 0-4"]
    assert list(cmd[:5]) == expected
    assert frames["command"]["byte 5"] == "speed, 0-255 of the maximum" and cmd[5] == 255
    assert frames["command"]["byte 6"] == "sequence number" and cmd[6] == 0x42
    assert frames["command"]["byte 7"] == "checksum" and cmd[7] == np.bitwise_xor.reduce(list(cmd[:7]))

    flags = {int(b): name for b, name in re.findall(r"bit (\d) (\w+)", frames["status"]["byte 5"])}
    assert flags == {0: "moving", 1: "grasping", 2: "fault"}
    code = {"moving": sih_can.FLAG_MOVING, "grasping": sih_can.FLAG_GRASPING, "fault": sih_can.FLAG_FAULT}
    assert all(code[name] == 1 << bit for bit, name in flags.items())
    status = sih_can.encode_status(scaling, q, sih_can.FLAG_FAULT, seq=7)
    assert list(status[:5]) == expected and status[5] == sih_can.FLAG_FAULT and status[6] == 7
    assert frames["status"]["byte 6"] == "last command's sequence" and frames["status"]["byte 7"] == "checksum"
    assert sih_can.decode_status(scaling, status)[1:] == (sih_can.FLAG_FAULT, 7)

    states = {
        name.replace("-", "_"): int(v, 16)
        for v, name in re.findall(r"(0x[0-9A-F]+) ([\w-]+)", frames["heartbeat"]["bytes 0-4"])
    }
    assert states == {
        "operational": sih_can.OPERATIONAL,
        "stopped": sih_can.STOPPED,
        "pre_operational": sih_can.PRE_OPERATIONAL,
    }


@pytest.fixture(scope="module")
def franka() -> dict[str, str]:
    return {row["setting"]: row["value"] for row in table_after("### FR3: drake-franka-driver")}


def test_the_documented_franka_driver_channels_and_rates_are_the_platforms(franka):
    p = load_platform("fr3")
    arm = p.config.driver.transports["arm"]
    assert arm.protocol == "drake_panda"
    assert franka["command channel"] == arm.command_channel
    assert franka["status channel"] == arm.status_channel
    assert rate(franka["command rate (the project's driver)"]) == p.config.driver.command_rate
    assert franka["status timeout (the project's driver)"] == f"{arm.status_timeout:g} s"
    # libfranka's 1 kHz: what the one-robot guard expects of a drake_panda robot, and what the sim-server sends
    status_rate = rate(franka["status rate (libfranka's loop)"])
    assert status_rate == DrakePandaClient.STATUS_RATE == SimServer.__init__.__kwdefaults__["status_rate"]
    # an expired command is dropped by the franka driver: it must outlast several of our command periods
    assert 5.0 / p.config.driver.command_rate < float(franka["command expiry"]) <= arm.status_timeout
    assert franka["LCM URL"].split("?")[0] == arm.url.split("?")[0]


def test_the_documented_control_mode_is_what_our_fr3_client_sends(franka):
    """'position': every command our driver's drake_panda client publishes expects position control only."""
    p = private_endpoints(load_platform("fr3"))
    arm = p.config.driver.transports["arm"]
    seen = []
    listener = LcmBus(arm.url)
    listener.subscribe(arm.command_channel, lcmt_panda_command, seen.append)
    listener.start()
    client = open_link(arm, p.n_arm)
    try:
        deadline = time.monotonic() + 10.0
        while not seen and time.monotonic() < deadline:
            client.send(np.zeros(p.n_arm), np.zeros(p.n_arm))
            time.sleep(0.02)
    finally:
        client.close()
        listener.close()
    assert seen, "no command heard on the loopback"
    m = seen[0]
    modes = {
        "position": m.position_control_expected,
        "velocity": m.velocity_control_expected,
        "torque": m.torque_control_expected,
    }
    assert [mode for mode, on in modes.items() if on] == [franka["control mode"]]
