"""Cost of Groot2 live monitoring: the time a tree tick takes at 50 Hz with the publisher attached and a client in
another process polling it at 20 Hz (statuses every poll, the blackboards every 4th), against the same tree and
tick log without the publisher, in the same run. Phases alternate (baseline, monitored, baseline, ...) so that load
from elsewhere on the machine falls on both alike. ``--monitor web``: the web monitor instead
(qdgrasp.skills.monitor.web), polled as its page does (the run and the task's state every 0.3 s) by another process.

The tree: ``--copies`` instances of a subtree of builtin behaviours (Waits of one tick, blackboard writes, a guard),
under a parallel, restarted when it ends: its statuses change every tick or two, the publisher's worst case.

``--missions N``: instead, N pairs of the demo mission (simulation, the real grasp tree), without monitors and with
both (the Groot2 publisher polled at 20 Hz by a client process, and the Rerun recorder), comparing the executive's
mean tick time (TaskResult.tick_ms); ``--only web``: the web monitor alone, polled as its page does.

    python bench/monitor.py [--seconds 10] [--phases 4] [--copies 6]
    python bench/monitor.py --missions 3
    python bench/monitor.py --monitor web
    python bench/monitor.py --missions 3 --only web
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import py_trees

from qdgrasp.skills.monitor.groot2 import Groot2Publisher
from qdgrasp.skills.monitor.web import WebMonitor
from qdgrasp.skills.tree import TickLogger, build, load_tree

PERIOD = 0.02  # 50 Hz, the executive's tick period

CLIENT = """
import random, struct, sys, time, zmq
port, seconds, hz, names = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4].encode()
socket = zmq.Context().socket(zmq.REQ)
socket.setsockopt(zmq.RCVTIMEO, 2000)
socket.setsockopt(zmq.LINGER, 0)
socket.connect(f"tcp://127.0.0.1:{port}")
def ask(*parts):
    global socket, worst, timeouts
    start = time.monotonic()
    try:
        socket.send_multipart(list(parts))
        ok = len(socket.recv_multipart()) == 2
        worst = max(worst, time.monotonic() - start)
        return ok
    except zmq.Again:  # no reply in 2 s: a new socket, as Groot2 does
        timeouts += 1
        socket.close()
        socket = zmq.Context.instance().socket(zmq.REQ)
        socket.setsockopt(zmq.RCVTIMEO, 2000)
        socket.setsockopt(zmq.LINGER, 0)
        socket.connect(f"tcp://127.0.0.1:{port}")
        return False
end, n, replies, worst, timeouts = time.monotonic() + seconds, 0, 0, 0.0, 0
while time.monotonic() < end:
    start = time.monotonic()
    replies += ask(struct.pack("<BBI", 2, ord("S"), random.getrandbits(32)))
    if n % 4 == 0:
        replies += ask(struct.pack("<BBI", 2, ord("B"), random.getrandbits(32)), names)
    n += 1
    time.sleep(max(0.0, 1 / hz - (time.monotonic() - start)))
    if seconds > 100:  # the mission mode: report as we go, the bench kills this client
        print(replies, worst, timeouts, flush=True)
print(replies, worst, timeouts)
"""


WEB_CLIENT = """
import json, sys, time, urllib.request
url, seconds = sys.argv[1], float(sys.argv[2])
end, replies, worst = time.monotonic() + seconds, 0, 0.0
while time.monotonic() < end:
    start = time.monotonic()
    try:
        run = json.load(urllib.request.urlopen(url + "api/run", timeout=5))
        if run["tasks"]:
            json.load(urllib.request.urlopen(url + f"api/task/{len(run['tasks']) - 1}", timeout=5))
            replies += 1
    except OSError:
        pass
    worst = max(worst, time.monotonic() - start)
    time.sleep(max(0.0, 0.3 - (time.monotonic() - start)))
    if seconds > 100:  # the mission mode: report as we go, the bench kills this client
        print(replies, worst, 0, flush=True)
