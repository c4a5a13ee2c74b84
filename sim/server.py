"""Robot-side simulators: a pybullet world that speaks exactly the platform's wire protocols.

``qdgrasp sim-server --platform fr3`` answers the FR3 driver as drake-franka-driver would (lcmt_panda_* at 1 kHz)
and the hand as its bridge would; ``--platform ur5_sih`` speaks the joint LCM messages and the SIH CAN frames.
Its watchdog holds the arm where it is when commands stop arriving for ``watchdog`` seconds.

It refuses to start on endpoints where another robot side already publishes status (two robots on one channel
would both follow the driver's commands, and the driver would plan from a mix of their states). On a graceful stop
it says so on every transport (drake's kUserStopped, the joint status's fault mode, the SIH heartbeat STOPPED), so
the driver stops at once instead of after its status timeout. Robot-side faults for tests: SIGUSR1 toggles the
hand's fault flag, SIGUSR2 its heartbeat between OPERATIONAL and STOPPED.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from qdgrasp.errors import DriverError
from qdgrasp.platforms.platform import Platform
from qdgrasp.platforms.trajectory import TrajectoryError, check_command
from qdgrasp.platforms.transports import sih_can
from qdgrasp.platforms.transports.links import COMMAND_TIMEOUT, open_link, someone_publishing
from qdgrasp.sim.world import TIME_STEP, World
from qdgrasp.stopflag import StopFlag

MAX_CATCH_UP = 12  # physics steps per status at most (50 ms at 240 Hz): a robot side behind time still reports
OWN_STALL = 0.02  # s between two loop iterations (1 ms apart) beyond which this process was not running
GAP_REPORT = 0.1  # s without a status that the server reports (the drivers' status timeouts are 0.15-0.25 s)


class SimServer:
    def __init__(
        self,
        platform: Platform,
        *,
        gui: bool = False,
        seed: int = 0,
        status_rate: float = 1000.0,
        hand_rate: float = 100.0,
        watchdog: float = COMMAND_TIMEOUT,
        scene_rate: float = 0.0,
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
        self.stop_event = StopFlag()  # set by a signal handler too: no lock
        self.moving = False
        self.hold, _ = self.world.arm_state()
        self.q_des, self.dq_des = self.hold.copy(), np.zeros(platform.n_arm)
        self._setpoint = self.hold.copy()  # the arm controller's own, following q_des within the velocity limits
        self._stalled = 0.0  # s this process was not running, until a watchdog period after it runs again
        self._grace_until = 0.0  # until then the watchdog does not judge: the receive thread catches up first
        self._last_tick = time.monotonic()  # when the serving loop last began an iteration
        # The robot's clock in the statuses is the simulated one (s since ``_origin``, which moves on when the
        # simulation slips), read once per serving iteration: a status shows the motion its physics made over its
        # own time, and the clock only advances, whatever the host did to this process in between.
        self._origin, self._sim_now = time.monotonic(), 0.0
        self.arm.clock = lambda: self._sim_now
        self.stats = {"status_sent": 0, "watchdog_stops": 0, "longest_gap_ms": 0.0, "slipped_s": 0.0}
        self._last_status: tuple[float, float] | None = None  # when the last status went out, and the CPU used by then
        self.hand_fault = False  # robot-side faults, injected by tests (SIGUSR1 / SIGUSR2 in ``serve``)
        self.heartbeat = sih_can.OPERATIONAL
        self.fault: str | None = None  # a refused command: the arm holds and the status reports it until restart
        self._accepted = None  # the last command accepted (its q and receipt stamp)
        self.scene = None  # the objects' poses for the camera process (lcmt_viewer_draw), when it runs
        self.scene_rate = scene_rate
        if scene_rate > 0:
            from qdgrasp.platforms.transports.images import scene_url
            from qdgrasp.platforms.transports.lcm_bus import LcmBus

            arm = transports.get("arm")
            self.scene = LcmBus(scene_url(platform), bool(arm is not None and arm.allow_network))

    def summary(self) -> dict:
        """Counters for logs and benchmarks: statuses sent, commands received and rejected, watchdog stops."""
        bus = getattr(self.arm, "bus", None)
        received = dict(bus.received) if hasattr(bus, "received") else {}
        stats = {**self.stats, "slipped_s": round(self.stats["slipped_s"], 3)}
        return {**stats, "commands_received": received, "rejected": dict(self.arm.rejected)}

    def close(self) -> None:
        if self.scene is not None:
            self.scene.close()
        self.arm.close()
        if self.hand is not None:
            self.hand.close()
        self.world.close()

    def _apply_commands(self, now: float) -> None:
        cmd = self.arm.latest
        own, self._last_tick = now - self._last_tick, now
        if own > OWN_STALL:  # this process was not running: the silence meanwhile was not the driver's
            self._stalled += own
            self._grace_until = now + self.watchdog  # while the receive thread delivers what came meanwhile
        elif now >= self._grace_until:
            self._stalled = 0.0
        # a receive backlog is no silence, nor this process's own stall
        current = cmd is not None and (self.arm.silence(now) <= self.watchdog or now < self._grace_until)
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
            print(f"sim-server: watchdog stop: no arm command for {self.arm.silence(now) * 1e3:.0f} ms", flush=True)
            self.hold, _ = self.world.arm_state()
            self.q_des, self.dq_des = self.hold, np.zeros(self.platform.n_arm)
        if self.hand is not None and self.hand.latest is not None:
            self.world.command_gripper(dict(zip(self.platform.gripper.actuated, self.hand.latest.q, strict=True)))

    def _drive(self, dt: float) -> None:
        """The arm's controller for one physics step: its setpoint follows the commanded position at most at the
        arm's velocity limits, as a robot's controller does. A command stream that ran on while this process was
        not scheduled would otherwise have the arm jump after it (10-17 rad/s in the simulation), faster than any
        arm and than the drivers' jump check allows."""
        v = self.platform.limits.velocity * dt
        step = np.clip(self.q_des - self._setpoint, -v, v)
        self._setpoint = self._setpoint + step
        caught_up = np.allclose(self._setpoint, self.q_des)
        self.world.command_arm(self._setpoint, self.dq_des if caught_up else step / dt)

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
        # this process's own recent stalls count as delivery delay too: the commands sent meanwhile are received in
        # a burst after them, and ``_drive`` keeps the arm within its velocity limits whatever the step
        try:
            check_command(
                cmd.q,
                cmd.dq,
                self.platform.arm_joints,
                self.platform.limits,
                self.q_des,
                elapsed,
                self.watchdog + self._stalled,
            )
        except TrajectoryError as exc:
            self.fault = str(exc)
            print(f"sim-server: arm fault: {self.fault}", flush=True)
            return False
        self._accepted = cmd
        return True

    def run(self, duration: float | None = None, on_ready=None) -> None:
        """Serve until stopped (SIGINT/SIGTERM, ``stop_event``) or for ``duration`` seconds."""
        self._origin = began = time.monotonic()
        period = 1.0 / self.status_rate
        next_hand = next_heartbeat = next_scene = began  # by time, not by tick: skipped ticks skip no hand or scene
        tick = 0
        self._last_tick = began
        if on_ready:
            on_ready()
        while not self.stop_event.is_set():
            now = time.monotonic()
            if duration is not None and now - began > duration:
                break
            self._apply_commands(now)
            for _ in range(MAX_CATCH_UP):
                if self.world.time >= now - self._origin:
                    break
                self._drive(TIME_STEP)
                self.world.step()
            else:  # starved or slower than real time: the simulated clock slips rather than the status going quiet
                self.stats["slipped_s"] += now - self._origin - self.world.time
                self._origin = now - self.world.time
            self._sim_now = now - self._origin
            q, dq = self.world.arm_state()
            self.arm.publish(q, dq, self.q_des, self.dq_des, self.moving, healthy=self.fault is None)
            self.stats["status_sent"] += 1
            self._note_gap(time.monotonic(), time.thread_time())
            if self.hand is not None and now >= next_hand:
                self._publish_hand(healthy=not self.hand_fault)
                next_hand = max(next_hand + 1.0 / self.hand_rate, now)
                if hasattr(self.hand, "publish_heartbeat") and now >= next_heartbeat:
                    self.hand.publish_heartbeat(self.heartbeat)
                    next_heartbeat = max(next_heartbeat + 10.0 / self.hand_rate, now)
            if self.scene is not None and now >= next_scene:
                self._publish_scene()
                next_scene = max(next_scene + 1.0 / self.scene_rate, now)
            tick += 1
            time.sleep(max(0.0, began + tick * period - time.monotonic()))
            if time.monotonic() - (began + tick * period) > 0.05:  # far behind: skip ticks rather than burst
                tick = int((time.monotonic() - began) / period)
        self._say_stopping()

    def _note_gap(self, now: float, cpu: float) -> None:
        """Say when the status went quiet for long (``GAP_REPORT``) and why: little CPU used meanwhile means this
        process was not scheduled (a busy host), much means its own work (physics catching up)."""
        if self._last_status is not None:
            gap, used = now - self._last_status[0], cpu - self._last_status[1]
            self.stats["longest_gap_ms"] = max(self.stats["longest_gap_ms"], round(gap * 1e3, 1))
            if gap > GAP_REPORT:
                print(f"sim-server: no status for {gap * 1e3:.0f} ms ({used * 1e3:.0f} ms of CPU then)", flush=True)
        self._last_status = now, cpu

    def _publish_scene(self) -> None:
        from qdgrasp.platforms.transports.images import SCENE_CHANNEL, encode_poses

        poses = {key: self.world.object_pose(key) for key in self.world.objects}
        self.scene.publish(SCENE_CHANNEL, encode_poses(poses, self.world.time))

    def _publish_hand(self, healthy: bool) -> None:
        gq = np.array(list(self.world.gripper_state().values()))
        self.hand.publish(gq, np.zeros_like(gq), gq, np.zeros_like(gq), False, healthy=healthy)

    def _say_stopping(self) -> None:
        """Tell the driver that this robot side is going away (a few times: UDP may drop one)."""
        q, dq = self.world.arm_state()
        for _ in range(3):
            self._sim_now = time.monotonic() - self._origin  # the clock goes on: these are new statuses
            self.arm.publish(q, dq, self.q_des, self.dq_des, False, healthy=False, stopping=True)
            self.stats["status_sent"] += 1  # counted: a listener receives these too
            if self.hand is not None:
                self._publish_hand(healthy=False)
                if hasattr(self.hand, "publish_heartbeat"):
                    self.hand.publish_heartbeat(sih_can.STOPPED)
            time.sleep(0.001)


