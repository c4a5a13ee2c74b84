"""A recorded camera plays back what was recorded: colour exactly, depth to the millimetre, intrinsics, pose and
stamps; a malformed or ended recording says so."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from qdgrasp.errors import CameraLostError, NotFoundError, PerceptionError
from qdgrasp.perception.recorded import INDEX, FrameRecorder, RecordedCamera
from qdgrasp.platforms.camera import Frame


class _Source:
    def __init__(self):
        self.n = 0

    def read(self) -> Frame:
        rng = np.random.default_rng(self.n)
        depth = rng.uniform(0.3, 3.0, (12, 16)).astype(np.float32)
        depth[0, 0] = np.nan
        T = np.eye(4)
        T[:3, 3] = [0.1 * self.n, 0.0, 1.0]
        K = np.array([[500.0, 0, 8.5], [0, 500.0, 6.5], [0, 0, 1]])
        self.n += 1
        return Frame(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8), depth, K, T, stamp=10.0 + 0.05 * self.n)

    def close(self) -> None:
        pass


def test_a_recording_plays_back_what_the_source_gave(tmp_path):
    recorder = FrameRecorder(_Source(), tmp_path / "frames", limit=3)
    seen = [recorder.read() for _ in range(4)]
    camera = RecordedCamera(tmp_path / "frames")
    assert len(camera) == 3  # the limit
    before = time.time()
    replays = [camera.read() for _ in seen[:3]]
    for original, replay in zip(seen[:3], replays, strict=True):
        assert (replay.rgb == original.rgb).all()
        assert np.allclose(replay.K, original.K) and np.allclose(replay.T_W_C, original.T_W_C)
        assert np.isnan(replay.depth[0, 0]) and np.nanmax(np.abs(replay.depth - original.depth)) <= 0.0005
    # the stamps replayed relative to now, at the recorded pace (or slower, never faster: a slow reader slips)
    assert before <= replays[0].stamp <= time.time()
    assert all(b.stamp - a.stamp >= 0.05 - 1e-6 for a, b in itertools.pairwise(replays))
    with pytest.raises(CameraLostError, match="ended after 3 frames"):
        camera.read()
    looping = RecordedCamera(tmp_path / "frames", loop=True)
    frames = [looping.read() for _ in range(4)]
    assert (frames[3].rgb == seen[0].rgb).all() and frames[3].stamp >= frames[2].stamp


def test_a_folder_that_is_not_a_recording_is_refused_clearly(tmp_path):
    with pytest.raises(NotFoundError, match="not a frame recording"):
        RecordedCamera(tmp_path)
    (tmp_path / INDEX).write_text('{"index": 0}\nnot json\n')
    with pytest.raises(PerceptionError, match=f"{INDEX}:2"):
        RecordedCamera(tmp_path)
    (tmp_path / INDEX).write_text('{"index": 0, "stamp": 1.0, "K": [], "T_W_C": []}\n')
    with pytest.raises(PerceptionError, match="missing"):
        RecordedCamera(tmp_path).read()
