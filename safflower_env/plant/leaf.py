"""The leaves of the procedural plant (`safflower_env.plant.generator`): lanceolate blades folded along the
midrib, arched with a drooping tip, spine-toothed margins (smaller and spinier towards the heads)."""

from __future__ import annotations

import math

import numpy as np

from safflower_env.labels import LEAF, NO_INSTANCE
from safflower_env.plant._build import _double_sided, _MeshBuilder
from safflower_env.plant.appearance import Palette
from safflower_env.plant.config import PlantConfig
from safflower_env.plant.geometry import grid_faces, normalize, quat_from_matrix
from safflower_env.plant.types import Collider


def _build_leaves(
    mb: _MeshBuilder,
    attach: np.ndarray,
    azimuth: np.ndarray,
    height_frac: np.ndarray,
    cfg: PlantConfig,
    tint: np.ndarray,
    rng: np.random.Generator,
    pal: Palette,
) -> list[Collider]:
    """All leaves at once: bases at `attach` (N, 3), pointing out along `azimuth` (N,) radians."""
    lc = cfg.leaf
    n = len(attach)
    if n == 0:
        return []
    rows, cols = lc.rows, lc.cols
    local, local_n, colors, width = _leaf_blades(lc, n, height_frac, rng, pal)
    grid_f = grid_faces(rows, cols)
    colliders: list[Collider] = []
    all_v, all_f, all_c = [], [], []
    offset = 0
    spine_rgb = pal.leaf_spine
    for i in range(n):
        # marginal spines (more towards the top of the plant) and the apex spine
        ext_v, ext_f, ext_n = _leaf_spines(lc, local[i], local_n[i], float(height_frac[i]), rng)
        lv = np.concatenate([local[i], *ext_v])
        ln = np.concatenate([local_n[i], *ext_n])
        lf = np.concatenate([grid_f, *ext_f])
        lcol = np.concatenate([colors[i], np.tile(spine_rgb, (len(lv) - rows * cols, 1))])
        lcol = pal.senesce(lcol, float(height_frac[i]))
        # to world: x out along the azimuth, y lateral, z up
        ca, sa = math.cos(azimuth[i]), math.sin(azimuth[i])
        rot = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
        wv = attach[i] + lv @ rot.T
        wn = ln @ rot.T
        if lc.double_sided:
            nfront = len(wv)
            wv, lf = _double_sided(wv, lf, wn)
            lcol = np.concatenate([lcol, lcol * pal.leaf_back_gain])
            wn = np.concatenate([wn, -wn])
            del nfront
        all_v.append(wv)
        all_f.append(lf + offset)
        all_c.append(lcol)
        offset += len(wv)
        colliders.append(_leaf_collider(wv, rot, rows, cols, float(width[i])))
    mb.add(np.concatenate(all_v), np.concatenate(all_f), LEAF, "leaf", np.concatenate(all_c) * tint)
    return colliders