def serve(
    platform: Platform,
    gui: bool = False,
    seed: int = 0,
    duration: float | None = None,
    objects: dict | None = None,
    cameras: list[str] | None = None,
    camera_rate: float | None = None,
) -> None:
    """Entry point of ``qdgrasp sim-server``: prints one 'ready' line, serves until a signal. ``objects``: catalogue
    name -> T_W_O placed on the table before serving. ``cameras``: platform cameras rendered from the live scene
    by a camera process (``sim.camera_server``) and published as drake image arrays. DriverError if another robot
    side publishes there."""
    refuse_if_served(platform)
    camera_process = start_cameras(platform, cameras, camera_rate, seed) if cameras else None
    server = SimServer(platform, gui=gui, seed=seed, scene_rate=30.0 if cameras else 0.0)
    for name, T in (objects or {}).items():
        server.world.add_object(name, T, key=name)

    def toggle_hand_fault(*_):
        server.hand_fault = not server.hand_fault

    def toggle_heartbeat(*_):
        server.heartbeat = sih_can.STOPPED if server.heartbeat == sih_can.OPERATIONAL else sih_can.OPERATIONAL

    signal.signal(signal.SIGTERM, server.stop_event.on_signal)
    signal.signal(signal.SIGINT, server.stop_event.on_signal)
    signal.signal(signal.SIGUSR1, toggle_hand_fault)
    signal.signal(signal.SIGUSR2, toggle_heartbeat)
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
        if camera_process is not None:
            camera_process.terminate()
            try:
                camera_process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                camera_process.kill()
            camera_process.forwarder.join(timeout=2)  # its last line (what it sent) before ours
        print(f"qdgrasp sim-server stopped: {json.dumps(server.summary())}", flush=True)


