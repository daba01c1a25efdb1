"""Matplotlib preview of a plant: whole plant (front and side) and a close-up of one head.

Software shading of the real triangles (Lambert + ambient on the vertex colours), painter's order;
no MuJoCo. Uses the non-interactive Agg backend.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from safflower_env.labels import STAGES
from safflower_env.plant.types import Plant


def _draw(
    ax, plant: Plant, azim_deg: float, elev_deg: float, mask: np.ndarray | None = None, title: str = ""
):
    from matplotlib.collections import PolyCollection  # heavy: figures only

    faces = plant.faces if mask is None else plant.faces[mask]
    v = plant.vertices.astype(np.float64)
    az, el = np.radians(azim_deg), np.radians(elev_deg)
    # camera basis: view direction from the camera towards the scene
    fwd = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.cross(right, fwd)
    tri = v[faces]  # (F, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    light = -fwd * 0.6 + up * 0.8
    light /= np.linalg.norm(light)
    lam = np.abs(nrm @ light)
    col = plant.vertex_colors[faces].mean(axis=1) / 255.0
    col = np.clip(col * (0.45 + 0.65 * lam[:, None]), 0, 1)
    depth = tri.mean(axis=1) @ fwd
    order = np.argsort(-depth)  # far first
    xy = np.stack([tri @ right, tri @ up], -1)[order]
    ax.add_collection(
        PolyCollection(xy, facecolors=col[order], edgecolors="none", linewidths=0, antialiased=False)
    )
    lo, hi = xy.reshape(-1, 2).min(0), xy.reshape(-1, 2).max(0)
    pad = 0.05 * float(max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_facecolor((0.93, 0.95, 0.98))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)


def render_preview(plant: Plant, path: str | os.PathLike, head: int | None = None, dpi: int = 110) -> Path:
    """Write a PNG with the whole plant from the front and the side plus a close-up of one head.

    Args:
        plant: the plant to draw.
        path: output PNG path.
        head: head id for the close-up; None picks the first harvestable head (else head 0).
        dpi: resolution of the figure.

    Returns:
        The written path.
    """
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # heavy: figures only

    path = Path(path)
    fig, axes = plt.subplots(1, 3, figsize=(12, 5.2), gridspec_kw={"width_ratios": [1, 1, 0.9]})
    stages = ", ".join(f"{s}:{sum(h.stage == s for h in plant.heads)}" for s in STAGES)
    _draw(axes[0], plant, -90, 8, title=f"front (seed {plant.seed}, {plant.height_m:.2f} m)")
    _draw(axes[1], plant, 0, 8, title=f"side ({len(plant.heads)} heads: {stages})")
    if plant.heads:
        if head is None:
            head = next((h.id for h in plant.heads if h.harvestable), 0)
        h = plant.heads[head]
        centre = h.picking_point
        tri_c = plant.vertices[plant.faces].mean(axis=1)
        near = np.linalg.norm(tri_c - centre, axis=1) < 0.045
        _draw(axes[2], plant, -60, 25, near, title=f"head {h.id} close-up ({h.stage})")
        pp = h.picking_point
        az, el = np.radians(-60), np.radians(25)
        right = np.array([-np.sin(az), np.cos(az), 0.0])
        fwd = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        up = np.cross(right, fwd)
        axes[2].plot([pp @ right], [pp @ up], marker="+", color="cyan", markersize=14, mew=2)
    else:
        axes[2].set_axis_off()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
