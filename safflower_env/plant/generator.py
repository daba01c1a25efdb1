"""Procedural safflower plant: `generate_plant(config, rng) -> Plant`.

Architecture (Carthamus tinctorius): a tapered main stem ending in the terminal head; primary branches leave
the stem at 25-45 degrees and curve upward, optionally carrying one secondary branch; every branch end holds
1-3 capitula on short peduncles. Each capitulum is an ovoid fruit ball (involucre) narrowing to the neck, with
reflexed, spine-tipped outer bracts, and a tuft of tubular florets whose shape and colour follow the stage.
Leaves are lanceolate, spirally arranged (137.5 degrees), folded along the midrib, arched with a drooping tip
and spine-toothed margins (smaller and spinier towards the heads).

Conventions: metres, plant frame with the stem base at the origin and +z up. Vertices and faces are grouped by
organ class (all filament faces first, then fruit ball, leaf, stem), and no vertex is shared between classes.
Each floret is an open tube of `floret_rings` rings of `floret_sides` vertices, base ring first, whose ring
centroids lie on the floret's centreline. Peduncles are class `stem` (face instance -1; their colliders carry
the head id); bracts are class `fruit_ball` (the paper's annotation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safflower_env.labels import FILAMENT, FRUIT_BALL, LEAF, NO_INSTANCE, NUM_CLASSES, STAGES, STEM
from safflower_env.plant.appearance import Palette, sample_palette
from safflower_env.plant.config import PlantConfig, StageShape
from safflower_env.plant.geometry import (
    bezier,
    frame_from_axis,
    grid_faces,
    normalize,
    quat_from_matrix,
    quat_z_to,
    tube_faces,
    tubes,
)
from safflower_env.plant.types import PART_CODES, Collider, Head, Plant

GOLDEN_ANGLE = math.radians(137.5)
"""Phyllotaxis divergence angle, radians."""
_Z = np.array([0.0, 0.0, 1.0])
_BACK_OFFSET_M = 0.00025
_TUFT_BASE_M = 0.008
"""Height above the neck of the tuft's base capsule (the bundled floret tubes), metres."""
_TUFT_BASE_PAD_M = 0.0015
"""Radius of that capsule beyond the neck radius, metres (the floret tubes around the neck)."""
"""Offset of the back side of double-sided leaves and bracts, metres."""


def _resolve_rng(rng: None | int | np.random.Generator) -> tuple[np.random.Generator, int]:
    """A generator seeded from `rng` and the seed that reproduces it."""
    if rng is None:
        seed = int(np.random.default_rng().integers(0, 2**31 - 1))
    elif isinstance(rng, np.random.Generator):
        seed = int(rng.integers(0, 2**31 - 1))
    elif isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"seed must be a non-negative integer, got {rng}")
        seed = int(rng)
    else:
        raise ValueError(
            f"rng must be None, a non-negative int seed or a numpy Generator, got {type(rng).__name__}"
        )
    return np.random.default_rng(seed), seed


def _u(rng: np.random.Generator, r: tuple[float, float], size: int | None = None) -> np.ndarray | float:
    return rng.uniform(r[0], r[1], size) if size is not None else float(rng.uniform(r[0], r[1]))


def _lerp(r: tuple[float, float], q: float) -> float:
    return float(r[0] + (r[1] - r[0]) * q)


def _ui(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(r[0], r[1] + 1))


def _capsule(
    a: np.ndarray, b: np.ndarray, radius: float, organ: int = STEM, head: int = NO_INSTANCE
) -> Collider:
    d = b - a
    length = float(np.linalg.norm(d))
    return Collider(
        kind="capsule",
        organ=organ,
        head=head,
        pos=(a + b) / 2,
        quat=quat_z_to(d if length > 1e-9 else _Z),
        size=np.array([radius, length / 2, 0.0]),
    )


def _clamp_tilt(d: np.ndarray, max_tilt: float) -> np.ndarray:
    """Rotate unit `d` towards +z so that its angle from +z is at most `max_tilt` (radians)."""
    d = normalize(d)
    if math.acos(float(np.clip(d[2], -1, 1))) <= max_tilt:
        return d
    h = d.copy()
    h[2] = 0.0
    h = normalize(h) if np.linalg.norm(h) > 1e-9 else np.array([1.0, 0.0, 0.0])
    return math.cos(max_tilt) * _Z + math.sin(max_tilt) * h


