"""Where the rendered image's principal point is. A sphere on the camera's optical axis projects to a disc centred
on the principal point, so its silhouette's centroid measures it: the in-process renderer's frames report it in
their K (pybullet's rasteriser is off the projection by ``RASTER_OFFSET``), and the sim-server's camera process
renders ``as_configured`` so that its LCM frames, which a receiver reads with the configured intrinsics, have
exactly those."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from qdgrasp.platforms import available, load_platform
from qdgrasp.sim.camera import as_configured, render


def _cameras():
    return [(n, c) for n in available() for c, cam in load_platform(n).config.cameras.items() if not cam.on_link]


@pytest.fixture
def client():
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(cid)


def _disc_centre(client, cam, rendered_as) -> tuple[np.ndarray, np.ndarray]:
    T = cam.pose()
    centre = T[:3, :3] @ [0.0, 0.0, 0.6] + T[:3, 3]  # 0.6 m along the optical axis
    shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.04, physicsClientId=client)
    body = pb.createMultiBody(baseVisualShapeIndex=shape, basePosition=centre.tolist(), physicsClientId=client)
    frame = render(client, rendered_as, T, noise="none")
    v, u = np.nonzero(frame.segmentation == body)
    pb.removeBody(body, physicsClientId=client)
    assert len(u) > 1000, "the sphere is in view"
    return np.array([u.mean(), v.mean()]) + 0.5, frame.K[:2, 2]  # Frame's convention: pixel u spans [u, u + 1)


@pytest.mark.parametrize(("name", "camera"), _cameras())
def test_the_principal_point_is_where_the_frame_says(client, name, camera):
    cam = load_platform(name).config.cameras[camera]
    seen, reported = _disc_centre(client, cam, cam)
    assert np.abs(seen - reported).max() < 0.1, (seen, reported)
    seen, _ = _disc_centre(client, cam, as_configured(cam))
    assert np.abs(seen - [cam.cx, cam.cy]).max() < 0.1, (seen, (cam.cx, cam.cy))
