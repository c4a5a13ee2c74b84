"""Robot-side simulators: a pybullet world that speaks exactly the platform's wire protocols.

``qdgrasp sim-server --platform fr3`` answers the FR3 driver as drake-franka-driver would (lcmt_panda_* at 1 kHz)
and the hand as its bridge would; ``--platform ur5_sih`` speaks the joint LCM messages and the SIH CAN frames.
Its watchdog holds the arm where it is when commands stop arriving for ``watchdog`` seconds.
"""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np

from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.trajectory import TrajectoryError, check_command
from qdgrasp.platforms.transports.links import open_link
from qdgrasp.sim.world import TIME_STEP, World


class SimServer:
    def __init__(
        self,
        platform: Platform,
        *,
        gui: bool = False,
        seed: int = 0,
        status_rate: float = 1000.0,
        hand_rate: float = 100.0,
        watchdog: float = 0.1,
    ):
        self.platform = platform
        self.world = World(platform, gui=gui, seed=seed)
        transports = platform.config.driver.transports
        g = platform.gripper
        lim = platform.description.joint_limits
        self.arm = open_link(transports["arm"], platform.n_arm, server=True)
        self.hand = None
        if "hand" in transports:
            self.hand = open_link(
                transports["hand"],
                len(g.actuated),
                [lim[j][0] for j in g.actuated],
                [lim[j][1] for j in g.actuated],
                server=True,
            )
        self.status_rate, self.hand_rate, self.watchdog = status_rate, hand_rate, watchdog
        self.stop_event = threading.Event()
        self.moving = False
        self.hold, _ = self.world.arm_state()
        self.q_des, self.dq_des = self.hold.copy(), np.zeros(platform.n_arm)
        self.stats = {"status_sent": 0, "watchdog_stops": 0}
        self.fault: str | None = None  # a refused command: the arm holds and the status reports it until restart
        self._accepted = None  # the last command accepted (its q and receipt stamp)

    def summary(self) -> dict:
        """Counters for logs and benchmarks: statuses sent, commands received and rejected, watchdog stops."""
        bus = getattr(self.arm, "bus", None)
        received = dict(bus.received) if hasattr(bus, "received") else {}
        return {**self.stats, "commands_received": received, "rejected": dict(self.arm.rejected)}

    def close(self) -> None:
        self.arm.close()
        if self.hand is not None:
            self.hand.close()
        self.world.close()

    def _apply_commands(self, now: float) -> None:
        cmd = self.arm.latest
        current = cmd is not None and now - cmd.stamp <= self.watchdog
        if current and self.fault is None and not self._command_safe(cmd):
            self.moving = False  # refused: hold where the arm is; the status reports the fault until a restart
            self.stats["command_faults"] = self.stats.get("command_faults", 0) + 1
            self.hold, _ = self.world.arm_state()
            self.q_des, self.dq_des = self.hold, np.zeros(self.platform.n_arm)
        if current and self.fault is None:
            self.q_des, self.dq_des = cmd.q, cmd.dq
            self.moving = True
        elif self.fault is None and self.moving:  # commands stopped: hold here
            self.moving = False
            self.stats["watchdog_stops"] += 1
            self.hold, _ = self.world.arm_state()
            self.q_des, self.dq_des = self.hold, np.zeros(self.platform.n_arm)
        self.world.command_arm(self.q_des, self.dq_des)
        if self.hand is not None and self.hand.latest is not None:
            self.world.command_gripper(dict(zip(self.platform.gripper.actuated, self.hand.latest.q, strict=True)))

    def _command_safe(self, cmd) -> bool:
        """Whether ``cmd`` is within the arm's limits (``check_command``, the drivers' comparison); else latch the
        fault. Its step is judged from what the arm is commanded to now (the last accepted command, or the hold
        after a watchdog stop), over the receipt times plus ``watchdog`` of slack: a command counts as current for
        ``watchdog`` s after receipt, so delivery delays up to it are tolerated by design (a starved receive thread
        must not trip the check); the tight check is the driver's, on the whole curve."""
        last = self._accepted
        if last is not None and cmd.stamp == last.stamp:
            return True  # the same command as last tick
        elapsed = cmd.stamp - last.stamp if last is not None and self.moving else 0.0
        try:
            check_command(
                cmd.q, cmd.dq, self.platform.arm_joints, self.platform.limits, self.q_des, elapsed, self.watchdog
            )
        except TrajectoryError as exc:
            self.fault = str(exc)
            return False
        self._accepted = cmd
        return True

    def run(self, duration: float | None = None, on_ready=None) -> None:
        """Serve until stopped (SIGINT/SIGTERM, ``stop_event``) or for ``duration`` seconds."""
        start = time.monotonic()
        period = 1.0 / self.status_rate
        hand_every = max(1, round(self.status_rate / self.hand_rate))
        tick = 0
        if on_ready:
            on_ready()
        while not self.stop_event.is_set():
            now = time.monotonic()
            if duration is not None and now - start > duration:
                break
            self._apply_commands(now)
            while self.world.time < now - start:
                self.world.step()
            q, dq = self.world.arm_state()
            self.arm.publish(q, dq, self.q_des, self.dq_des, self.moving, healthy=self.fault is None)
            self.stats["status_sent"] += 1
            if self.hand is not None and tick % hand_every == 0:
                gq = np.array(list(self.world.gripper_state().values()))
                self.hand.publish(gq, np.zeros_like(gq), gq, np.zeros_like(gq), False)
                if hasattr(self.hand, "publish_heartbeat") and tick % (10 * hand_every) == 0:
                    self.hand.publish_heartbeat()
            tick += 1
            time.sleep(max(0.0, start + tick * period - time.monotonic()))
            if time.monotonic() - (start + tick * period) > 0.05:  # far behind: skip ticks rather than burst
                tick = int((time.monotonic() - start) / period)


def serve(
    platform: Platform, gui: bool = False, seed: int = 0, duration: float | None = None, objects: dict | None = None
) -> None:
    """Entry point of ``qdgrasp sim-server``: prints one 'ready' line, serves until a signal. ``objects``: catalogue
    name -> T_W_O placed on the table before serving."""
    server = SimServer(platform, gui=gui, seed=seed)
    for name, T in (objects or {}).items():
        server.world.add_object(name, T, key=name)

    def stop(*_):
        server.stop_event.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    endpoints = ", ".join(
        f"{n}: {t.protocol} {getattr(t, 'url', None) or t.interface + ' ' + t.channel}"
        for n, t in platform.config.driver.transports.items()
    )
    try:
        server.run(
            duration,
            on_ready=lambda: print(
                f"qdgrasp sim-server ready: {platform.name} ({endpoints}); "
                f"physics {1 / TIME_STEP:.0f} Hz, status "
                f"{server.status_rate:.0f} Hz",
                flush=True,
            ),
        )
    finally:
        server.close()
        print(f"qdgrasp sim-server stopped: {json.dumps(server.summary())}", flush=True)