print(replies, worst, 0)
"""


def web_client(url: str, seconds: float) -> subprocess.Popen:
    """A process that polls the web monitor as its page does."""
    return subprocess.Popen([sys.executable, "-c", WEB_CLIENT, url, str(seconds)], stdout=subprocess.PIPE, text=True)


def tree_file(folder: Path, copies: int) -> Path:
    instances = "\n".join(
        f"""          - subtree: work
            name: w{i}
            params: {{tag: {i}}}"""
        for i in range(copies)
    )
    text = f"""
    subtrees:
      work:
        params:
          tag: {{type: int, default: 0}}
        tree:
          sequence:
            memory: true
            children:
              - behaviour: SetBlackboard
                inputs: {{value: "${{tag}}"}}
                outputs: {{key: "{{value}}"}}
              - behaviour: Wait
                inputs: {{seconds: 0.02}}
              - guard:
                  condition: {{key: "{{value}}", exists: true}}
                  child: {{behaviour: Wait, inputs: {{seconds: 0.02}}}}
              - behaviour: Log
                inputs: {{message: "{{value}}", level: debug}}
    tree:
      parallel:
        name: bench
        policy: success_on_all
        children:
{instances}
    """
    path = folder / "bench.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def phase(spec, folder: Path, seconds: float, monitored: bool, kind: str = "groot") -> tuple[list[float], int]:
    """Tick times (s) of one phase and the replies the client got (0 without the monitor)."""
    py_trees.blackboard.Blackboard.clear()
    tree = py_trees.trees.BehaviourTree(build(spec))
    tree.setup()
    publisher = client = None
    if monitored and kind == "web":
        publisher = WebMonitor(port=0)
        publisher.attach(tree, spec)
        client = web_client(publisher.url, seconds)
        time.sleep(0.3)
    elif monitored:
        publisher = Groot2Publisher(tree, spec, port=0)
        names = ";".join([spec.id, *(f"w{i}" for i in range(len(spec.root.children)))])
        client = subprocess.Popen(
            [sys.executable, "-c", CLIENT, str(publisher.port), str(seconds), "20", names],
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(0.3)  # let the client connect before measuring
    times = []
    with TickLogger(folder / "ticks.jsonl").attach(tree):
        end = time.perf_counter() + seconds - (0.3 if monitored else 0.0)
        while time.perf_counter() < end:
            start = time.perf_counter()
            tree.tick()
            times.append(time.perf_counter() - start)
            time.sleep(max(0.0, PERIOD - (time.perf_counter() - start)))
    replies = 0
    if client is not None:
        out, _ = client.communicate(timeout=seconds + 10)
        replies = int(out.split()[0]) if out.strip() else 0
        if kind == "web":
            publisher.detach(tree)
        publisher.close()
    return times, replies


class Timed:
    """A monitor's own cost in the tick thread: its post-tick handler, timed (the rest is GIL contention)."""

    def __init__(self, inner):
        self.inner, self.times = inner, []

    def attach(self, tree, spec) -> None:
        self.inner.attach(tree, spec)
        handler = tree.post_tick_handlers[-1]

        def timed(t):
            start = time.perf_counter()
            handler(t)
            self.times.append(time.perf_counter() - start)

        tree.post_tick_handlers[-1] = timed
        self._pair = (handler, timed)

    def detach(self, tree) -> None:
        handler, timed = self._pair
        tree.post_tick_handlers[tree.post_tick_handlers.index(timed)] = handler
        self.inner.detach(tree)

    def close(self) -> None:
        self.inner.close()