def _double_sided(verts: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add a back copy (offset against `normals`, reversed winding) of an open surface."""
    back = verts - normals * _BACK_OFFSET_M
    return np.concatenate([verts, back]), np.concatenate([faces, faces[:, ::-1] + len(verts)])


class _MeshBuilder:
    """Collects mesh parts and concatenates them grouped by organ class."""

    def __init__(self) -> None:
        self.parts: list[list[tuple]] = [[] for _ in range(NUM_CLASSES)]

    def add(
        self,
        verts: np.ndarray,
        faces: np.ndarray,
        label: int,
        part: str,
        colors: np.ndarray,
        instance: int = NO_INSTANCE,
    ) -> None:
        colors = np.broadcast_to(np.asarray(colors, dtype=np.float64), verts.shape)
        self.parts[label].append((verts, faces, PART_CODES[part], instance, colors))

    def build(self) -> tuple[np.ndarray, ...]:
        vs, fs, labels, insts, parts, cols = [], [], [], [], [], []
        offset = 0
        for label in range(NUM_CLASSES):
            for verts, faces, part, inst, colors in self.parts[label]:
                vs.append(verts)
                fs.append(faces + offset)
                cols.append(colors)
                n = len(faces)
                labels.append(np.full(n, label, np.int8))
                insts.append(np.full(n, inst, np.int32))
                parts.append(np.full(n, part, np.int8))
                offset += len(verts)
        return (
            np.concatenate(vs).astype(np.float32),
            np.concatenate(fs).astype(np.int32),
            np.concatenate(labels),
            np.concatenate(insts),
            np.clip(np.rint(np.concatenate(cols)), 0, 255).astype(np.uint8),
            np.concatenate(parts),
        )


def _ball_profile(u: np.ndarray, r_bottom: float, r_neck: float, radius: float) -> np.ndarray:
    """Ovoid radius (metres) at fractions `u` of the height: r_bottom at 0, `radius` at most, r_neck at 1."""
    base = r_bottom + (r_neck - r_bottom) * u
    g = np.sin(np.pi * np.clip(u, 0, 1) ** 0.87) ** 0.7
    amp = radius - base[np.argmax(g)]
    for _ in range(3):  # make the maximum over the sampled rings exactly `radius`
        r = base + amp * g
        i = int(np.argmax(r))
        amp *= (radius - base[i]) / (r[i] - base[i])
    return base + amp * g


def _build_head(
    mb: _MeshBuilder,
    hid: int,
    base: np.ndarray,
    axis: np.ndarray,
    sizes: dict,
    stage: str,
    shape: StageShape,
    harvestable: bool,
    cfg: PlantConfig,
    tint: np.ndarray,
    rng: np.random.Generator,
    pal: Palette,
) -> tuple[Head, list[Collider]]:
    """Fruit ball, bracts and floret tuft of head `hid`, ball base at `base` (3,), along unit `axis`."""
    hc = cfg.head
    rot = frame_from_axis(axis)
    d, h, neck = sizes["d"], sizes["h"], sizes["neck"]

    def world(p: np.ndarray) -> np.ndarray:
        return base + p @ rot.T

    # --- involucre (ovoid fruit ball), ridged by the appressed inner bracts
    rings, sides = hc.ball_rings, hc.ball_sides
    u = np.linspace(0.0, 1.0, rings)
    r = _ball_profile(u, 0.9 * hc.peduncle_radius_m, neck / 2, d / 2)
    theta = 2 * np.pi * np.arange(sides) / sides
    ridge = 1.0 - 0.07 * (0.5 - 0.5 * np.cos(8 * theta))[None, :] * np.sin(np.pi * u)[:, None]
    rr = r[:, None] * ridge
    ring = np.stack([rr * np.cos(theta), rr * np.sin(theta), np.broadcast_to(u[:, None] * h, rr.shape)], -1)
    verts = np.concatenate([ring.reshape(-1, 3), [[0.0, 0.0, h]]])
    faces = tube_faces(1, rings, sides)
    k = np.arange(sides)
    top = (rings - 1) * sides
    cap = np.stack([top + k, top + (k + 1) % sides, np.full(sides, rings * sides)], -1)
    faces = np.concatenate([faces, cap])
    ball_low, ball_high = pal.ball[stage]
    t_col = np.concatenate([np.repeat(u, sides), [1.0]])[:, None]
    shade = np.concatenate([(ridge.ravel() - 1.0) * 2.0 + 1.0, [1.0]])[:, None]
    colors = pal.mottled((ball_low + (ball_high - ball_low) * t_col) * shade * tint)
    mb.add(world(verts), faces, FRUIT_BALL, "involucre", colors, hid)

    # --- reflexed outer bracts with a tip spine
    nb = sizes["n_bracts"]
    if nb > 0:
        brows = 4
        az = 2 * np.pi * (np.arange(nb) + rng.uniform(-0.25, 0.25, nb)) / nb + rng.uniform(0, 2 * np.pi)
        ua = rng.uniform(0.3, 0.55, nb)
        ra = np.interp(ua, u, r) * 0.95
        blen = rng.uniform(*hc.bract_length_m, nb)
        gamma0 = rng.uniform(math.radians(70), math.radians(105), nb)
        s = np.linspace(0.0, 1.0, brows)
        gamma = gamma0[:, None] + math.radians(30) * s[None, :]
        radial = np.stack([np.cos(az), np.sin(az), np.zeros(nb)], -1)
        lateral = np.stack([-np.sin(az), np.cos(az), np.zeros(nb)], -1)
        dirs = np.sin(gamma)[..., None] * radial[:, None] + np.cos(gamma)[..., None] * _Z
        step = (blen / (brows - 1))[:, None, None]
        centre = np.concatenate(
            [np.zeros((nb, 1, 3)), np.cumsum((dirs[:, 1:] + dirs[:, :-1]) / 2 * step, 1)], 1
        )
        centre += (radial * ra[:, None] + _Z * (ua * h)[:, None])[:, None]
        half_w = (0.2 * blen)[:, None] * np.sin(np.pi * (0.25 + 0.68 * s))[None, :]
        v = np.array([-1.0, 0.0, 1.0])
        grid = centre[:, :, None] + lateral[:, None, None] * (half_w[..., None] * v)[..., None]
        nrm = np.cross(lateral[:, None], dirs)  # (nb, brows, 3), away from the ball
        spine = centre[:, -1] + dirs[:, -1] * hc.bract_spine_m
        tip_l = centre[:, -1] - lateral * 0.0004
        tip_r = centre[:, -1] + lateral * 0.0004
        # yellow marginal spines: one per side on each inner row, pointing outward and towards the tip
        rows_m = np.arange(1, brows - 1)
        marg = [
            grid[:, rows_m, col]
            + (sign * lateral[:, None] * 0.8 + dirs[:, rows_m] * 0.5) * hc.bract_spine_m * 0.6
            for col, sign in ((0, -1.0), (2, 1.0))
        ]
        bv = np.concatenate([grid.reshape(nb, -1, 3), np.stack([tip_l, tip_r, spine], 1), *marg], 1)
        nv = bv.shape[1]
        bn = np.concatenate([np.repeat(nrm, 3, axis=1), np.repeat(nrm[:, -1:], 3, axis=1)]
                            + [nrm[:, rows_m]] * 2, 1)  # fmt: skip
        m0 = brows * 3 + 3
        marg_f = [
            np.stack(
                [rows_m * 3 + col, (rows_m + 1) * 3 + col, m0 + k * len(rows_m) + np.arange(len(rows_m))], -1
            )
            for k, col in enumerate((0, 2))
        ]
        one = np.concatenate([grid_faces(brows, 3), [[brows * 3, brows * 3 + 1, brows * 3 + 2]], *marg_f])
        bf = (one[None] + (np.arange(nb) * nv)[:, None, None]).reshape(-1, 3)
        bv, bn = bv.reshape(-1, 3), bn.reshape(-1, 3)
        bv, bf = _double_sided(bv, bf, bn)
        blade, tip_rgb = pal.bract_colors(stage)
        bcol = np.tile(
            np.concatenate(
                [np.tile(blade, (brows * 3, 1)), np.tile(tip_rgb, (2, 1)), pal.spine[None]]
                + [np.tile(pal.spine, (2 * len(rows_m), 1))]
            ),
            (nb, 1),
        )
        bcol = pal.mottled(np.concatenate([bcol, bcol * 0.92]) * tint)
        mb.add(world(bv), bf, FRUIT_BALL, "bract", bcol, hid)

    # --- floret tuft: tubes from the neck disc, fanned by the stage's cone angle, distal parts drooping
    nf, frings = sizes["n_florets"], hc.floret_rings
    j = np.arange(nf)
    sr = np.sqrt((j + rng.uniform(0, 1, nf)) / nf)
    rng.shuffle(sr)
    phi = j * GOLDEN_ANGLE + rng.uniform(0, 2 * np.pi)
    rho = 0.8 * (neck / 2) * sr
    length = sizes["floret_length"] * sizes["length_fraction"]
    theta_f = sizes["half_angle"] * sr**0.7 * rng.uniform(0.9, 1.0, nf)
    droop = rng.uniform(*shape.droop_rad, nf)
    s = np.linspace(0.0, 1.0, frings)
    s_mid = (s[1:] + s[:-1]) / 2
    x = np.clip((s_mid - shape.droop_start) / (1.0 - shape.droop_start), 0.0, 1.0)
    beta = theta_f[:, None] + droop[:, None] * (x * x * (3 - 2 * x))[None, :]
    cphi, sphi = np.cos(phi)[:, None], np.sin(phi)[:, None]
    seg = np.stack([np.sin(beta) * cphi, np.sin(beta) * sphi, np.cos(beta)], -1) * (length / (frings - 1))
    start = np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full(nf, h)], -1)
    paths = np.concatenate([start[:, None], start[:, None] + np.cumsum(seg, axis=1)], axis=1)
    radius = sizes["floret_radius"] * (1.0 + 0.3 * s)[None, :] * np.ones((nf, 1))
    fv, ff = tubes(paths, radius, hc.floret_sides)
    base_rgb, tip_rgb = pal.floret[stage]
    fcol = base_rgb + (tip_rgb - base_rgb) * s[:, None]
    fjit = 1.0 + rng.uniform(-0.06, 0.06, (nf, 1, 1))
    fcol = np.repeat((fcol[None] * fjit)[:, :, None, :], hc.floret_sides, axis=2).reshape(-1, 3)
    mb.add(world(fv), ff, FILAMENT, "floret", pal.mottled(fcol * tint), hid)

    spread = 2.0 * float(np.hypot(fv[:, 0], fv[:, 1]).max())  # outer diameter of the tuft surface
    zmin, zmax = float(fv[:, 2].min()) - h, float(fv[:, 2].max()) - h
    pick = base + axis * h
    head = Head(
        id=hid,
        stage=stage,
        harvestable=harvestable,
        picking_point=pick,
        axis=axis.copy(),
        ball_center=base + axis * (h / 2),
        fruit_ball_diameter_m=d,
        fruit_ball_height_m=h,
        neck_diameter_m=neck,
        tuft_spread_m=spread,
        floret_length_m=sizes["floret_length"],
    )
    quat = quat_from_matrix(rot)
    ball_size = np.array([d / 2, d / 2, h / 2])
    ball = Collider("ellipsoid", FRUIT_BALL, hid, base + axis * (h / 2), quat, ball_size)
    if zmin > -_TUFT_BASE_M / 4 and zmax > 2 * _TUFT_BASE_M:
        # An upright tuft fans out from the neck: a thin capsule for the bundled floret bases just above the
        # neck, then an ellipsoid for the fan. (One ellipsoid on the neck would be as wide as the fan right
        # at the neck and report a cutter approaching the neck from the side as touching the florets.)
        top = pick + axis * _TUFT_BASE_M
        fan_half = (zmax - _TUFT_BASE_M) / 2
        tuft = [
            _capsule(pick, top, neck / 2 + _TUFT_BASE_PAD_M, organ=FILAMENT, head=hid),
            Collider(
                "ellipsoid",
                FILAMENT,
                hid,
                top + axis * fan_half,
                quat,
                np.array([max(spread / 2, neck), max(spread / 2, neck), fan_half]),
            ),
        ]
    else:  # drooping or collapsed florets hang around the ball: one ellipsoid over their whole extent
        tuft = [
            Collider(
                "ellipsoid",
                FILAMENT,
                hid,
                pick + axis * ((zmin + zmax) / 2),
                quat,
                np.array([max(spread / 2, neck), max(spread / 2, neck), max((zmax - zmin) / 2, 0.003)]),
            )
        ]
    return head, [ball, *tuft]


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

    grid_f = grid_faces(rows, cols)
    colliders: list[Collider] = []
    all_v, all_f, all_c = [], [], []
    offset = 0
    spine_rgb = pal.leaf_spine
    for i in range(n):
        # marginal spines: more towards the top of the plant, each a thin tooth pointing outward and forward
        k = int(
            round(lc.spines_low + (lc.spines_high - lc.spines_low) * float(np.clip(height_frac[i], 0, 1)))
        )
        ext_v, ext_f, ext_n = [], [], []
        base_idx = rows * cols
        if k > 0:
            r_idx = np.unique(np.round(np.linspace(1, rows - 2, k + 2)[1:-1]).astype(int))
            spl = rng.uniform(*lc.spine_length_m, (2, len(r_idx)))
            for side, col in ((0, 0), (1, cols - 1)):
                sign = -1.0 if col == 0 else 1.0
                e0 = local[i, r_idx * cols + col]
                e1 = local[i, (r_idx + 1) * cols + col]
                fwd = normalize(e1 - e0)
                tip = e0 + (np.array([0.0, sign, 0.0]) * 0.9 + fwd * 0.45) * spl[side][:, None]
                m = len(r_idx)
                idx = base_idx + np.arange(m)
                ext_v.append(tip)
                ext_n.append(local_n[i, r_idx * cols + col])
                tri = np.stack([r_idx * cols + col, (r_idx + 1) * cols + col, idx], -1)
                ext_f.append(tri if sign > 0 else tri[:, ::-1])
                base_idx += m
        # apex spine
        apex = local[i, (rows - 1) * cols + cols // 2]
        tdir = normalize(apex - local[i, (rows - 2) * cols + cols // 2])
        ext_v.append(
            np.stack([apex - [0, 4e-4, 0], apex + [0, 4e-4, 0], apex + tdir * lc.spine_length_m[1] * 1.2])
        )
        ext_n.append(np.repeat(local_n[i, -1:], 3, 0))
        ext_f.append(np.array([[base_idx, base_idx + 1, base_idx + 2]]))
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
        # flat ellipsoid collider over the leaf blade
        p_base, p_tip = wv[cols // 2], wv[(rows - 1) * cols + cols // 2]
        ex = normalize(p_tip - p_base)
        ey = rot @ np.array([0.0, 1.0, 0.0])
        ey = normalize(ey - ex * float(ex @ ey))
        ez = np.cross(ex, ey)
        centre = wv[(rows // 2) * cols + cols // 2]
        chord = float(np.linalg.norm(p_tip - p_base))
        colliders.append(
            Collider(
                "ellipsoid",
                LEAF,
                NO_INSTANCE,
                (centre + (p_base + p_tip) / 2) / 2,
                quat_from_matrix(np.stack([ex, ey, ez], 1)),
                np.array([chord / 2, width[i] / 2, 0.002]),
            )
        )
    mb.add(np.concatenate(all_v), np.concatenate(all_f), LEAF, "leaf", np.concatenate(all_c) * tint)
    return colliders


def generate_plant(config: PlantConfig | None = None, rng: None | int | np.random.Generator = None) -> Plant:
    """Generate one procedural safflower plant.

    Args:
        config: plant configuration; None means `PlantConfig()` (the "potted" preset).
        rng: None (fresh entropy), a non-negative int seed, or a `np.random.Generator` (one integer is drawn
            from it). The plant's `seed` reproduces it: `generate_plant(config, plant.seed)`.

    Returns:
        A `Plant` whose vertices/faces are grouped by organ class, with ground-truth heads and colliders.

    Raises:
        ValueError: for a config that is not a `PlantConfig` or an invalid `rng`.
    """
    cfg = PlantConfig() if config is None else config
    if not isinstance(cfg, PlantConfig):
        raise ValueError(f"config must be a PlantConfig (or None), got {type(cfg).__name__}")
    rng, seed = _resolve_rng(rng)
    hc = cfg.head
    pal = sample_palette(
        cfg.appearance, {st: (hc.stage_shape(st).base_rgb, hc.stage_shape(st).tip_rgb) for st in STAGES}, seed
    )
    mb = _MeshBuilder()
    colliders: list[Collider] = []

    j = cfg.color_jitter
    plant_tint = 1.0 + rng.uniform(-j, j, 3) * np.array([0.6, 1.0, 0.6])
    green_tint = plant_tint * (1.0 + rng.uniform(-j, j))
    # the steps draw from `rng` in this order (the plant of a seed depends on it)
    stem = _grow_stem(cfg, rng, pal, green_tint, mb, colliders)
    ends, leaf_attach, leaf_az = _grow_branches(cfg, rng, stem, mb, colliders)
    accepted = _place_heads(cfg, rng, ends)
    stages = _assign_stages(cfg, rng, accepted)
    heads = _grow_heads(cfg, rng, accepted, stages, pal, plant_tint, green_tint, mb, colliders)
    _grow_leaves(cfg, rng, stem, leaf_attach, leaf_az, pal, green_tint, mb, colliders)

    vertices, faces, face_label, face_instance, vertex_colors, face_part = mb.build()
    return Plant(
        seed=seed,
        height_m=float(stem.height),
        vertices=vertices,
        faces=faces,
        face_label=face_label,
        face_instance=face_instance,
        vertex_colors=vertex_colors,
        heads=heads,
        colliders=colliders,
        config=cfg,
        face_part=face_part,
    )


@dataclass(frozen=True)
class _Stem:
    """The main stem: `height` metres, centreline `points` (n, 3) at heights `z` (n,), radii `radius` (n,)."""

    height: float
    z: np.ndarray
    points: np.ndarray
    radius: np.ndarray
    pal: Palette
    green_tint: np.ndarray

    def color(self, zz: np.ndarray) -> np.ndarray:
        """Vertex colours of stem tissue at heights `zz` (metres)."""
        return self.pal.mottled(self.pal.stem_color(zz / self.height) * self.green_tint)

    def at(self, zz: float) -> tuple[np.ndarray, float]:
        """The centreline point (3,) and the radius at height `zz` (metres)."""
        z, stem = self.z, self.points
        p = np.array([np.interp(zz, z, stem[:, 0]), np.interp(zz, z, stem[:, 1]), zz])
        return p, float(np.interp(zz, z, self.radius))


def _grow_stem(
    cfg: PlantConfig,
    rng: np.random.Generator,
    pal: Palette,
    green_tint: np.ndarray,
    mb: _MeshBuilder,
    colliders: list[Collider],
) -> _Stem:
    """The main stem: a tapered, gently bent tube (mesh and 5 capsules)."""
    height = _u(rng, cfg.height_m)
    n_stem = 14
    z = np.linspace(0.0, height, n_stem)
    amp = rng.uniform(0.004, 0.012) * height / 0.5
    ph = rng.uniform(0, 2 * np.pi)
    bend_dir = rng.uniform(0, 2 * np.pi)
    wobble = amp * np.sin(np.pi * z / height) + 0.3 * amp * np.sin(3 * np.pi * z / height + ph)
    stem = np.stack([wobble * math.cos(bend_dir), wobble * math.sin(bend_dir), z], -1)
    r_base = _u(rng, cfg.stem_base_diameter_m) / 2
    stem_r = r_base * (1.0 - (1.0 - cfg.stem_top_fraction) * z / height)
    sv, sf = tubes(stem[None], stem_r[None], cfg.stem_sides)
    out = _Stem(height, z, stem, stem_r, pal, green_tint)
    mb.add(sv, sf, STEM, "main_stem", out.color(sv[:, 2]))
    idx = np.linspace(0, n_stem - 1, 6).round().astype(int)  # 5 capsules follow the bent stem
    for a, b in zip(idx[:-1], idx[1:]):
        colliders.append(_capsule(stem[a], stem[b], float(stem_r[a : b + 1].mean())))
    return out


def _grow_branches(
    cfg: PlantConfig, rng: np.random.Generator, stem: _Stem, mb: _MeshBuilder, colliders: list[Collider]
) -> tuple[list[tuple[np.ndarray, np.ndarray, int, float]], list[np.ndarray], list[float]]:
    """Primary branches (each optionally with one secondary): mesh and capsules.

    Returns:
        the branch ends (tip point, tip tangent, order, azimuth; order 0 = the terminal stem end, 1 primary,
        2 secondary), and the branch leaves' attachment points and azimuths.
    """
    height, points, stem_at, stem_color = stem.height, stem.points, stem.at, stem.color
    ends: list[tuple[np.ndarray, np.ndarray, int, float]] = [
        (points[-1], normalize(points[-1] - points[-3]), 0, 0.0)
    ]
    leaf_attach: list[np.ndarray] = []
    leaf_az: list[float] = []
    n_primary = _ui(rng, cfg.primary_branches)
    phi0 = rng.uniform(0, 2 * np.pi)
    z_lo = min(cfg.first_branch_height_m[0] + rng.uniform(0, 1) * (cfg.first_branch_height_m[1]
               - cfg.first_branch_height_m[0]), 0.6 * height)  # fmt: skip
    z_hi = max(cfg.top_branch_fraction * height, z_lo)
    for i in range(n_primary):
        zi = (
            z_lo + (z_hi - z_lo) * (i + rng.uniform(0.1, 0.6)) / max(n_primary - 0.5, 1.0)
            if n_primary > 1
            else z_lo
        )
        zi = min(zi, z_hi)
        phi = phi0 + i * GOLDEN_ANGLE + rng.uniform(-0.3, 0.3)
        alpha = _u(rng, cfg.branch_angle_rad)
        zt = max(height * _u(rng, cfg.branch_top_fraction), zi + 0.1 * height)
        reach = min(_u(rng, cfg.branch_reach_m), (zt - zi) * 1.3 + 0.02)
        p0, r0 = stem_at(zi)
        d0 = np.array([math.sin(alpha) * math.cos(phi), math.sin(alpha) * math.sin(phi), math.cos(alpha)])
        p2 = np.array([p0[0] + reach * math.cos(phi), p0[1] + reach * math.sin(phi), zt])
        p1 = p0 + d0 * 0.5 * float(np.linalg.norm(p2 - p0))
        path = bezier(p0, p1, p2, 10)
        br = np.linspace(0.75 * r0, 0.35 * r0, len(path))
        bv, bf = tubes(path[None], br[None], cfg.stem_sides)
        mb.add(bv, bf, STEM, "branch", stem_color(bv[:, 2]) * 1.02)
        colliders.append(_capsule(path[0], path[5], float(br[:6].mean())))
        colliders.append(_capsule(path[5], path[-1], float(br[5:].mean())))
        ends.append((path[-1], normalize(path[-1] - path[-2]), 1, phi))
        for _ in range(_ui(rng, cfg.leaf.branch_leaves)):
            k = int(rng.integers(2, 7))
            leaf_attach.append(path[k])
            leaf_az.append(phi + rng.uniform(-1.3, 1.3))
        if rng.uniform() < cfg.secondary_branch_prob:
            k = int(rng.integers(3, 6))
            q0 = path[k]
            side = rng.choice([-1.0, 1.0]) * rng.uniform(0.45, 0.8)
            phi2 = phi + side
            reach2 = reach * rng.uniform(0.45, 0.75)
            rise = max((zt - q0[2]) * rng.uniform(0.5, 0.85), 0.04)
            q2 = q0 + np.array([reach2 * math.cos(phi2), reach2 * math.sin(phi2), rise])
            t0 = normalize(path[k + 1] - path[k - 1])
            q1 = q0 + normalize(t0 + np.array([math.cos(phi2), math.sin(phi2), 0.0])) * 0.5 * float(
                np.linalg.norm(q2 - q0)
            )
            path2 = bezier(q0, q1, q2, 7)
            br2 = np.linspace(0.8 * br[k], 0.3 * r0, len(path2))
            bv, bf = tubes(path2[None], br2[None], cfg.stem_sides)
            mb.add(bv, bf, STEM, "branch", stem_color(bv[:, 2]) * 1.02)
            colliders.append(_capsule(path2[0], path2[-1], float(br2.mean())))
            ends.append((path2[-1], normalize(path2[-1] - path2[-2]), 2, phi2))
    return ends, leaf_attach, leaf_az


def _place_heads(
    cfg: PlantConfig, rng: np.random.Generator, ends: list[tuple[np.ndarray, np.ndarray, int, float]]
) -> list[dict]:
    """Peduncle directions and head sizes at every branch end; a head closer than `min_head_separation_m`
    to an accepted one, or beyond `max_heads`, is dropped (its draws still made)."""
    hc = cfg.head
    accepted: list[dict] = []
    for tip, tangent, order, _phi in ends:
        k = 1 if order == 0 else _ui(rng, cfg.heads_per_branch)
        main = normalize(tangent + _Z * (1.8 if order else 0.3))  # heads turn upward
        e1 = normalize(np.cross(main, [0.0, 0.0, 1.0])) if abs(main[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
        e2 = np.cross(main, e1)
        az0 = rng.uniform(0, 2 * np.pi)
        for m in range(k):
            if k == 1:
                direc = main if order else normalize(main + rng.normal(0, 0.08, 3))
            else:
                sp = rng.uniform(math.radians(30), math.radians(45))
                az = az0 + 2 * np.pi * m / k
                direc = math.cos(sp) * main + math.sin(sp) * (math.cos(az) * e1 + math.sin(az) * e2)
            direc = _clamp_tilt(direc, cfg.max_head_tilt_rad)
            plen = _u(rng, hc.peduncle_length_m) * (1.6 if k > 1 else 1.0)
            ctrl = tip + tangent * plen * 0.5
            ball_base = ctrl + direc * plen * 0.5
            q = rng.uniform()  # head size quantile: ball height and floret length follow the diameter
            q_h, q_l = np.clip(q + rng.normal(0.0, 0.15, 2), 0.0, 1.0)
            sizes = {
                "d": _lerp(hc.fruit_ball_diameter_m, q),
                "h": _lerp(hc.fruit_ball_height_m, q_h),
                "neck": _u(rng, hc.neck_diameter_m),
                "floret_length": _lerp(hc.floret_length_m, q_l),
                "floret_radius": _u(rng, hc.floret_radius_m),
                "n_florets": _ui(rng, hc.floret_count),
                "n_bracts": _ui(rng, hc.bract_count),
            }
            centre = ball_base + direc * (sizes["h"] + 0.012)
            if len(accepted) >= cfg.max_heads:
                continue
            if any(np.linalg.norm(centre - a["centre"]) < cfg.min_head_separation_m for a in accepted):
                continue
            accepted.append(
                {
                    "tip": tip,
                    "tangent": tangent,
                    "ctrl": ctrl,
                    "base": ball_base,
                    "axis": direc,
                    "sizes": sizes,
                    "centre": centre,
                    "order": order,
                    "plen": plen,
                }  # fmt: skip
            )
    return accepted


def _assign_stages(cfg: PlantConfig, rng: np.random.Generator, accepted: list[dict]) -> list[str]:
    """Each head's stage: `cfg.stage`, or drawn by `stage_weights` with the terminal head oldest, then the
    primary, then the secondary branch heads."""
    n_heads = len(accepted)
    if cfg.stage is not None:
        stages = [cfg.stage] * n_heads
    else:
        w = np.asarray(cfg.stage_weights) / sum(cfg.stage_weights)
        codes = np.sort(rng.choice(len(STAGES), size=n_heads, p=w))[::-1]
        rank = np.argsort([a["order"] + rng.uniform(0, 0.9) for a in accepted], kind="stable")
        stages = [""] * n_heads
        for c, hi in zip(codes, rank):
            stages[hi] = STAGES[int(c)]
    return stages


def _grow_heads(
    cfg: PlantConfig,
    rng: np.random.Generator,
    accepted: list[dict],
    stages: list[str],
    pal: Palette,
    plant_tint: np.ndarray,
    green_tint: np.ndarray,
    mb: _MeshBuilder,
    colliders: list[Collider],
) -> list[Head]:
    """Peduncle, fruit ball, bracts and florets of every accepted head (`_build_head`)."""
    hc, j, green = cfg.head, cfg.color_jitter, pal.stem_green
    heads: list[Head] = []
    for hid, (a, stage) in enumerate(zip(accepted, stages)):
        shape = hc.stage_shape(stage)
        a["sizes"]["length_fraction"] = _u(rng, shape.length_fraction)
        a["sizes"]["half_angle"] = _u(rng, shape.half_angle_rad)
        ped = bezier(a["tip"], a["ctrl"], a["base"], 5)
        pr = np.full(len(ped), hc.peduncle_radius_m)
        pv, pf = tubes(ped[None], pr[None], cfg.stem_sides)
        mb.add(pv, pf, STEM, "peduncle", green * green_tint)
        colliders.append(_capsule(ped[0], ped[-1], hc.peduncle_radius_m, STEM, hid))
        head_tint = plant_tint * (1.0 + rng.uniform(-j, j) * 0.6)
        head, hcol = _build_head(
            mb,
            hid,
            a["base"],
            a["axis"],
            a["sizes"],
            stage,
            shape,
            cfg.harvestable(stage),
            cfg,
            head_tint,
            rng,
            pal,
        )
        heads.append(head)
        colliders.extend(hcol)
    return heads


def _grow_leaves(
    cfg: PlantConfig,
    rng: np.random.Generator,
    stem: _Stem,
    leaf_attach: list[np.ndarray],
    leaf_az: list[float],
    pal: Palette,
    green_tint: np.ndarray,
    mb: _MeshBuilder,
    colliders: list[Collider],
) -> None:
    """Leaves on the main stem (spiral phyllotaxis) and at the branch leaves' attachments
    (`_build_leaves`)."""
    height, stem_at = stem.height, stem.at
    n_stem_leaves = _ui(rng, cfg.leaf.stem_leaves)
    if n_stem_leaves:
        zl = (
            np.linspace(0.06, 0.86, n_stem_leaves) * height + rng.uniform(-0.02, 0.02, n_stem_leaves) * height
        )
        psi = rng.uniform(0, 2 * np.pi) + np.arange(n_stem_leaves) * GOLDEN_ANGLE
        for zz, ps in zip(zl, psi):
            p, rad = stem_at(float(zz))
            leaf_attach.append(p + rad * 0.8 * np.array([math.cos(ps), math.sin(ps), 0.0]))
            leaf_az.append(float(ps))
    if leaf_attach:
        att = np.asarray(leaf_attach)
        colliders.extend(
            _build_leaves(mb, att, np.asarray(leaf_az), att[:, 2] / height, cfg, green_tint, rng, pal)
        )
