"""RealSense D4xx-like depth noise: applied to ideal depth by the simulated cameras and the benchmarks, and the
axial sigma perception weighs depth residuals with. A property of the camera (``config.Camera.depth_noise``)."""

from __future__ import annotations

import numpy as np

NOISE_K = {"none": 0.0, "d435": 3.6e-3, "d455": 1.9e-3}  # axial sigma = k z^2, 1/m
SCALE_BIAS = 0.0019  # a stock D435 read 980.7 mm at 1 m


def depth_sigma(z: np.ndarray | float, kind: str = "d435") -> np.ndarray | float:
    """Axial standard deviation (m) of a depth reading at ``z`` metres."""
    return NOISE_K[kind] * np.asarray(z) ** 2


def add_depth_noise(depth: np.ndarray, fx: float, fy: float, kind: str, rng: np.random.Generator) -> np.ndarray:
    """D4xx-like depth: axial noise k z^2, a small scale bias, 1 mm quantisation, dropouts at grazing incidence.

    Returns a new array; NaN marks pixels without a depth reading, as the RealSense SDK's zero does.
    """
    if kind not in NOISE_K:
        raise ValueError(f"unknown depth noise '{kind}'; known: {sorted(NOISE_K)}")
    z = depth.copy()
    valid = np.isfinite(z)
    sigma = depth_sigma(z, kind)
    z[valid] = z[valid] * (1.0 - SCALE_BIAS) + rng.normal(0.0, 1.0, valid.sum()) * sigma[valid]
    z = np.round(z * 1000.0) / 1000.0
    # incidence from the depth gradient: steep surfaces return no depth (and so do a few random pixels)
    far = np.nanmax(depth) if valid.any() else 4.0
    gy, gx = np.gradient(np.where(valid, depth, far))
    zx, zy = gx * fx / np.maximum(depth, 1e-6), gy * fy / np.maximum(depth, 1e-6)
    cos_incidence = 1.0 / np.sqrt(1.0 + zx**2 + zy**2)
    drop = (cos_incidence < 0.15) | (rng.random(z.shape) < 0.002)
    z[drop | ~valid] = np.nan
    return z
