"""A fake UR controller for the RTDE bridge's tests: enough of UR's real protocols for ur-rtde 1.6.5, unmodified.

``python tests/ur_fake.py arm --host 127.x.y.z`` serves, on that loopback address, the ports ur-rtde connects to
(they are fixed in ur-rtde, hence one random 127/8 address per test):

- 30004, RTDE (UR's RTDE guide, protocol version 2): request protocol version, get URControl version, output and
  input recipe set-up, start/pause, data packages both ways (big-endian, a 3-byte header ``>HB``);
- 29999, the dashboard server (text lines): ``PolyscopeVersion``, ``stop``, ``is in remote control``, ...;
- 30002/30003, the script ports, where RTDEControlInterface uploads its ``rtde_control`` program.

The uploaded program is not run: its register protocol is played instead (ur-rtde's rtde_control.script):
``input_int_register_0`` carries the command (11 servoJ, 16 servoStop, 35 set watchdog, 255 stop script, 0 none),
the doubles its arguments, ``output_int_register_0`` answers 1 (ready for a command) or 2 (done with it). servoJ
targets are followed by a simulated UR5 (CB3, 125 Hz) within its velocity and acceleration limits; its state goes
out in the output recipe (``actual_q``, ``actual_qd``, ``safety_mode``, ``robot_mode``, ``runtime_state``, status
bits). The RTDE watchdog set by ``setWatchdog`` stops the program when ``input_int_register_0`` goes unwritten.

Faults for the tests: SIGUSR1 raises a protective stop (the program stops, the arm brakes), SIGUSR2 an emergency
stop. A line ``ready`` on stdout says the ports are open; ``servo N q ...`` lines on stderr count the servoJ
commands received so far, with the arm's position.

``python tests/ur_fake.py hand --platform P --can-channel G`` is the SIH hand's robot side over CAN (the project's
own ``SihCanServer``), so that a ur5_sih driver has a healthy hand while its arm goes through the bridge.
"""

from __future__ import annotations

import argparse
import signal
import socket
import struct
import sys
import threading
import time

import numpy as np

from qdgrasp.stopflag import StopFlag

PERIOD = 0.008  # CB3 controller: 125 Hz
VERSION = (3, 15, 7, 106331)  # a CB3 UR5: ur-rtde checks remote control on PolyScope >= 5.6 only
V_MAX, A_MAX, A_STOP = 3.14, 8.0, 20.0  # rad/s, rad/s^2 (UR5 limits), braking of a protective stop
Q0 = (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)

# RTDE message types
V_REQ, V_CTRL, TEXT, DATA, SETUP_OUT, SETUP_IN, START, PAUSE = 86, 118, 77, 85, 79, 73, 83, 80
OUTPUT_TYPES = {
    "timestamp": "DOUBLE",
    "actual_q": "VECTOR6D",
    "actual_qd": "VECTOR6D",
    "target_q": "VECTOR6D",
    "target_qd": "VECTOR6D",
    "robot_mode": "INT32",
    "safety_mode": "INT32",
    "runtime_state": "UINT32",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    "speed_scaling": "DOUBLE",
    **{f"output_int_register_{i}": "INT32" for i in range(48)},
    **{f"output_double_register_{i}": "DOUBLE" for i in range(48)},
}
PACK = {"DOUBLE": ">d", "VECTOR6D": ">6d", "INT32": ">i", "UINT32": ">I", "VECTOR6INT32": ">6i", "UINT8": ">B"}
NORMAL, PROTECTIVE_STOP, ROBOT_EMERGENCY_STOP = 1, 3, 7  # safety_mode
ROBOT_RUNNING = 7  # robot_mode
STOPPED, PLAYING = 1, 2  # runtime_state
REALTIME = {6, 9, 10, 11, 24, 25, 26, 27, 38, 58}  # the script's commands answered 'ready' at once
SERVOJ, SERVO_STOP, SET_WATCHDOG, STOP_SCRIPT = 11, 16, 35, 255


