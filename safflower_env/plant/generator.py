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

from safflower_env.labels import STAGES, STEM
from safflower_env.plant._build import _Z, GOLDEN_ANGLE, _capsule, _clamp_tilt, _lerp, _MeshBuilder, _u, _ui
from safflower_env.plant.appearance import Palette, sample_palette
from safflower_env.plant.config import PlantConfig
from safflower_env.plant.geometry import bezier, normalize, tubes
from safflower_env.plant.head import _build_head
from safflower_env.plant.leaf import _build_leaves
from safflower_env.plant.types import Collider, Head, Plant

__all__ = ["GOLDEN_ANGLE", "generate_plant"]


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
