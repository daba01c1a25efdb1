"""One capitulum of the procedural plant (`safflower_env.plant.generator`): the ovoid fruit ball (involucre)
narrowing to the neck, the reflexed spine-tipped outer bracts, the tuft of tubular florets whose shape and
colour follow the stage, and the head's ground truth and colliders."""

from __future__ import annotations

import math

import numpy as np

from safflower_env.labels import FILAMENT, FRUIT_BALL
from safflower_env.plant._build import _Z, GOLDEN_ANGLE, _capsule, _double_sided, _MeshBuilder
from safflower_env.plant.appearance import Palette
from safflower_env.plant.config import PlantConfig, StageShape
from safflower_env.plant.geometry import frame_from_axis, grid_faces, quat_from_matrix, tube_faces, tubes
from safflower_env.plant.types import Collider, Head

_TUFT_BASE_M = 0.008
"""Height above the neck of the tuft's base capsule (the bundled floret tubes), metres."""
_TUFT_BASE_PAD_M = 0.0015
"""Radius of that capsule beyond the neck radius, metres (the floret tubes around the neck)."""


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

    def world(p: np.ndarray) -> np.ndarray:
        return base + p @ rot.T

    u, r = _add_involucre(mb, hid, world, hc, sizes, stage, tint, pal)
    _add_bracts(mb, hid, world, hc, sizes, u, r, stage, tint, rng, pal)
    fv = _add_florets(mb, hid, world, hc, sizes, shape, stage, tint, rng, pal)
    return _head_truth(hid, base, axis, rot, sizes, stage, harvestable, fv)


def _add_involucre(
    mb: _MeshBuilder, hid: int, world, hc, sizes: dict, stage: str, tint: np.ndarray, pal: Palette
) -> tuple[np.ndarray, np.ndarray]:
    """The ovoid fruit ball of head `hid` (head frame -> `world`); returns its profile: heights u (rings,)
    as fractions of the ball height and radii r (rings,), metres."""
    d, h, neck = sizes["d"], sizes["h"], sizes["neck"]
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
    return u, r


def _add_bracts(
    mb: _MeshBuilder,
    hid: int,
    world,
    hc,
    sizes: dict,
    u: np.ndarray,
    r: np.ndarray,
    stage: str,
    tint: np.ndarray,
    rng: np.random.Generator,
    pal: Palette,
) -> None:
    """The reflexed outer bracts of head `hid` with their tip and marginal spines (none when
    `sizes["n_bracts"]` is 0), on the fruit ball of profile (u, r)."""
    h = sizes["h"]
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


def _add_florets(
    mb: _MeshBuilder,
    hid: int,
    world,
    hc,
    sizes: dict,
    shape: StageShape,
    stage: str,
    tint: np.ndarray,
    rng: np.random.Generator,
    pal: Palette,
) -> np.ndarray:
    """The floret tuft of head `hid`; returns its vertices (head frame, metres)."""
    h, neck = sizes["h"], sizes["neck"]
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
    return fv


def _head_truth(
    hid: int,
    base: np.ndarray,
    axis: np.ndarray,
    rot: np.ndarray,
    sizes: dict,
    stage: str,
    harvestable: bool,
    fv: np.ndarray,
) -> tuple[Head, list[Collider]]:
    """The head's ground truth (picking point, axis, sizes) and its colliders: the fruit ball's ellipsoid
    and the tuft's (a base capsule and a fan ellipsoid when upright)."""
    d, h, neck = sizes["d"], sizes["h"], sizes["neck"]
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
