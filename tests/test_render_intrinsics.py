"""Where the rendered image's principal point is. A sphere on the camera's optical axis projects to a disc centred
on the principal point, so its silhouette's centroid measures it: the in-process renderer's frames report it in
their K (pybullet's rasteriser is off the projection by ``RASTER_OFFSET``), and the sim-server's camera process
renders ``as_configured`` so that its LCM frames, which a receiver reads with the configured intrinsics, have
exactly those. A decimated render (``decimate``: the live track's smaller image) is the full frame's kept pixels."""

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


def _disc_centre(client, cam, rendered_as, decimate: int = 1) -> tuple[np.ndarray, np.ndarray]:
    T = cam.pose()
    centre = T[:3, :3] @ [0.0, 0.0, 0.6] + T[:3, 3]  # 0.6 m along the optical axis
    shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.04, physicsClientId=client)
    body = pb.createMultiBody(baseVisualShapeIndex=shape, basePosition=centre.tolist(), physicsClientId=client)
    frame = render(client, rendered_as, T, noise="none", decimate=decimate)
    v, u = np.nonzero(frame.segmentation == body)
    pb.removeBody(body, physicsClientId=client)
    assert len(u) > 1000 / decimate**2, "the sphere is in view"
    return np.array([u.mean(), v.mean()]) + 0.5, frame.K[:2, 2]  # Frame's convention: pixel u spans [u, u + 1)


@pytest.mark.parametrize(("name", "camera"), _cameras())
def test_the_principal_point_is_where_the_frame_says(client, name, camera):
    cam = load_platform(name).config.cameras[camera]
    seen, reported = _disc_centre(client, cam, cam)
    assert np.abs(seen - reported).max() < 0.1, (seen, reported)
    seen, _ = _disc_centre(client, cam, as_configured(cam))
    assert np.abs(seen - [cam.cx, cam.cy]).max() < 0.1, (seen, (cam.cx, cam.cy))


@pytest.mark.parametrize("decimate", [2, 3])
@pytest.mark.parametrize(("name", "camera"), _cameras())
def test_a_decimated_render_is_the_full_frames_kept_pixels(client, name, camera, decimate):
    cam = load_platform(name).config.cameras[camera]
    seen, reported = _disc_centre(client, cam, cam, decimate)
    assert np.abs(seen - reported).max() < 0.15, (seen, reported)  # a smaller disc: its centre found less finely
    T = cam.pose()
    ball = pb.createMultiBody(
        baseVisualShapeIndex=pb.createVisualShape(pb.GEOM_SPHERE, radius=0.05, physicsClientId=client),
        basePosition=(T[:3, :3] @ [0.07, -0.04, 0.7] + T[:3, 3]).tolist(),
        physicsClientId=client,
    )
    small = render(client, cam, T, noise="none", decimate=decimate)
    kept = render(client, cam, T, noise="none").decimated(decimate)
    pb.removeBody(ball, physicsClientId=client)
    assert small.shape == kept.shape
    np.testing.assert_allclose(small.K, kept.K, atol=1e-9)
    both = (small.segmentation == ball) & (kept.segmentation == ball)
    either = (small.segmentation == ball) | (kept.segmentation == ball)
    assert both.sum() > 0.9 * either.sum(), "the same pixels see the ball"
    assert np.nanmax(np.abs(small.depth[both] - kept.depth[both])) < 0.002  # m: the same rays


def test_decimation_keeps_the_rays_of_the_kept_pixels():
    from qdgrasp.platforms.camera import Frame, pixels_to_world

    K = np.array([[600.0, 0, 321.3], [0, 590.0, 238.7], [0, 0, 1]])
    frame = Frame(np.zeros((480, 640, 3), np.uint8), np.full((480, 640), 0.8, np.float32), K, np.eye(4))
    small = frame.decimated(2)
    assert small.shape == (240, 320) and frame.decimated(1) is frame
    u, v = np.array([0, 17, 319]), np.array([0, 101, 239])
    np.testing.assert_allclose(
        pixels_to_world(u, v, np.full(3, 0.8), small.K, np.eye(4)),
        pixels_to_world(2 * u, 2 * v, np.full(3, 0.8), K, np.eye(4)),
    )
    with pytest.raises(ValueError, match="whole number"):
        frame.decimated(0)
