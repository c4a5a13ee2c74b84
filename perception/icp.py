"""Point-to-plane ICP of observed world points onto a model surface, batched over pose hypotheses (torch, CPU).

Correspondences are made in the object frame (the model's nearest-point field or k-d tree is built once), only with
model points whose normal faces the camera, and within a distance gate that tightens from iteration to iteration.
"""

from __future__ import annotations

import numpy as np

from qdgrasp.perception.geometry import FIELD_K, ModelGeometry
from qdgrasp.perception.threads import torch

# the first, wide gates only translate: from a rough placement, rotations fitted to far correspondences diverge
TRANSLATION_GATES = (0.06, 0.045)
COARSE_GATES = (*TRANSLATION_GATES, 0.03, 0.02, 0.015, 0.01, 0.007)
FINE_GATES = (0.012, 0.008, 0.005, 0.004, 0.004)
MAX_TURN = 0.25  # rad per iteration
TREE_WORKERS = 1  # threads of the k-d tree's queries: one per process, as torch (qdgrasp/threads.py)


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (...,3,3) of rotation vectors (...,3) (Rodrigues)."""
    theta = torch.linalg.norm(w, dim=-1, keepdim=True)
    k = w / torch.clamp(theta, min=1e-12)
    K = torch.zeros(*w.shape[:-1], 3, 3, dtype=w.dtype)
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - K.transpose(-1, -2)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    return torch.eye(3, dtype=w.dtype) + s * K + (1 - c) * (K @ K)


def icp(
    geom: ModelGeometry,
    points_W: np.ndarray,
    T_W_O: np.ndarray,
    camera_W: np.ndarray,
    gates=COARSE_GATES,
    exact: bool = False,
    dtype: torch.dtype = torch.float64,
    candidates: int = FIELD_K,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine poses (H,4,4) so that ``points_W`` (M,3) lie on the model surface.

    Returns the poses, the fraction of points within the last gate, and their RMS distance (m), per hypothesis.
    ``exact`` queries the k-d tree (final refinement); otherwise the voxel field (bulk refinement, where float32
    halves the memory traffic). ``candidates``: how many of the nearest samples may serve as the correspondence.
    """
    T = torch.as_tensor(np.asarray(T_W_O), dtype=dtype)
    P = torch.as_tensor(np.asarray(points_W), dtype=dtype)
    cam_W = torch.as_tensor(np.asarray(camera_W), dtype=dtype)
    model_p, model_n = geom.torch_points.to(dtype), geom.torch_normals.to(dtype)
    H, M = len(T), len(P)
    eye6 = 1e-7 * torch.eye(6, dtype=T.dtype)
    for gate in gates:
        R, t = T[:, :3, :3], T[:, :3, 3]
        p = (P[None] - t[:, None]) @ R  # object frame: R^T (p - t)
        cam = ((cam_W - t)[:, None] @ R)[:, 0]
        if exact:
            dist, idx = geom.tree.query(
                p.reshape(-1, 3).numpy(), k=FIELD_K, distance_upper_bound=gate, workers=TREE_WORKERS
            )
            inside = torch.as_tensor(np.isfinite(dist).reshape(H, M, FIELD_K))
            idx = torch.as_tensor(np.minimum(idx, len(geom.points) - 1).reshape(H, M, FIELD_K))
        else:
            idx, inside = geom.nearest_torch(p.double() if dtype != torch.float64 else p)
            k = 1 if gate in TRANSLATION_GATES else candidates
            idx, inside = idx[..., :k], inside[..., None].expand(H, M, k)
        # the nearest camera-facing candidate: the far face of a thin wall is never what the camera saw
        qk, nk = model_p[idx], model_n[idx]
        dk = torch.linalg.norm(p[:, :, None] - qk, dim=-1)
        facing = ((cam[:, None, None] - qk) * nk).sum(-1) > 0
        dk = torch.where(inside & facing, dk, torch.full_like(dk, float("inf")))
        d, pick = dk.min(dim=-1)
        q = torch.gather(qk, 2, pick[..., None, None].expand(H, M, 1, 3))[:, :, 0]
        n = torch.gather(nk, 2, pick[..., None, None].expand(H, M, 1, 3))[:, :, 0]
        diff = p - q
        w = (d < gate).to(T.dtype)
        r = (diff * n).sum(-1)
        J = torch.cat([torch.cross(p, n, dim=-1), n], dim=-1)
        Jw = J * w[..., None]
        A = Jw.transpose(1, 2) @ J
        # Levenberg-Marquardt damping: flat or round surfaces leave directions unconstrained (sliding along a box
        # face, spinning a can); without it float noise in those directions makes huge steps
        A = A + (1e-3 * A.diagonal(dim1=1, dim2=2).mean(dim=1)[:, None, None] + 1e-9) * eye6 / eye6[0, 0]
        b = (Jw * r[..., None]).sum(dim=1)
        ok = w.sum(dim=1) >= 12
        delta = torch.zeros(H, 6, dtype=T.dtype)
        if gate in TRANSLATION_GATES:
            delta[ok, 3:] = torch.linalg.solve(A[ok][:, 3:, 3:], -b[ok][:, 3:])
        else:
            delta[ok] = torch.linalg.solve(A[ok], -b[ok])
        delta[:, :3] *= torch.clamp(MAX_TURN / torch.linalg.norm(delta[:, :3], dim=1, keepdim=True), max=1.0)
        delta[:, 3:] *= torch.clamp(gate / torch.linalg.norm(delta[:, 3:], dim=1, keepdim=True), max=1.0)
        inv = torch.eye(4, dtype=T.dtype).repeat(H, 1, 1)  # dT^-1 for the motion delta of the object-frame points
        Rd = so3_exp(delta[:, :3])
        inv[:, :3, :3] = Rd.transpose(1, 2)
        inv[:, :3, 3] = -(Rd.transpose(1, 2) @ delta[:, 3:, None])[..., 0]
        T = T @ inv
    fitness = w.mean(dim=1)
    d = torch.where(w > 0, d, torch.zeros_like(d))
    rmse = torch.sqrt((w * d**2).sum(dim=1) / torch.clamp(w.sum(dim=1), min=1))
    return T.double().numpy(), fitness.double().numpy(), rmse.double().numpy()
