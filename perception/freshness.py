"""Camera freshness from the frames' own stamps: the one check, for every frame source, that perception sees the
scene as it is now.

A frame is stale when its stamp is more than ``max_age`` s older than the moment it was asked for, on the source's
clock (``source.now()`` where it has one, as a simulated camera's simulation time, else the wall clock every live
source stamps with): a frame taken after the request is fresh however long its rendering took. A camera
that delivers only stale frames, or none, for ``timeout`` s is lost: ``CameraLostError`` (failure code
``camera_lost``), never a hang and never an old picture taken for a new one. Sources bound each wait themselves:
``read(timeout=...)`` raises ``CameraLostError`` when nothing arrives in time.
"""

from __future__ import annotations

import time

from qdgrasp.errors import CameraLostError
from qdgrasp.platforms.camera import Frame, FrameSource

STALE_PAUSE = 0.005  # s between reads of a source that keeps returning stale frames at once (a recording)


class FreshFrames:
    """``source`` whose ``read()`` returns only fresh frames (see the module docstring); ``first_timeout`` for the
    first frame (a camera process starting beside the robot), ``timeout`` for each next one."""

    def __init__(
        self,
        source: FrameSource,
        *,
        max_age: float,
        timeout: float,
        first_timeout: float | None = None,
        name: str = "camera",
    ):
        self.source, self.max_age, self.timeout, self.name = source, max_age, timeout, name
        self.first_timeout = timeout if first_timeout is None else first_timeout
        self.now = getattr(source, "now", time.time)
        self._first = True
        self.stale = 0  # stale frames dropped so far

    def read(self, decimate: int = 1) -> Frame:
        """A fresh frame, every ``decimate``-th pixel (asked of the source only when > 1: any source reads whole)."""
        kw = {} if decimate == 1 else {"decimate": decimate}
        limit = self.first_timeout if self._first else self.timeout
        deadline = time.monotonic() + limit
        newest_age = None
        while (left := deadline - time.monotonic()) > 0:
            asked = self.now()
            try:
                frame = self.source.read(timeout=left, **kw)
            except CameraLostError:
                if newest_age is None:
                    raise
                break
            age = asked - frame.stamp
            if age <= self.max_age:
                self._first = False
                return frame
            self.stale += 1
            newest_age = age
            time.sleep(min(STALE_PAUSE, max(0.0, deadline - time.monotonic())))
        if newest_age is None:
            raise CameraLostError(f"{self.name}: no frame within {limit:g} s")
        raise CameraLostError(
            f"{self.name}: only stale frames for {limit:g} s (the newest stamped {newest_age:.2f} s ago; the limit is "
            f"{self.max_age:g} s): the camera stopped or its clock is wrong"
        )

    def close(self) -> None:
        self.source.close()


def fresh(
    source: FrameSource,
    camera,
    name: str,
    *,
    rate: float | None = None,
    max_age: float | None = None,
    first_timeout: float | None = None,
) -> FreshFrames:
    """``source`` checked against the platform camera's settings (``platforms.config.Camera``: ``max_age`` and
    ``timeout``, or their defaults from its ``rate``). ``rate``: the rate the source really runs at where it is
    another's (a sim-server's camera process, a RealSense's fps); ``max_age``: an explicit limit (a mission's)."""
    if rate is not None:
        camera = camera.model_copy(update={"rate": rate})
    age = camera.stale_after if max_age is None else max_age
    timeout = camera.timeout if camera.timeout is not None else max(camera.lost_after, 2.0 * age)
    return FreshFrames(source, max_age=age, timeout=timeout, first_timeout=first_timeout, name=f"camera '{name}'")
