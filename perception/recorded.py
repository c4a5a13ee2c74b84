"""Frames recorded to a folder and played back: a mission's camera kept for later (``FrameRecorder`` wraps any
frame source), and a recorded folder as a frame source of its own (``RecordedCamera``), so perception can be
re-run, debugged and benchmarked on exactly what a robot saw.

Played back, a recording keeps its pace: each frame is due its recorded interval after the one before, and is stamped
when it is due (the stamps replayed relative to now, so the freshness checks and the tracker see a live camera); a
reader slower than the recording makes the replay slip, as a paused camera's would, never deliver old frames.

A folder holds ``frames.jsonl`` (one line per frame: index, stamp, K, T_W_C) and per frame ``NNNNNN_rgb.png``
(8-bit colour) and ``NNNNNN_depth.png`` (16-bit millimetres, 0 = no reading: what depth cameras deliver).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from qdgrasp.errors import CameraLostError, NotFoundError, PerceptionError
from qdgrasp.platforms.camera import Frame, FrameSource

INDEX = "frames.jsonl"


def write_frame(folder: Path, index: int, frame: Frame) -> None:
    """Append one frame to a recording folder."""
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{index:06d}_rgb.png"), np.ascontiguousarray(frame.rgb[..., ::-1]))
    mm = np.where(np.isfinite(frame.depth), np.clip(np.round(frame.depth * 1000.0), 0, 65535), 0).astype(np.uint16)
    cv2.imwrite(str(folder / f"{index:06d}_depth.png"), mm)
    record = {
        "index": index,
        "stamp": frame.stamp,
        "K": np.asarray(frame.K).tolist(),
        "T_W_C": np.asarray(frame.T_W_C).tolist(),
    }
    with open(folder / INDEX, "a") as f:
        f.write(json.dumps(record) + "\n")


class FrameRecorder:
    """A frame source that records every frame it passes on (at most ``limit``: a long mission is not a full disk)."""

    def __init__(self, source: FrameSource, folder: Path, limit: int = 2000):
        self.source, self.folder, self.limit = source, Path(folder), limit
        self.count = 0

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame:
        """The source's next frame, recorded as read (a decimated one with its own intrinsics)."""
        kw = ({} if timeout is None else {"timeout": timeout}) | ({} if decimate == 1 else {"decimate": decimate})
        frame = self.source.read(**kw)
        if self.count < self.limit:
            write_frame(self.folder, self.count, frame)
            self.count += 1
        return frame

    def now(self) -> float:
        return getattr(self.source, "now", time.time)()

    def close(self) -> None:
        self.source.close()


class RecordedCamera:
    """A recorded folder as a frame source: frames in order, each ``read()`` the next at its recorded pace, stamped
    relative to now (see the module docstring); after the last, ``loop`` starts again, else ``CameraLostError``
    (the recording ended, as a camera that stopped)."""

    def __init__(self, folder: Path, loop: bool = False):
        self.folder, self.loop = Path(folder), loop
        index = self.folder / INDEX
        if not index.exists():
            raise NotFoundError(f"{self.folder}: no {INDEX}: not a frame recording (FrameRecorder writes one)")
        self.records = []
        for n, line in enumerate(index.read_text().splitlines(), 1):
            try:
                self.records.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise PerceptionError(f"{index}:{n}: not a JSON record ({exc.msg})") from None
        if not self.records:
            raise PerceptionError(f"{index}: the recording holds no frame")
        self.position = 0
        self._offset: float | None = None  # now minus the recorded stamps: the replay's clock

    def __len__(self) -> int:
        return len(self.records)

    def read(self, timeout: float | None = None, decimate: int = 1) -> Frame:
        """The next frame, when it is due (waiting at most ``timeout`` s for it), every ``decimate``-th pixel."""
        if self.position >= len(self.records):
            if not self.loop:
                raise CameraLostError(f"{self.folder}: the recording ended after {len(self.records)} frames")
            self.position, self._offset = 0, None
        r = self.records[self.position]
        self.position += 1
        stamp = self._due(float(r["stamp"]), timeout)
        stem = self.folder / f"{r['index']:06d}"
        bgr = cv2.imread(f"{stem}_rgb.png", cv2.IMREAD_COLOR)
        mm = cv2.imread(f"{stem}_depth.png", cv2.IMREAD_UNCHANGED)
        if bgr is None or mm is None or mm.dtype != np.uint16:
            raise PerceptionError(f"{stem}_rgb.png / _depth.png: missing or not 8-bit colour and 16-bit depth")
        depth = np.where(mm > 0, mm.astype(np.float32) / 1000.0, np.nan).astype(np.float32)
        return Frame(bgr[..., ::-1].copy(), depth, np.array(r["K"]), np.array(r["T_W_C"]), stamp).decimated(decimate)

    def _due(self, recorded: float, timeout: float | None) -> float:
        """Wait until the frame recorded at ``recorded`` is due; its stamp on the replay's clock."""
        now = time.time()
        if self._offset is None:
            self._offset = now - recorded
        due = recorded + self._offset
        if due > now:
            time.sleep(due - now if timeout is None else min(due - now, timeout))
        else:
            self._offset += now - due  # late: the replay slips rather than hand on an old frame
        return recorded + self._offset

    def close(self) -> None:
        pass