def _leaf_blades(
    lc, n: int, height_frac: np.ndarray, rng: np.random.Generator, pal: Palette
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The N leaf blades in their own frames (x out, y lateral, z up; smaller towards the top): vertices
    (N, rows * cols, 3), normals (N, rows * cols, 3), colours (N, rows * cols, 3) and widths (N,), metres."""
    size = 1.0 - (1.0 - lc.top_size_fraction) * np.clip(height_frac, 0, 1)
    length = rng.uniform(*lc.length_m, n) * size
    width = rng.uniform(*lc.width_m, n) * size
    elev = rng.uniform(*lc.elevation_rad, n)
    droop = rng.uniform(*lc.droop_rad, n)
    fold = rng.uniform(*lc.fold, n)
    rows, cols = lc.rows, lc.cols
    s = np.linspace(0.0, 1.0, rows)
    s_mid = (s[1:] + s[:-1]) / 2
    ang = elev[:, None] - droop[:, None] * s_mid[None, :] ** 1.5
    step = (length / (rows - 1))[:, None]
    cx = np.concatenate([np.zeros((n, 1)), np.cumsum(np.cos(ang) * step, 1)], 1)
    cz = np.concatenate([np.zeros((n, 1)), np.cumsum(np.sin(ang) * step, 1)], 1)
    ang_pt = elev[:, None] - droop[:, None] * s[None, :] ** 1.5
    half_w = (width / 2)[:, None] * (0.12 * (1 - s) + 0.88 * np.sin(np.pi * s**0.6) ** 0.8)[None, :]
    half_w[:, -1] = 0.03 * width  # a narrow tip edge, no zero-area triangles
    v = np.linspace(-1.0, 1.0, cols)
    nx, nz = -np.sin(ang_pt), np.cos(ang_pt)  # leaf normal in the (out, z) plane
    lift = fold[:, None, None] * np.abs(v)[None, None, :] * half_w[..., None]
    lx = cx[..., None] + nx[..., None] * lift
    ly = half_w[..., None] * v[None, None, :]
    lz = cz[..., None] + nz[..., None] * lift
    local = np.stack([lx, ly, lz], -1).reshape(n, rows * cols, 3)
    local_n = np.repeat(np.stack([nx, np.zeros_like(nx), nz], -1), cols, axis=1)
    colors = np.empty((n, rows, cols, 3))
    mid = np.abs(v) < 1e-9
    colors[:] = pal.leaf
    colors[:, :, mid] = pal.midrib
    colors *= rng.uniform(0.9, 1.1, (n, 1, 1, 1))
    colors = pal.mottled(colors)
    colors = colors.reshape(n, -1, 3)
    return local, local_n, colors, width


def _leaf_spines(
    lc, local: np.ndarray, local_n: np.ndarray, height_frac: float, rng: np.random.Generator
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """One leaf's marginal spines, each a thin tooth pointing outward and forward, and its apex spine:
    (vertices, faces indexing after the blade's rows * cols vertices, normals), lists of arrays."""
    rows, cols = lc.rows, lc.cols
    k = int(round(lc.spines_low + (lc.spines_high - lc.spines_low) * float(np.clip(height_frac, 0, 1))))
    ext_v, ext_f, ext_n = [], [], []
    base_idx = rows * cols
    if k > 0:
        r_idx = np.unique(np.round(np.linspace(1, rows - 2, k + 2)[1:-1]).astype(int))
        spl = rng.uniform(*lc.spine_length_m, (2, len(r_idx)))
        for side, col in ((0, 0), (1, cols - 1)):
            sign = -1.0 if col == 0 else 1.0
            e0 = local[r_idx * cols + col]
            e1 = local[(r_idx + 1) * cols + col]
            fwd = normalize(e1 - e0)
            tip = e0 + (np.array([0.0, sign, 0.0]) * 0.9 + fwd * 0.45) * spl[side][:, None]
            m = len(r_idx)
            idx = base_idx + np.arange(m)
            ext_v.append(tip)
            ext_n.append(local_n[r_idx * cols + col])
            tri = np.stack([r_idx * cols + col, (r_idx + 1) * cols + col, idx], -1)
            ext_f.append(tri if sign > 0 else tri[:, ::-1])
            base_idx += m
    # apex spine
    apex = local[(rows - 1) * cols + cols // 2]
    tdir = normalize(apex - local[(rows - 2) * cols + cols // 2])
    ext_v.append(
        np.stack([apex - [0, 4e-4, 0], apex + [0, 4e-4, 0], apex + tdir * lc.spine_length_m[1] * 1.2])
    )
    ext_n.append(np.repeat(local_n[-1:], 3, 0))
    ext_f.append(np.array([[base_idx, base_idx + 1, base_idx + 2]]))
    return ext_v, ext_f, ext_n


def _leaf_collider(wv: np.ndarray, rot: np.ndarray, rows: int, cols: int, width: float) -> Collider:
    """The flat ellipsoid over a leaf blade (world vertices `wv`, its azimuth rotation `rot`)."""
    p_base, p_tip = wv[cols // 2], wv[(rows - 1) * cols + cols // 2]
    ex = normalize(p_tip - p_base)
    ey = rot @ np.array([0.0, 1.0, 0.0])
    ey = normalize(ey - ex * float(ex @ ey))
    ez = np.cross(ex, ey)
    centre = wv[(rows // 2) * cols + cols // 2]
    chord = float(np.linalg.norm(p_tip - p_base))
    return Collider(
        "ellipsoid",
        LEAF,
        NO_INSTANCE,
        (centre + (p_base + p_tip) / 2) / 2,
        quat_from_matrix(np.stack([ex, ey, ez], 1)),
        np.array([chord / 2, width / 2, 0.002]),
    )
