"""Artefacts of a multi-view photogrammetry reconstruction (the paper's capture), applied to a fused cloud.

Structure-from-motion / multi-view-stereo clouds of plants (`shared/notes/safflower-morphology.md`, depth
sensing facts) show ~1-2 mm isotropic error, holes where thin parts overlap (matching fails between two
surfaces a few millimetres apart), spurious points along silhouettes (background colour bleeding into the
object's edge, reconstructed a few millimetres outside it) and floating outliers. `PhotogrammetryConfig`
sets their sizes; `photogrammetry_artifacts` applies them to a labelled cloud (numpy + scipy, no MuJoCo).
Added points take the label and head of the true point they came from (floaters: the nearest one), as an
annotator labelling the reconstruction would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["PhotogrammetryConfig", "photogrammetry_artifacts"]


@dataclass(frozen=True)
class PhotogrammetryConfig:
    """Artefact sizes (lengths in metres, fractions of the input point count).

    Attributes:
        sigma_m: range of the isotropic Gaussian position error (drawn per cloud).
        hole_radius_m: a point with a point of another organ or head this close may fall in a hole.
        hole_prob: probability that such a point is dropped.
        silhouette_fraction: share of boundary points that get a spurious copy outside the surface.
        silhouette_offset_m: range of that copy's offset.
        floater_fraction: share of floating outliers added inside the cloud's grown bounding box.
    """

    sigma_m: tuple[float, float] = (0.0008, 0.002)
    hole_radius_m: float = 0.003
    hole_prob: float = 0.6
    silhouette_fraction: float = 0.15
    silhouette_offset_m: tuple[float, float] = (0.002, 0.008)
    floater_fraction: float = 0.005


def photogrammetry_artifacts(
    points: np.ndarray,
    labels: np.ndarray,
    instance: np.ndarray,
    rng: np.random.Generator,
    cfg: PhotogrammetryConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Apply photogrammetry artefacts to a labelled cloud.

    Args:
        points: (M, 6) float32 xyz metres + rgb 0..1.
        labels: (M,) int64 organ class; instance: (M,) int64 head id (-1 none).
        rng: source of randomness.
        cfg: artefact sizes (defaults when None).

    Returns:
        (points (M', 6) float32, labels (M',) int64, instance (M',) int64).
    """
    cfg = cfg or PhotogrammetryConfig()
    if len(points) < 8:
        return points, labels, instance
    xyz = points[:, :3].astype(np.float64)
    tree = cKDTree(xyz)
    # holes between thin overlapping parts of different organs or heads
    pairs = tree.query_pairs(cfg.hole_radius_m, output_type="ndarray")
    clash = np.zeros(len(xyz), dtype=bool)
    if len(pairs):
        diff = (labels[pairs[:, 0]] != labels[pairs[:, 1]]) | (instance[pairs[:, 0]] != instance[pairs[:, 1]])
        clash[pairs[diff].ravel()] = True
    keep = ~(clash & (rng.random(len(xyz)) < cfg.hole_prob))
    # spurious silhouette points: copies of boundary points (sparse neighbourhoods) pushed outward
    count = np.asarray(tree.query_ball_point(xyz, 0.005, return_length=True))
    boundary = np.flatnonzero(count <= np.quantile(count, 0.25))
    src = boundary[rng.random(len(boundary)) < cfg.silhouette_fraction]
    _, nn = tree.query(xyz[src], k=min(8, len(xyz)))
    centre = xyz[nn].mean(axis=1)
    out_dir = xyz[src] - centre
    out_dir /= np.maximum(np.linalg.norm(out_dir, axis=1, keepdims=True), 1e-9)
    spur = points[src].copy()
    spur[:, :3] = xyz[src] + out_dir * rng.uniform(*cfg.silhouette_offset_m, (len(src), 1))
    spur[:, 3:6] = spur[:, 3:6] * 0.5 + rng.uniform(0.2, 0.6, (len(src), 1)) * 0.5  # background bleed
    # floaters inside the grown bounding box, labelled like their nearest true point
    n_float = int(round(cfg.floater_fraction * len(xyz)))
    lo, hi = xyz.min(axis=0) - 0.02, xyz.max(axis=0) + 0.02
    fxyz = rng.uniform(lo, hi, (n_float, 3))
    _, fnn = tree.query(fxyz, k=1)
    floaters = np.concatenate([fxyz, rng.uniform(0.0, 1.0, (n_float, 3))], axis=1)
    out = np.concatenate([points[keep], spur, floaters.astype(np.float32)])
    out_labels = np.concatenate([labels[keep], labels[src], labels[fnn]])
    out_inst = np.concatenate([instance[keep], instance[src], instance[fnn]])
    out[:, :3] += rng.normal(0.0, rng.uniform(*cfg.sigma_m), (len(out), 3))
    return out.astype(np.float32), out_labels.astype(np.int64), out_inst.astype(np.int64)