def start_cameras(platform: Platform, cameras: list[str], rate: float | None, seed: int) -> subprocess.Popen:
    """The camera process, started and ready (it prints one line when it is); it dies with this process."""
    unknown = sorted(set(cameras) - set(platform.config.cameras))
    if unknown:
        raise DriverError(
            f"platform '{platform.name}' has no camera {unknown}; cameras: {sorted(platform.config.cameras) or 'none'}"
        )
    args = [sys.executable, "-m", "qdgrasp.sim.camera_server", str(os.getpid()), "--platform", str(platform.folder)]
    args += ["--cameras", ",".join(cameras), "--seed", str(seed)]
    if rate:
        args += ["--rate", str(rate)]
    for t in platform.config.driver.transports.values():
        if t.kind == "lcm":
            args += ["--lcm-url", t.url]
        else:
            args += ["--can-channel", t.channel, "--can-interface", t.interface]
    from qdgrasp.sim.process import normal_priority

    with normal_priority():  # rendering must never preempt the robot side
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    for line in proc.stdout:  # the child exits (EOF) if it fails; its ready line comes within seconds
        lines.append(line)
        if "camera server ready" in line:
            proc.forwarder = threading.Thread(target=_forward, args=(proc,), daemon=True)
            proc.forwarder.start()
            return proc
    proc.wait()
    raise DriverError("the sim-server's camera process did not start:\n" + "".join(lines))


def refuse_if_served(platform: Platform, seconds: float = 0.25) -> None:
    """DriverError when statuses are already heard on one of the platform's endpoints (listened ``seconds`` each).
    Two simulators started within the same ``seconds`` can still both start: the drivers' source check is the
    guard that does not depend on timing."""
    for name, t in platform.config.driver.transports.items():
        heard = someone_publishing(t, seconds)
        if heard:
            where = getattr(t, "url", None) or f"{t.interface} {t.channel}"
            raise DriverError(
                f"{platform.name}: another robot side is already publishing on '{name}' ({where}, "
                f"{heard} statuses in {seconds:g} s): refusing to start a second one there; "
                "stop it or give this one other endpoints (--lcm-url, --can-channel)"
            )


def _forward(proc: subprocess.Popen) -> None:
    """The camera process's later lines (warnings, its exit) on this process's stderr; keeps its pipe drained."""
    for line in proc.stdout:
        print(line, end="", file=sys.stderr, flush=True)
