"""Real-time scheduling of a driver's I/O threads (qdgrasp/realtime.py, ``driver.realtime``): every thread the driver
starts, the ones its libraries start included, runs under SCHED_FIFO when the OS permits; nothing else does."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading

import pytest

from qdgrasp import realtime
from qdgrasp.errors import ConfigError, DriverError

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="POSIX scheduling: Linux only")


def permitted() -> bool:
    """Whether this process may use SCHED_FIFO (root, CAP_SYS_NICE or an rtprio limit): probed, not assumed."""
    with realtime.inherited("if_permitted") as refused:
        return not refused


def tasks() -> set[int]:
    return {int(t) for t in os.listdir(f"/proc/{os.getpid()}/task")}


def started_in(mode: str) -> tuple[str, bool]:
    """(what the block yielded, whether a thread started in it ran under SCHED_FIFO)."""
    seen = []
    with realtime.inherited(mode) as refused:
        t = threading.Thread(target=lambda: seen.append(realtime.fifo()))
        t.start()
    t.join()
    return refused, seen[0]


def test_off_leaves_threads_normal():
    refused, fifo = started_in("off")
    assert "off" in refused and not fifo
    assert not realtime.fifo()


def test_threads_started_in_the_block_inherit_fifo_and_the_caller_gets_its_policy_back():
    if not permitted():
        pytest.skip("this process may not use SCHED_FIFO: the refusal tests below cover it")
    refused, fifo = started_in("if_permitted")
    assert refused == "" and fifo
    assert not realtime.fifo(), "the calling thread must leave the block with its own policy"
    with realtime.inherited("enforce") as refused:
        assert refused == "" and realtime.fifo()
    assert not realtime.fifo()


REFUSED = """
import os, threading
from qdgrasp import realtime
from qdgrasp.errors import DriverError
import resource
resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
if os.geteuid() == 0:
    os.setgid(65534); os.setuid(65534)   # root may always: drop it, as a driver run by a plain user
seen = []
with realtime.inherited("if_permitted", "fr3") as refused:
    t = threading.Thread(target=lambda: seen.append(realtime.fifo())); t.start(); t.join()
print("IF_PERMITTED", repr(refused), seen[0])
try:
    with realtime.inherited("enforce", "fr3"):
        print("ENFORCE entered")
except DriverError as exc:
    print("ENFORCE", exc)
"""


def test_a_refusal_is_reported_and_enforce_raises_naming_the_remedy():
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(REFUSED)], capture_output=True, text=True, timeout=60
    ).stdout
    lines = dict(line.split(" ", 1) for line in out.splitlines())
    assert "refused" in lines["IF_PERMITTED"] and lines["IF_PERMITTED"].endswith("False"), out
    assert "ENFORCE entered" not in out
    assert "fr3" in lines["ENFORCE"] and "enforce" in lines["ENFORCE"] and "CAP_SYS_NICE" in lines["ENFORCE"], out


def test_enforce_refused_is_a_driver_error_in_process():
    if permitted():
        pytest.skip("this process may use SCHED_FIFO: the subprocess test covers the refusal")
    with pytest.raises(DriverError, match="enforce"), realtime.inherited("enforce"):
        pass


@pytest.mark.parametrize("mode", ["if_permitted", "off"])
def test_every_thread_a_driver_starts_follows_driver_realtime(endpoints, server, mode):
    """All new threads (the stream, each link's Python receiver, LCM's own C receive thread) are FIFO, or none."""
    if mode == "if_permitted" and not permitted():
        pytest.skip("this process may not use SCHED_FIFO")
    platform = endpoints.with_driver(realtime=mode)
    before = tasks()
    with platform.driver_class()(platform) as driver:
        driver.read_state()
        new = tasks() - before
        fifo = {t for t in new if realtime.fifo(t)}
        names = {t.native_id: t.name for t in threading.enumerate()}
        assert driver.realtime_refused == ("" if mode == "if_permitted" else "off (driver.realtime)")
        if mode == "off":
            assert not fifo
        else:
            assert fifo == new, f"normal threads: {[names.get(t, 'native') for t in new - fifo]}"
            python = {t for t in new if t in names}
            assert len(new - python) >= sum(t.kind == "lcm" for t in platform.config.driver.transports.values()), (
                "each LCM link's C receive thread"
            )
        assert not realtime.fifo(), "the connecting thread keeps its own policy"


def test_with_driver_names_an_unknown_setting(platform):
    with pytest.raises(ConfigError, match="no setting 'realtim'"):
        platform.with_driver(realtim="off")
