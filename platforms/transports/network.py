"""Where a transport's packets may go: this host only (TTL 0), unless its ``allow_network: true`` says otherwise.

LCM's udpm and python-can's ``udp_multicast`` are IP multicast. A multicast packet with TTL 0 is delivered to the
sockets of this host and never put on a wire; TTL 1 reaches every machine on the LAN. LCM's own default is 0, but
a URL may say ``ttl=1``; python-can's ``udp_multicast`` defaults to TTL 1. So every link is opened through here:

- LCM: the URL's ``ttl`` must be 0 (or absent: LCM's default, then written out) unless ``allow_network``;
- CAN ``udp_multicast``: ``hop_limit=0`` (IPv4 TTL / IPv6 hop limit) unless ``allow_network`` (then python-can's 1).
  Its socket also gets ``IP_MULTICAST_ALL=0`` (Linux): by default a socket bound to the group's port receives every
  group that any socket on the host joined, so two buses on different groups but the same port would hear each other.

Hardware CAN interfaces (socketcan, pcan, ...) are not IP and stay on their bus.
"""

from __future__ import annotations

import socket
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

from qdgrasp.errors import ConfigError
from qdgrasp.platforms.config import lcm_url_problem

IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux; not exported by every Python build


def lcm_url(url: str, allow_network: bool = False) -> str:
    """``url`` as LCM should open it: ``config.lcm_url_problem`` (the one check, also run on the files) raises
    here too, since endpoints replaced at run time (``--lcm-url``, ``with_endpoints``) skip the schema; a udpm URL
    without a ttl gets ``ttl=0`` written out, so what LCM opened says what it does."""
    problem = lcm_url_problem(url, allow_network)
    if problem:
        raise ConfigError(f"LCM url {url!r}: {problem}", field="url")
    parts = urlsplit(url)
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    if parts.scheme != "udpm" or "ttl" in query:
        return url
    return urlunsplit(parts._replace(query=urlencode({**query, "ttl": "0"})))


def free_udp_port(rng, span: int = 1, attempts: int = 200) -> int:
    """A UDP port ``p`` with ``p .. p + span - 1`` all free on this host, below the kernel's ephemeral range: a port
    there may be taken at any moment by a socket the kernel numbers itself (one without SO_REUSEADDR), and LCM's
    bind then fails ("Address already in use"). Free is checked by binding each port without reuse."""
    low, high = 20000, _ephemeral_start() - span
    for _ in range(attempts):
        port = rng.randrange(low, high)
        if all(_udp_port_free(port + k) for k in range(span)):
            return port
    raise OSError(f"no {span} free UDP port(s) in {low}-{high} after {attempts} tries")


def _ephemeral_start() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return max(int(f.read().split()[0]), 21000)
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default range starts here


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("", port))
        except OSError:
            return False
    return True


def with_receive_buffer(url: str, size: int = 4 << 20) -> str:
    """``url`` with a larger kernel receive buffer (LCM's ``recv_buf_size``; the kernel caps it at
    ``net.core.rmem_max``): an image array is hundreds of kB in UDP fragments, which the 208 kB default drops."""
    parts = urlsplit(url)
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    if parts.scheme != "udpm" or "recv_buf_size" in query:
        return url
    return urlunsplit(parts._replace(query=urlencode({**query, "recv_buf_size": str(size)})))


def can_bus_kwargs(interface: str, bitrate: int, allow_network: bool = False) -> dict:
    """Keyword arguments of ``can.Bus`` for ``interface``: the TTL for udp_multicast, the bitrate for hardware."""
    if interface == "udp_multicast":
        return {"hop_limit": 1 if allow_network else 0}
    if interface == "virtual":
        return {}
    return {"bitrate": bitrate}


def seal_can_socket(bus) -> None:
    """Receive only the bus's own multicast group (see the module docstring); a no-op for other interfaces.
    What other groups delivered between python-can's join and this call is still queued: it is discarded."""
    sock = can_socket(bus)
    if sock is not None and sock.family == socket.AF_INET:
        sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)
        while True:
            try:
                sock.recv(65536, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return


def can_socket(bus) -> socket.socket | None:
    """The UDP socket under a python-can ``udp_multicast`` bus (None for other interfaces): for tests and checks."""
    return getattr(getattr(bus, "_multicast", None), "_socket", None)