class Arm:
    """The controller's state and its 125 Hz loop: the control script's register protocol and a servo."""

    def __init__(self, q0=Q0):
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.q, self.qd = np.array(q0, float), np.zeros(6)
        self.target: np.ndarray | None = None  # servoJ target while servoing
        self.running = False  # the uploaded control program
        self.executing = False
        self.safety = NORMAL
        self.in_int: dict[int, int] = {}
        self.in_double: dict[int, float] = {}
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.servos = 0  # servoJ data packages received (each servoJ call of ur-rtde sends one)
        self.watchdog: float | None = None  # s: rtde_set_watchdog on input_int_register_0, action "stop"
        self.last_write = time.monotonic()  # of input_int_register_0, by any RTDE client
        self.clients: list[RtdeClient] = []

    def output(self, name: str):
        if name == "timestamp":
            return time.monotonic() - self.t0
        if name == "actual_q":
            return tuple(self.q)
        if name == "target_q":  # the servo target, as the controller's own target (the arm's, when not servoing)
            return tuple(self.q if self.target is None else self.target)
        if name in ("actual_qd", "target_qd"):
            return tuple(self.qd)
        if name == "robot_mode":
            return ROBOT_RUNNING
        if name == "safety_mode":
            return self.safety
        if name == "runtime_state":
            return PLAYING if self.running else STOPPED
        if name == "robot_status_bits":
            return 1 | (2 if self.running else 0)  # power on, program running
        if name == "safety_status_bits":
            bits = {NORMAL: 1, PROTECTIVE_STOP: 1 << 2, ROBOT_EMERGENCY_STOP: (1 << 6) | (1 << 7)}
            return bits[self.safety]
        if name == "speed_scaling":
            return 1.0
        if name.startswith("output_int_register_"):
            return self.out_int[int(name.rsplit("_", 1)[1])]
        if name.startswith("output_double_register_"):
            return self.out_double[int(name.rsplit("_", 1)[1])]
        raise KeyError(name)

    def start_program(self, script: str) -> None:
        with self.lock:
            if self.safety != NORMAL:
                print(f"fake UR: program refused in safety mode {self.safety}", file=sys.stderr, flush=True)
                return
            self.running, self.executing, self.target, self.watchdog = True, False, None, None
            self.out_int[0] = 1  # signal_ready()

    def stop_program(self) -> None:
        self.running, self.target = False, None

    def fault(self, safety: int) -> None:
        with self.lock:
            self.safety = safety
            self.stop_program()
        print(f"fake UR: safety mode {safety}", file=sys.stderr, flush=True)

    def _script_tick(self) -> None:
        """One pass of rtde_control.script's main loop (it syncs every controller period)."""
        cmd = self.in_int.get(0, 0)
        if cmd in REALTIME:
            if cmd == SERVOJ:
                self.target = np.array([self.in_double.get(i, 0.0) for i in range(6)])
            self.out_int[0] = 1
        elif cmd == 0:
            self.executing = False
            self.out_int[0] = 1
        elif not self.executing:
            self.executing = True
            if cmd == SERVO_STOP:
                self.target = None
            elif cmd == SET_WATCHDOG:
                self.watchdog = 1.0 / self.in_double.get(0, 10.0)
            elif cmd == STOP_SCRIPT:
                self.stop_program()
                return
            self.out_int[0] = 2  # signal_done_with_cmd()

    def _servo(self) -> None:
        if self.target is None or self.safety != NORMAL:
            v_des = np.zeros(6)
            a = A_STOP if self.safety != NORMAL else A_MAX
        else:
            e = self.target - self.q
            v_des = np.sign(e) * np.minimum.reduce(
                [np.abs(e) / PERIOD, np.full(6, V_MAX), np.sqrt(2 * A_MAX * np.abs(e))]
            )
            a = A_MAX
        self.qd = np.clip(v_des, self.qd - a * PERIOD, self.qd + a * PERIOD)
        self.q = self.q + self.qd * PERIOD

    def run(self, stop: StopFlag) -> None:
        tick, start = 0, time.monotonic()
        while not stop.is_set():
            with self.lock:
                if self.running and self.watchdog and time.monotonic() - self.last_write > self.watchdog:
                    self.stop_program()  # the RTDE watchdog's "stop": input_int_register_0 went unwritten
                    print("fake UR: watchdog stopped the program", file=sys.stderr, flush=True)
                if self.running:
                    self._script_tick()
                self._servo()
                clients = list(self.clients)
            for c in clients:
                c.send_data(tick)
            tick += 1
            time.sleep(max(0.0, start + tick * PERIOD - time.monotonic()))
            if time.monotonic() - (start + tick * PERIOD) > 0.1:
                tick_now = int((time.monotonic() - start) / PERIOD)
                tick = max(tick, tick_now)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("peer closed")
        buf += chunk
    return buf


