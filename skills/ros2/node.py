"""A ROS 2 node that runs qdgrasp missions and reports on them. Requires ROS 2 Jazzy (``rclpy``), which pip cannot
install: source ``/opt/ros/jazzy/setup.bash`` in the shell that runs ``python -m qdgrasp.skills.ros2.node``.

Interface (node name ``qdgrasp_executive``; std_msgs only, so nothing needs building):

- ``~/run`` (``std_msgs/String``, subscribed): a mission file path or built-in name (``demo``); starts it unless one
  is running. Optional ``path|seed=N`` sets the seed.
- ``~/halt`` (``std_msgs/Empty``, subscribed): halts the running mission; the robot stops.
- ``~/progress`` (``std_msgs/String``, published): the executive's progress lines.
- ``~/report`` (``std_msgs/String``, published, transient local): the mission report as JSON when it ends.

Nothing in qdgrasp imports this module: ROS stays an adapter at the edge.
"""

from __future__ import annotations

import json
import sys
import threading
from dataclasses import asdict

from qdgrasp.errors import QDGraspError


def _rclpy():
    try:
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import Empty, String
    except ImportError as exc:
        raise QDGraspError(
            "the ROS 2 adapter needs ROS 2 Jazzy's rclpy and std_msgs: source /opt/ros/jazzy/setup.bash first "
            "(they are not pip packages)"
        ) from exc
    return rclpy, Node, QoSProfile, DurabilityPolicy, Empty, String


def parse_request(text: str) -> tuple[str, int]:
    """``"missions/demo.yaml|seed=3"`` -> ("missions/demo.yaml", 3)."""
    path, _, options = text.strip().partition("|")
    seed = 0
    for opt in filter(None, options.split(",")):
        key, _, value = opt.partition("=")
        if key.strip() != "seed" or not value.strip().lstrip("-").isdigit():
            raise QDGraspError(f"unknown mission option {opt!r}; expected seed=N")
        seed = int(value)
    if not path:
        raise QDGraspError("empty mission request: send a mission path or name")
    return path, seed


def make_node():
    rclpy, Node, QoSProfile, DurabilityPolicy, Empty, String = _rclpy()
    from qdgrasp.skills.mission import Executive, load_mission

    class ExecutiveNode(Node):
        def __init__(self):
            super().__init__("qdgrasp_executive")
            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.progress_pub = self.create_publisher(String, "~/progress", 10)
            self.report_pub = self.create_publisher(String, "~/report", latched)
            self.create_subscription(String, "~/run", self.on_run, 10)
            self.create_subscription(Empty, "~/halt", self.on_halt, 10)
            self.executive = None
            self.thread = None

        def say(self, text: str) -> None:
            self.progress_pub.publish(String(data=str(text)))
            self.get_logger().info(str(text))

        def on_run(self, msg) -> None:
            if self.thread is not None and self.thread.is_alive():
                self.say("a mission is already running: halt it first")
                return
            try:
                path, seed = parse_request(msg.data)
                mission, file = load_mission(path)
            except QDGraspError as exc:
                self.say(f"error: {exc}")
                return
            self.executive = Executive(mission, file.stem, folder=file.parent, seed=seed, progress=self.say)
            self.thread = threading.Thread(target=self._run, daemon=True)
            self.thread.start()

        def _run(self) -> None:
            try:
                report = self.executive.run()
                text = json.dumps({**asdict(report), "ok": report.ok}, default=str)
            except QDGraspError as exc:
                text = json.dumps({"ok": False, "error": str(exc)})
            self.report_pub.publish(String(data=text))

        def on_halt(self, _msg) -> None:
            if self.executive is not None:
                self.executive.halt()
                self.say("halt requested")

    return rclpy, ExecutiveNode


def main() -> int:
    """Spin the node until Ctrl-C; without ROS 2 a one-line error (exit status 2), not a traceback."""
    try:
        rclpy, ExecutiveNode = make_node()
    except QDGraspError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rclpy.init()
    node = ExecutiveNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        if node.executive is not None:
            node.executive.halt()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
