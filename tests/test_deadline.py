"""Task timeouts stretch on a busy machine instead of failing a task that is only slow."""

from __future__ import annotations

import os

from qdgrasp.skills.mission.deadline import Deadline, machine_pace


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_an_idle_machine_times_out_after_the_given_seconds():
    clock = Clock()
    d = Deadline(90, clock=clock, pace=lambda: 1.0)
    clock.now += 89.9
    assert not d.expired()
    clock.now += 0.2
    assert d.expired()


def test_a_busy_spell_stretches_the_deadline_and_it_does_not_shrink_back():
    """At 6 runnable processes per core the demo's 90 s are 540 s; the load falling later keeps the longer limit
    (the work already done took longer)."""
    clock, load = Clock(), [6.0]
    d = Deadline(90, clock=clock, pace=lambda: load[0])
    clock.now += 300
    assert not d.expired() and d.limit == 540
    load[0] = 1.0
    clock.now += 200
    assert not d.expired() and d.limit == 540
    clock.now += 41
    assert d.expired()


def test_the_pace_is_the_load_per_core_at_least_one():
    before = os.getloadavg()[0] / os.cpu_count()
    pace = machine_pace()
    after = os.getloadavg()[0] / os.cpu_count()
    assert pace >= 1.0
    assert min(before, after) - 1e-9 <= pace or pace == 1.0
    assert pace <= max(1.0, before, after) + 1e-9