class RtdeClient:
    """One RTDE connection: its recipes, and data packages at its output frequency once started."""

    def __init__(self, arm: Arm, sock: socket.socket):
        self.arm, self.sock = arm, sock
        self.outputs: list[str] = []
        self.every = 1
        self.inputs: dict[int, list[tuple[str, str]]] = {}
        self.started = False
        self.send_lock = threading.Lock()

    def _send(self, kind: int, payload: bytes = b"") -> None:
        with self.send_lock:
            self.sock.sendall(struct.pack(">HB", 3 + len(payload), kind) + payload)

    def send_data(self, tick: int) -> None:
        if not self.started or tick % self.every:
            return
        try:
            body = b"".join(
                struct.pack(PACK[OUTPUT_TYPES[n]], *np.atleast_1d(self.arm.output(n))) for n in self.outputs
            )
            self._send(DATA, bytes([1]) + body)
        except (OSError, struct.error):
            self.started = False

    def serve(self) -> None:
        try:
            while True:
                size, kind = struct.unpack(">HB", _recv_exact(self.sock, 3))
                self._on(kind, _recv_exact(self.sock, size - 3))
        except (ConnectionError, OSError):
            pass
        finally:
            self.started = False
            with self.arm.lock:
                if self in self.arm.clients:
                    self.arm.clients.remove(self)
            self.sock.close()

    def _on(self, kind: int, payload: bytes) -> None:
        if kind == V_REQ:
            self._send(V_REQ, bytes([1 if struct.unpack(">H", payload)[0] == 2 else 0]))
        elif kind == V_CTRL:
            self._send(V_CTRL, struct.pack(">IIII", *VERSION))
        elif kind == SETUP_OUT:
            (freq,) = struct.unpack(">d", payload[:8])
            names = [n for n in payload[8:].decode().split(",") if n]
            types = [OUTPUT_TYPES.get(n, "NOT_FOUND") for n in names]
            if "NOT_FOUND" not in types:
                self.outputs, self.every = names, max(1, round(1.0 / (PERIOD * freq)))
            self._send(SETUP_OUT, bytes([1]) + ",".join(types).encode())
        elif kind == SETUP_IN:
            names = [n for n in payload.decode().split(",") if n]
            types = [
                "INT32"
                if n.startswith("input_int_register_")
                else "DOUBLE"
                if n.startswith("input_double")
                else "VECTOR6D"
                if n == "external_force_torque"
                else "NOT_FOUND"
                for n in names
            ]
            rid = len(self.inputs) + 1
            self.inputs[rid] = list(zip(names, types, strict=True))
            self._send(SETUP_IN, bytes([rid]) + ",".join(types).encode())
        elif kind == START:
            with self.arm.lock:
                self.arm.clients.append(self)
            self.started = True
            self._send(START, bytes([1]))
        elif kind == PAUSE:
            self.started = False
            self._send(PAUSE, bytes([1]))
        elif kind == DATA:
            self._on_data(payload)

    def _on_data(self, payload: bytes) -> None:
        recipe = self.inputs.get(payload[0])
        if recipe is None:
            return
        offset, values = 1, {}
        for name, kind in recipe:
            fmt = PACK.get(kind, ">d")
            (values[name], *_) = struct.unpack_from(fmt, payload, offset)
            offset += struct.calcsize(fmt)
        with self.arm.lock:
            for name, v in values.items():
                index = int(name.rsplit("_", 1)[1]) if name[-1].isdigit() else None
                if name.startswith("input_int_register_"):
                    self.arm.in_int[index] = v
                elif name.startswith("input_double_register_"):
                    self.arm.in_double[index] = v
            if "input_int_register_0" in values:
                self.arm.last_write = time.monotonic()
            if values.get("input_int_register_0") == SERVOJ:
                self.arm.servos += 1


def _lines(sock: socket.socket):
    buf = b""
    while True:
        chunk = sock.recv(4096)
        if not chunk:
            return
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            yield line.decode(errors="replace").strip()


