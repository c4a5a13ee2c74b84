"""Pictures: a repertoire (archive heatmaps, a 3-D view of its grasps), a camera frame with the perceived object,
and a planned grasp's joint trajectory."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qdgrasp.skills.grasp.repertoire import Repertoire


def plot_repertoire(rep: Repertoire, out: str | Path) -> Path:
    out = Path(out)
    d = np.array([t.descriptor for t in rep.trajectories]).reshape(-1, 3)
    q = np.array([t.quality for t in rep.trajectories])
    lower = np.array(rep.meta.get("archive_lower", d.min(axis=0) if len(d) else [0, 0, 0]))
    upper = np.array(rep.meta.get("archive_upper", d.max(axis=0) if len(d) else [1, 1, 1]))
    shape = rep.meta.get("archive_shape", [10, 10, 10])
    fig = plt.figure(figsize=(15, 4.6))
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        ax = fig.add_subplot(1, 4, k + 1)
        counts, xe, ye = np.histogram2d(
            d[:, i], d[:, j], bins=[shape[i], shape[j]], range=[[lower[i], upper[i]], [lower[j], upper[j]]]
        )
        best, _, _ = np.histogram2d(d[:, i], d[:, j], bins=[xe, ye], weights=q)
        mean_q = np.where(counts > 0, best / np.maximum(counts, 1), np.nan)
        im = ax.imshow(
            mean_q.T,
            origin="lower",
            extent=[xe[0], xe[-1], ye[0], ye[-1]],
            cmap="viridis",
            vmin=0,
            vmax=1,
            aspect="auto",
        )
        ax.set_xlabel("xyz"[i] + " (m, object frame)")
        ax.set_ylabel("xyz"[j] + " (m)")
        ax.set_title(f"first touch {'xyz'[i]}{'xyz'[j]}: mean quality")
    fig.colorbar(im, ax=fig.axes, shrink=0.8, label="quality")
    ax3 = fig.add_subplot(1, 4, 4, projection="3d")
    try:
        from qdgrasp.objects import load_object

        pts = load_object(rep.object).mesh.sample(1500, seed=0)
        ax3.scatter(*pts.T, s=1, c="0.6")
    except Exception:  # the object may not be in this installation's catalogue: draw the grasps alone
        pass
    T_Osim_W = np.linalg.inv(rep.T_W_Osim)
    for t in rep.trajectories:
        T = T_Osim_W @ t.tcp_poses[max(t.closing_index, 0)]
        p, z = T[:3, 3], T[:3, 2]
        ax3.quiver(*(p - 0.05 * z), *(0.05 * z), color=plt.cm.viridis(t.quality), linewidth=0.8)
    ax3.set_title(f"{len(rep)} grasps on {rep.object} ({rep.platform})")
    ax3.set_box_aspect((1, 1, 1))
    fig.suptitle(f"repertoire {rep.platform} / {rep.object}: {len(rep)} trajectories, synergies {rep.synergies}")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_history(runs: dict[str, list], out: str | Path, title: str) -> Path:
    """Successful cells vs evaluations for several algorithms (the benchmark's figure)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, hist in runs.items():
        h = np.array(hist)
        ax.plot(h[:, 0], h[:, 1], label=name)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("successful cells")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)


def draw_estimate(frame, est, out: str | Path) -> Path:
    """``perception.draw.annotate_estimate`` written to ``out`` (PNG)."""
    import cv2

    from qdgrasp.perception.draw import annotate_estimate

    cv2.imwrite(str(out), annotate_estimate(frame, est)[..., ::-1])
    return Path(out)


def plot_plan(plan, platform, out: str | Path) -> Path:
    """Joint positions of a grasp plan over time (approach, reach, lift): one colour per joint across the segments,
    a legend, and each joint's limits as dashed lines of its colour."""
    fig, ax = plt.subplots(figsize=(10, 4.5))
    colours = plt.get_cmap("tab10").colors
    lim = platform.limits
    t0 = 0.0
    for k, (seg, name) in enumerate(((plan.approach, "approach"), (plan.reach, "reach"), (plan.lift, "lift"))):
        for j, joint in enumerate(platform.arm_joints):
            ax.plot(t0 + seg.t, seg.q[:, j], lw=1.4, color=colours[j % 10], label=joint if k == 0 else None)
        ax.axvline(t0, color="0.6", lw=0.8)
        ax.text(t0 + 0.02, 0.98, name, transform=ax.get_xaxis_transform(), va="top", fontsize=8)
        t0 += seg.duration
    for j in range(len(platform.arm_joints)):
        for bound in (lim.lower[j], lim.upper[j]):
            ax.axhline(bound, color=colours[j % 10], lw=0.7, ls="--", alpha=0.5)
    q = np.concatenate([plan.approach.q, plan.reach.q, plan.lift.q])
    span = q.max() - q.min()
    ax.set_ylim(q.min() - 0.3 * span - 0.1, q.max() + 0.3 * span + 0.1)  # the motion, and the limits near it
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint position (rad); dashed: limits")
    ax.set_title(f"{platform.name}: grasp with synergy '{plan.synergy}' ({plan.duration:.1f} s)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)
