"""The one exception hierarchy of qdgrasp.

Every error says what failed, where, and what to do; callers catch ``QDGraspError`` to handle any of them.
"""


class QDGraspError(Exception):
    """Base class of every error raised on purpose by qdgrasp."""


class ConfigError(QDGraspError, ValueError):
    """A configuration file (platform, tree, mission, object) is invalid.

    ``file``, ``line`` and ``field`` locate the problem; the message names what was expected and what was found.
    """

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None, field: str | None = None):
        self.file, self.line, self.field = file, line, field
        where = ":".join(str(p) for p in (file, line) if p is not None)
        prefix = f"{where}: " if where else ""
        at = f"field '{field}': " if field else ""
        super().__init__(f"{prefix}{at}{message}")


class NotFoundError(QDGraspError, KeyError):
    """A name (platform, object, behaviour, backend) is not registered; the message lists what is."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want the sentence as written
        return str(self.args[0]) if self.args else ""


class KinematicsError(QDGraspError):
    """Bad input to a kinematics or collision query (wrong shape, NaN, unknown frame)."""


class DriverError(QDGraspError):
    """A robot driver lost its connection, refused a command or found the robot in a fault state."""


class PerceptionError(QDGraspError):
    """A frame or a perception query cannot be processed (empty depth, wrong intrinsics, object not in view)."""


class CameraLostError(PerceptionError):
    """The camera sends no frames (stalled, unplugged, its process dead): perception cannot see, the arm must stop."""