def serve_dashboard(arm: Arm, sock: socket.socket) -> None:
    try:
        sock.sendall(b"Connected: Universal Robots Dashboard Server\n")
        for line in _lines(sock):
            cmd = line.lower()
            if cmd == "polyscopeversion":
                answer = "URSoftware {}.{}.{}.{} (Dec 01 2020)".format(*VERSION)
            elif cmd == "stop":
                with arm.lock:
                    arm.stop_program()
                answer = "Stopped"
            elif cmd == "is in remote control":
                answer = "true"
            elif cmd == "safetystatus":
                answer = "Safetystatus: " + {NORMAL: "NORMAL", PROTECTIVE_STOP: "PROTECTIVE_STOP"}.get(
                    arm.safety, "FAULT"
                )
            elif cmd == "unlock protective stop":
                with arm.lock:
                    arm.safety = NORMAL
                answer = "Protective stop releasing"
            elif cmd == "quit":
                sock.sendall(b"Disconnected\n")
                return
            else:
                answer = f"could not understand: '{line}'"
            sock.sendall(answer.encode() + b"\n")
    except OSError:
        pass
    finally:
        sock.close()


def serve_script(arm: Arm, sock: socket.socket) -> None:
    """Programs arrive as text: 'def name():' ... a line 'end' at column 0."""
    text = ""
    try:
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                return
            text += chunk.decode(errors="replace")
            while "def " in text and "\nend\n" in text[text.index("def ") :]:
                start = text.index("def ")
                stop = text.index("\nend\n", start) + 5
                program, text = text[start:stop], text[stop:]
                if program.startswith("def rtde_control():") and "servoj(" in program:
                    arm.start_program(program)
    except OSError:
        pass
    finally:
        sock.close()


def listen(host: str, port: int, handler, *args) -> socket.socket:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((host, port))
    srv.listen(8)

    def accept():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            threading.Thread(target=handler, args=(*args, conn), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    return srv


def run_arm(host: str, q0) -> int:
    arm, stop = Arm(q0), StopFlag()  # set by the SIGTERM handler: no lock
    servers = [listen(host, 30004, lambda a, s: RtdeClient(a, s).serve(), arm)]
    servers.append(listen(host, 29999, serve_dashboard, arm))
    servers += [listen(host, port, serve_script, arm) for port in (30002, 30003)]
    signal.signal(signal.SIGUSR1, lambda *_: arm.fault(PROTECTIVE_STOP))
    signal.signal(signal.SIGUSR2, lambda *_: arm.fault(ROBOT_EMERGENCY_STOP))
    signal.signal(signal.SIGTERM, stop.on_signal)
    print("ready", flush=True)
    loop = threading.Thread(target=arm.run, args=(stop,), daemon=True)
    loop.start()
    reported = 0
    while not stop.wait(0.05):
        if arm.servos != reported:
            reported = arm.servos
            print(f"servo {reported} q {' '.join(f'{v:.5f}' for v in arm.q)}", file=sys.stderr, flush=True)
    for s in servers:
        s.close()
    return 0


def run_hand(folder: str, channel: str) -> int:
    """The SIH hand's robot side: status at 100 Hz at the last commanded position, a heartbeat at 10 Hz."""
    from qdgrasp.platforms import load_platform
    from qdgrasp.platforms.transports import sih_can
    from qdgrasp.platforms.transports.links import open_link

    p = load_platform(folder).with_endpoints(can_channel=channel)
    g, lim = p.gripper, p.description.joint_limits
    lower, upper = [lim[j][0] for j in g.actuated], [lim[j][1] for j in g.actuated]
    hand = open_link(p.config.driver.transports["hand"], len(g.actuated), lower, upper, server=True)
    stop = StopFlag()
    signal.signal(signal.SIGTERM, stop.on_signal)
    q = (np.array(lower) + np.array(upper)) / 2
    print("ready", flush=True)
    tick = 0
    while not stop.wait(0.01):
        if hand.latest is not None:
            q = hand.latest.q
        hand.publish(q, np.zeros_like(q), q, np.zeros_like(q), False)
        if tick % 10 == 0:
            hand.publish_heartbeat(sih_can.OPERATIONAL)
        tick += 1
    hand.close()
    return 0


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ur_fake.py")
    sub = parser.add_subparsers(dest="what", required=True)
    arm = sub.add_parser("arm")
    arm.add_argument("--host", required=True)
    arm.add_argument("--q0", type=float, nargs=6, default=Q0)
    hand = sub.add_parser("hand")
    hand.add_argument("--platform", required=True)
    hand.add_argument("--can-channel", required=True)
    parser.add_argument("--parent", type=int, help="exit when this process dies (Linux)")
    args = parser.parse_args(argv)
    if args.parent:
        from qdgrasp.sim.process import die_with_parent

        die_with_parent(args.parent)
    if args.what == "arm":
        return run_arm(args.host, args.q0)
    return run_hand(args.platform, args.can_channel)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
