"""Pose estimates drawn on the camera frame they were made from: what people look at to judge perception."""

from __future__ import annotations

import numpy as np


def annotate_estimate(frame, est) -> np.ndarray:
    """The camera frame (RGB) with the object's region tinted, the best pose's model points translucent (the object
    and its handle stay visible), the other hypotheses faint, the best pose's axes, and a caption on a dark band."""
    import cv2

    from qdgrasp.perception.geometry import model_geometry
    from qdgrasp.platforms.camera import project

    img = frame.rgb.copy()
    mask = est.segment.mask
    img[mask] = (0.5 * img[mask] + [0, 90, 0]).astype(np.uint8)
    g = model_geometry(est.object)
    points = g.points[g.sparse]

    def overlay(T: np.ndarray, colour, alpha: float) -> None:
        layer = img.copy()
        uv, z = project(points @ T[:3, :3].T + T[:3, 3], frame.K, frame.T_W_C)
        for u, v in uv[z > 0].astype(int):
            cv2.circle(layer, (int(u), int(v)), 1, colour, -1)
        img[:] = cv2.addWeighted(layer, alpha, img, 1 - alpha, 0)

    for h in est.hypotheses[1:]:
        overlay(h.T_W_O, (120, 160, 255), 0.25)
    T = est.best.T_W_O
    overlay(T, (255, 220, 0), 0.55)
    origin = T[:3, 3]
    axes = origin + 0.05 * T[:3, :3].T
    (o,), _ = project(origin[None], frame.K, frame.T_W_C)
    ends, _ = project(axes, frame.K, frame.T_W_C)
    for e, colour in zip(ends, [(255, 0, 0), (0, 255, 0), (0, 0, 255)], strict=True):
        cv2.line(img, tuple(int(c) for c in o), tuple(int(c) for c in e), colour, 2)
    text = f"{est.object}: agreement {est.best.score:.2f}, {len(est.hypotheses)} hypotheses (others faint)"
    scale, width = 0.5, img.shape[1] - 16
    while scale > 0.25 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] > width:
        scale -= 0.05  # shrink to fit the frame's width
    (_, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    img[: h + base + 10] = (0.35 * img[: h + base + 10]).astype(np.uint8)  # a dark band: white text reads on it
    cv2.putText(img, text, (8, h + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img
