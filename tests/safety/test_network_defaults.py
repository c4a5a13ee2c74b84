"""Issue 12, item 7: nothing leaves the host by default (TTL 0 on every transport), checked on the sockets.

Two levels. The packets themselves: a sniffer joined to the platform's multicast groups reads the TTL of every
datagram the driver and ``qdgrasp sim-server`` (another process) put on the wire (IP_RECVTTL: the TTL field of
the received IP header, which for a looped-back multicast datagram is the one its sender set). That covers LCM,
whose Python binding does not expose its socket. And the sockets: getsockopt(IP_MULTICAST_TTL) on the python-can
bus of the driver's and of the robot side's SIH link, and the URL each LCM object was created with.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import time
from collections import Counter

import pytest

from qdgrasp.errors import ConfigError, DriverError
from qdgrasp.platforms import load_platform
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.platforms.transports.network import IP_MULTICAST_ALL, can_socket, lcm_url
from qdgrasp.sim.process import SimServerProcess, private_endpoints

IP_RECVTTL = getattr(socket, "IP_RECVTTL", 12)  # Linux value; not exported by every Python build
CAN_UDP_PORT = 43113  # python-can's udp_multicast default


def _sniffer(group: str, port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    s.bind(("", port))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton("0.0.0.0"))
    s.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)  # this group only, not other sessions' on the port
    s.setsockopt(socket.IPPROTO_IP, IP_RECVTTL, 1)
    s.setblocking(False)
    return s


def _drain(sock: socket.socket, ttls: Counter, label) -> None:
    while True:
        try:
            data, anc, _flags, _addr = sock.recvmsg(65536, socket.CMSG_SPACE(4))
        except BlockingIOError:
            return
        for level, kind, value in anc:
            if level == socket.IPPROTO_IP and kind == socket.IP_TTL:
                ttls[(label(data), struct.unpack("i", value[:4])[0])] += 1


def _lcm_channel(data: bytes) -> str:
    return data[8 : data.index(b"\0", 8)].decode() if data[:4] == b"LC02" else "?"


def _can_id(data: bytes) -> str:
    from can.interfaces.udp_multicast.utils import unpack_message

    return f"0x{unpack_message(data).arbitration_id:x}"


def test_every_packet_of_the_driver_and_the_sim_server_has_ttl_0(platform):
    p = private_endpoints(platform)
    sniffers = []
    for t in p.config.driver.transports.values():
        if t.kind == "lcm":
            group, port = t.url.split("://")[1].split("?")[0].split(":")
            sniffers.append((_sniffer(group, int(port)), _lcm_channel))
        elif t.interface == "udp_multicast":
            sniffers.append((_sniffer(t.channel, CAN_UDP_PORT), _can_id))
    expected = set()
    for t in p.config.driver.transports.values():
        if t.kind == "lcm":
            expected |= {t.status_channel, t.command_channel}  # both directions
        elif t.interface == "udp_multicast":
            expected |= {f"0x{t.node_ids['status']:x}", f"0x{t.node_ids['command']:x}"}
    ttls: Counter = Counter()
    server = SimServerProcess(p).start()
    try:
        with p.driver_class()(p) as driver:
            deadline = time.monotonic() + 5.0  # until every direction was heard (bounded)
            last_command = 0.0
            while time.monotonic() < deadline and not expected <= {what for what, _ in ttls}:
                if "hand" in p.config.driver.transports and time.monotonic() - last_command > 0.5:
                    with contextlib.suppress(DriverError):  # traffic only: a hand command now and then
                        driver.command_gripper(p.gripper.default_synergy, 0.5, blocking=False, duration=0.2)
                    last_command = time.monotonic()
                for sock, label in sniffers:
                    _drain(sock, ttls, label)
                time.sleep(0.01)
    finally:
        server.kill()
        for sock, _ in sniffers:
            sock.close()
    assert expected <= {what for what, _ in ttls}, ttls
    assert {ttl for _, ttl in ttls} == {0}, f"packets with TTL > 0: {ttls}"


def _sih(allow_network: bool = False):
    p = private_endpoints(load_platform("ur5_sih"))
    hand = p.config.driver.transports["hand"].model_copy(update={"allow_network": allow_network})
    lim = p.description.joint_limits
    lower = [lim[j][0] for j in p.gripper.actuated]
    upper = [lim[j][1] for j in p.gripper.actuated]
    return hand, len(lower), lower, upper


@pytest.mark.parametrize("server", [False, True], ids=["driver", "sim-server"])
def test_sih_can_sockets_have_ttl_0_and_ttl_1_only_when_allowed(server):
    for allow, expected in ((False, 0), (True, 1)):
        hand, n, lower, upper = _sih(allow)
        link = open_link(hand, n, lower, upper, server=server)
        try:
            sock = can_socket(link.bus)
            assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == expected
            assert sock.getsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL) == 0
        finally:
            link.close()


@pytest.mark.parametrize("server", [False, True], ids=["driver", "sim-server"])
def test_lcm_links_open_their_url_with_ttl_0(platform, server):
    """lcm-python keeps its socket to itself: what it was created with is the URL, and the packet test above
    shows that LCM honours it."""
    p = private_endpoints(platform)
    arm = p.config.driver.transports["arm"]
    bare = arm.model_copy(update={"url": arm.url.split("?")[0]})  # no ttl given: LCM's default, made explicit
    for cfg in (arm, bare):
        link = open_link(cfg, p.n_arm, server=server)
        try:
            assert link.bus.url.endswith("?ttl=0"), link.bus.url
        finally:
            link.close()


def test_a_ttl_above_0_needs_allow_network():
    with pytest.raises(ConfigError, match=r"ttl=1 sends LCM packets off this host.*allow_network: true"):
        lcm_url("udpm://239.255.76.67:7667?ttl=1")
    with pytest.raises(ConfigError, match="integer ttl"):
        lcm_url("udpm://239.255.76.67:7667?ttl=one")
    assert lcm_url("udpm://239.255.76.67:7667?ttl=1", allow_network=True).endswith("ttl=1")
    assert lcm_url("udpm://239.255.76.67:7667") == "udpm://239.255.76.67:7667?ttl=0"
    assert lcm_url("memq://") == "memq://"


def test_a_driver_on_a_ttl_1_url_refuses_to_connect(platform):
    p = platform.with_endpoints(lcm_url="udpm://239.255.76.67:7667?ttl=1")
    with pytest.raises(ConfigError, match="allow_network"):
        p.driver_class()(p).connect(timeout=0.5)


def test_a_sih_link_hears_only_its_own_multicast_group():
    """Linux delivers a datagram to every socket bound to its port whose host joined the group (IP_MULTICAST_ALL):
    every python-can udp_multicast bus uses port 43113, so without the seal a driver heard the hand statuses of
    every other bus on the machine, on any group (other test sessions' simulated hands)."""
    import can

    hand, n, lower, upper = _sih()
    other = hand.model_copy(update={"channel": "239.74.254.254" if hand.channel != "239.74.254.254" else "239.74.1.1"})
    link = open_link(hand, n, lower, upper)
    stranger = open_link(other, n, lower, upper, server=True)  # a robot side on another group
    try:
        for _ in range(20):
            stranger.publish(list(upper), None, None, None, False)
            time.sleep(0.005)
        bus = can.Bus(interface="udp_multicast", channel=hand.channel, hop_limit=0)  # control: its own group
        try:
            bus.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        finally:
            bus.shutdown()
        time.sleep(0.2)
        assert link.latest is None and link.rejected.get("0x123", 0) == 1, dict(link.rejected)
    finally:
        link.close()
        stranger.close()