def missions(pairs: int, only: str = "both") -> None:
    from qdgrasp.skills.mission import Executive, load_mission
    from qdgrasp.skills.monitor.rrd import RerunRecorder

    mission, path = load_mission("demo")
    base, mon = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(pairs):
            for monitored in (False, True) if i % 2 == 0 else (True, False):  # alternate: no order bias
                monitors, client = [], None
                if monitored:
                    if only in ("both", "rerun"):
                        monitors.append(Timed(RerunRecorder(Path(tmp) / f"demo{i}.rrd")))
                    if only == "web":
                        monitors.append(Timed(WebMonitor(port=0)))
                        client = web_client(monitors[-1].inner.url, 600)
                    if only in ("both", "groot"):
                        monitors.append(Timed(Groot2Publisher(port=0)))
                        client = subprocess.Popen(
                            [sys.executable, "-c", CLIENT, str(monitors[-1].inner.port), "600", "20", "grasp;perceive"],
                            stdout=subprocess.PIPE,
                            text=True,
                        )
                try:
                    ex = Executive(
                        mission, path.stem, folder=path.parent, runs=tmp, progress=lambda *_: None, monitors=monitors
                    )
                    report = ex.run()
                finally:
                    if client is not None:
                        client.kill()
                        lines = client.communicate()[0].split("\n")
                        last = [line for line in lines if line.strip()][-1].split()
                        print(f"  client: {last[0]} replies, slowest {1e3 * float(last[1]):.0f} ms, {last[2]} timeouts")
                    for m in monitors:
                        m.close()
                (mon if monitored else base).append(report.results[0].tick_ms)
                for m in monitors:
                    q = statistics.quantiles(m.times, n=100)
                    print(
                        f"  {type(m.inner).__name__} handler: mean {1e3 * statistics.mean(m.times):.3f} ms, median "
                        f"{1e3 * q[49]:.3f}, p99 {1e3 * q[98]:.3f} over {len(m.times)} ticks"
                    )
                print(
                    f"pair {i + 1} {'monitored' if monitored else 'baseline '}: {report.results[0].tick_ms:.3f} ms "
                    f"per tick over {report.results[0].ticks} ticks, {report.results[0].status}",
                    flush=True,
                )
    print(
        f"demo mission, mean tick: baseline {statistics.mean(base):.3f} ms, with {only} "
        f"{statistics.mean(mon):.3f} ms, added {statistics.mean(mon) - statistics.mean(base):+.3f} ms; "
        f"load {os.getloadavg()[0]:.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per phase")
    parser.add_argument("--phases", type=int, default=4, help="pairs of (baseline, monitored) phases")
    parser.add_argument("--copies", type=int, default=6, help="subtree instances (7 nodes each with the guard)")
    parser.add_argument("--missions", type=int, default=0, help="pairs of demo missions instead (see above)")
    parser.add_argument(
        "--only", choices=("both", "groot", "rerun", "web"), default="both", help="monitors (--missions)"
    )
    parser.add_argument("--monitor", choices=("groot", "web"), default="groot", help="the monitor of the tree phases")
    parser.add_argument("--out", type=Path, help="write the tree phases' tick times as JSON here")
    args = parser.parse_args()
    if args.missions:
        return missions(args.missions, args.only)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = load_tree(tree_file(folder, args.copies))
        nodes = sum(1 for _ in spec.walk())
        base, mon, replies = [], [], 0
        for i in range(args.phases):
            b, _ = phase(spec, folder, args.seconds, monitored=False)
            m, r = phase(spec, folder, args.seconds, monitored=True, kind=args.monitor)
            base += b
            mon += m
            replies += r
            print(
                f"phase {i + 1}: baseline {1e3 * statistics.mean(b):.3f} ms, monitored {1e3 * statistics.mean(m):.3f}"
                f" ms per tick ({r} replies)",
                flush=True,
            )

    def stats(ts: list[float]) -> str:
        q = statistics.quantiles(ts, n=100)
        return f"mean {1e3 * statistics.mean(ts):.3f} ms, median {1e3 * q[49]:.3f}, p99 {1e3 * q[98]:.3f}"

    print(f"tree: {nodes} nodes; {len(base)} + {len(mon)} ticks at 50 Hz; load {os.getloadavg()[0]:.1f}")
    print(f"baseline : {stats(base)}")
    client = "20 Hz client" if args.monitor == "groot" else "page-like client (every 0.3 s)"
    print(f"monitored ({args.monitor}): {stats(mon)}  ({replies} replies to the {client})")
    print(
        f"added per tick: {1e3 * (statistics.mean(mon) - statistics.mean(base)):+.3f} ms (mean), "
        f"{1e3 * (statistics.median(mon) - statistics.median(base)):+.3f} ms (median); goal <= 1 ms"
    )
    if args.out:

        def summary(ts: list[float]) -> dict:
            q = statistics.quantiles(ts, n=100)
            return {
                "ticks": len(ts),
                "mean_ms": 1e3 * statistics.mean(ts),
                "median_ms": 1e3 * q[49],
                "p99_ms": 1e3 * q[98],
            }

        result = {"monitor": args.monitor, "nodes": nodes, "replies": replies, "load": os.getloadavg()}
        args.out.write_text(json.dumps({**result, "baseline": summary(base), "monitored": summary(mon)}, indent=1))


if __name__ == "__main__":
    main()
