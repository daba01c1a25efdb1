"""Training augmentation of labelled clouds (`perception.data.CloudDataset`, `safflower train --augment`):
rotation about the up axis, scale, jitter, colour changes (brightness, contrast, hue, per-channel gains) and
thinning, crops and occluders that make the network lean on shape and place (`AUGMENT_PRESETS`)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

__all__ = ["AUGMENT_PRESETS", "AugmentConfig", "augment", "hue_rotate", "thin_cloud"]


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation; the defaults are the ``"basic"`` recipe (``AUGMENT_PRESETS``).

    Every ``*_p`` is the probability (0..1) that one cloud gets that change; a change off (p = 0, range
    (1, 1), size 0) draws no random numbers, so the defaults reproduce the basic recipe draw for draw.

    Geometry of the normalised cloud (1 unit = ``NORM_SCALE_M`` = 0.5 m):
        rotate_z: rotation about the vertical (z) axis, uniform in [0, 2 pi) radians.
        tilt_max: rotation about a random horizontal axis, uniform in [-tilt_max, tilt_max] radians, 0..pi/2.
        scale_range: isotropic scale factor, uniform in (low, high), 0 < low <= high.
        anisotropy: extra per-axis scale factors uniform in [1 - a, 1 + a], 0 <= a < 1.
        jitter_sigma: std of Gaussian xyz jitter per point, normalised units (0.005 = 2.5 mm), >= 0.
        jitter_clip: jitter clipped to +-this, normalised units, >= 0.

    Colour (rgb in 0..1, applied in this order, clipped to 0..1 before grayscale and dropout):
        gain_p, gain_range: per-channel gains (white balance), each uniform in the range.
        hue_p, hue_max: rotation of every rgb about the grey axis by one angle uniform in [-hue_max, hue_max]
            radians (a hue shift keeping each point's mean of r, g, b), 0..pi.
        hue_point_sigma: std of an extra per-point hue angle, radians (with the hue shift), >= 0.
        saturation_p, saturation_range: distance of each rgb from its own grey scaled by one factor.
        brightness_p, brightness: rgb times one factor uniform in [1 - b, 1 + b], 0 <= b < 1.
        contrast_p, contrast_range: rgb scaled by one factor about the cloud's mean grey level.
        color_noise_p, color_noise_sigma: Gaussian noise per point and channel, std in rgb units, >= 0.
        grayscale_p: r = g = b = luminance (0.299 r + 0.587 g + 0.114 b).
        color_drop_p, color_drop_value: every rgb set to this constant (0..1), so only geometry is left.

    Light across the cloud (before the colour changes above; xyz after the geometry changes):
        shade_p, shade_max: rgb times 1 + s * t, t = -1 .. 1 along a random direction across the cloud and
            s uniform in [0, shade_max] (one side lit, the other in shade, as under a low sun), 0 <= s < 1.
        shadow_p, shadow_count, shadow_radius, shadow_dim: rgb inside (low..high) spheres centred on random
            cloud points (radii uniform in ``shadow_radius``, normalised units: 0.04 = 2 cm) times one factor
            per sphere uniform in ``shadow_dim`` (cast shadows of leaves and heads), 0 < low <= high <= 1.

    Light per organ (first of the colour changes; needs the labels, skipped without them):
        organ_light_p, organ_light_range, organ_saturation_range: every organ class present gets its own
            brightness factor, log-uniform in ``organ_light_range``, and its own saturation factor, uniform
            in ``organ_saturation_range`` (organs lit and coloured unlike each other: a tuft in the shade of
            its own bracts, a pale waxy ball), 0 < low <= high.

    Thinning of the metric cloud before the N network points are sampled (:func:`thin_cloud`):
        drop_p, drop_max: drop a random fraction, uniform in [0, drop_max], of the points, 0 <= drop_max < 1.
        falloff_p, falloff_max: density falling off along a random horizontal view direction: a point is
            dropped with probability s * t, t = 0 (nearest) .. 1 (farthest), s uniform in [0, falloff_max].
        crop_p, crop_min_keep: keep the half-space (random direction) holding a fraction uniform in
            [crop_min_keep, 1] of the points, 0 < crop_min_keep <= 1.
        occlude_p, occluder_count, occluder_radius_m: remove the points inside (low..high) spheres centred on
            random cloud points, radii uniform in the range, metres.
        min_points: a thinning step that would leave fewer points than this is skipped, >= 1.
    """

    rotate_z: bool = True
    tilt_max: float = 0.0
    scale_range: tuple[float, float] = (0.85, 1.15)
    anisotropy: float = 0.0
    jitter_sigma: float = 0.005
    jitter_clip: float = 0.02
    gain_p: float = 0.0
    gain_range: tuple[float, float] = (1.0, 1.0)
    hue_p: float = 0.0
    hue_max: float = 0.0
    hue_point_sigma: float = 0.0
    saturation_p: float = 0.0
    saturation_range: tuple[float, float] = (1.0, 1.0)
    brightness_p: float = 1.0
    brightness: float = 0.1
    contrast_p: float = 0.0
    contrast_range: tuple[float, float] = (1.0, 1.0)
    color_noise_p: float = 0.0
    color_noise_sigma: float = 0.0
    grayscale_p: float = 0.0
    color_drop_p: float = 0.0
    color_drop_value: float = 0.5
    drop_p: float = 0.0
    drop_max: float = 0.0
    falloff_p: float = 0.0
    falloff_max: float = 0.0
    crop_p: float = 0.0
    crop_min_keep: float = 0.6
    occlude_p: float = 0.0
    occluder_count: tuple[int, int] = (1, 3)
    occluder_radius_m: tuple[float, float] = (0.02, 0.06)
    min_points: int = 64
    shade_p: float = 0.0
    shade_max: float = 0.0
    shadow_p: float = 0.0
    shadow_count: tuple[int, int] = (1, 3)
    shadow_radius: tuple[float, float] = (0.04, 0.16)
    shadow_dim: tuple[float, float] = (0.3, 0.7)
    organ_light_p: float = 0.0
    organ_light_range: tuple[float, float] = (1.0, 1.0)
    organ_saturation_range: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        def span(r: tuple[float, float]) -> bool:
            return len(r) == 2 and 0 < r[0] <= r[1]

        checks = {
            "scale_range": span(self.scale_range),
            "gain_range": span(self.gain_range),
            "saturation_range": span(self.saturation_range),
            "contrast_range": span(self.contrast_range),
            "occluder_radius_m": span(self.occluder_radius_m),
            "occluder_count": span(self.occluder_count) and all(int(c) == c for c in self.occluder_count),
            "shadow_radius": span(self.shadow_radius),
            "shadow_count": span(self.shadow_count) and all(int(c) == c for c in self.shadow_count),
            "shadow_dim": span(self.shadow_dim) and self.shadow_dim[1] <= 1,
            "organ_light_range": span(self.organ_light_range),
            "organ_saturation_range": span(self.organ_saturation_range),
            "shade_max": 0 <= self.shade_max < 1,
            "tilt_max": 0 <= self.tilt_max <= np.pi / 2,
            "hue_max": 0 <= self.hue_max <= np.pi,
            "anisotropy": 0 <= self.anisotropy < 1,
            "brightness": 0 <= self.brightness < 1,
            "drop_max": 0 <= self.drop_max < 1,
            "falloff_max": 0 <= self.falloff_max <= 1,
            "crop_min_keep": 0 < self.crop_min_keep <= 1,
            "color_drop_value": 0 <= self.color_drop_value <= 1,
            "min_points": self.min_points >= 1,
        }
        for name in ("jitter_sigma", "jitter_clip", "hue_point_sigma", "color_noise_sigma"):
            checks[name] = getattr(self, name) >= 0
        for name in (f.name for f in fields(self) if f.name.endswith("_p")):
            checks[name] = 0 <= getattr(self, name) <= 1
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(
                f"invalid AugmentConfig.{bad[0]}={getattr(self, bad[0])!r} (probabilities in 0..1, ranges "
                "0 < low <= high, see the AugmentConfig docstring for the other bounds)"
            )

    @property
    def thins(self) -> bool:
        """Whether any thinning step (drop, falloff, crop, occluders) can act."""
        return any(p > 0 for p in (self.drop_p, self.falloff_p, self.crop_p, self.occlude_p))


AUGMENT_PRESETS: dict[str, AugmentConfig] = {
    "basic": AugmentConfig(),
    "transfer": AugmentConfig(
        tilt_max=float(np.deg2rad(15)),
        scale_range=(0.7, 1.3),
        anisotropy=0.1,
        gain_p=0.5,
        gain_range=(0.8, 1.2),
        hue_p=0.8,
        hue_max=float(np.deg2rad(40)),
        hue_point_sigma=float(np.deg2rad(5)),
        saturation_p=0.8,
        saturation_range=(0.4, 1.6),
        brightness_p=0.8,
        brightness=0.4,
        contrast_p=0.8,
        contrast_range=(0.6, 1.4),
        color_noise_p=0.5,
        color_noise_sigma=0.03,
        grayscale_p=0.2,
        color_drop_p=0.2,
        drop_p=0.5,
        drop_max=0.5,
        falloff_p=0.3,
        falloff_max=0.6,
        crop_p=0.2,
        occlude_p=0.3,
    ),
}
"""Named training recipes: ``"basic"`` (rotation, small scale, jitter, brightness: the original one),
``"transfer"`` (shape over colour: wide colour changes, grayscale and colour dropout, tilt, wider and
anisotropic scale, density drop and falloff, crops and occluders), ``"transfer_light"`` (transfer with
wider white-balance gains, shade across the cloud and cast shadows) and ``"transfer_organ"`` (transfer with
each organ's own brightness and saturation: a tuft as dark as its ball, a ball as grey as a stem)."""
AUGMENT_PRESETS["transfer_light"] = replace(
    AUGMENT_PRESETS["transfer"],
    gain_range=(0.7, 1.3),
    shade_p=0.5,
    shade_max=0.6,
    shadow_p=0.5,
    shadow_count=(1, 4),
)


AUGMENT_PRESETS["transfer_organ"] = replace(
    AUGMENT_PRESETS["transfer"],
    organ_light_p=0.5,
    organ_light_range=(0.25, 1.25),
    organ_saturation_range=(0.3, 1.3),
)


def _coin(rng: np.random.Generator, p: float) -> bool:
    """True with probability ``p``; draws nothing when p is 0 or 1."""
    return p >= 1 or (p > 0 and rng.random() < p)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) float32 rotation by ``angle`` radians about the unit vector ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return (np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)).astype(np.float32)


def _augment_xyz(xyz: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> None:
    """Rotate, tilt, scale and jitter (N, 3) normalised xyz in place."""
    if cfg.rotate_z:
        c, s = np.cos(a := rng.uniform(0.0, 2.0 * np.pi)), np.sin(a)
        xyz[:] = xyz @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32).T
    if cfg.tilt_max > 0:
        phi = rng.uniform(0.0, 2.0 * np.pi)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        xyz[:] = xyz @ _rotation(axis, rng.uniform(-cfg.tilt_max, cfg.tilt_max)).T
    xyz *= np.float32(rng.uniform(*cfg.scale_range))
    if cfg.anisotropy > 0:
        xyz *= rng.uniform(1 - cfg.anisotropy, 1 + cfg.anisotropy, 3).astype(np.float32)
    if cfg.jitter_sigma > 0:
        noise = rng.normal(0.0, cfg.jitter_sigma, size=xyz.shape)
        xyz += np.clip(noise, -cfg.jitter_clip, cfg.jitter_clip).astype(np.float32)


def hue_rotate(rgb: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """Rotate (N, 3) rgb about the grey axis by ``angle`` radians (scalar or (N,)); keeps each mean(r, g, b).

    Returns:
        (N, 3) float32, not clipped.
    """
    angle = np.asarray(angle, dtype=np.float32)[..., None]
    grey = rgb.mean(axis=1, keepdims=True)
    r, g, b = rgb[:, 0:1], rgb[:, 1:2], rgb[:, 2:3]
    cross = np.concatenate([b - g, r - b, g - r], axis=1) / np.float32(np.sqrt(3.0))
    return grey + (rgb - grey) * np.cos(angle) + cross * np.sin(angle)


def _augment_rgb(rgb: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Colour changes of (N, 3) rgb (0..1); returns a new (N, 3) float32 array in 0..1."""
    n = len(rgb)
    if _coin(rng, cfg.gain_p) and cfg.gain_range != (1.0, 1.0):
        rgb = rgb * rng.uniform(*cfg.gain_range, 3).astype(np.float32)
    if _coin(rng, cfg.hue_p) and (cfg.hue_max > 0 or cfg.hue_point_sigma > 0):
        angle = rng.uniform(-cfg.hue_max, cfg.hue_max)
        if cfg.hue_point_sigma > 0:
            angle = angle + rng.normal(0.0, cfg.hue_point_sigma, n)
        rgb = hue_rotate(rgb, angle)
    if _coin(rng, cfg.saturation_p) and cfg.saturation_range != (1.0, 1.0):
        grey = rgb.mean(axis=1, keepdims=True)
        rgb = grey + (rgb - grey) * np.float32(rng.uniform(*cfg.saturation_range))
    if cfg.brightness > 0 and _coin(rng, cfg.brightness_p):
        rgb = rgb * np.float32(rng.uniform(1 - cfg.brightness, 1 + cfg.brightness))
    if _coin(rng, cfg.contrast_p) and cfg.contrast_range != (1.0, 1.0):
        mean = rgb.mean()
        rgb = mean + (rgb - mean) * np.float32(rng.uniform(*cfg.contrast_range))
    if cfg.color_noise_sigma > 0 and _coin(rng, cfg.color_noise_p):
        rgb = rgb + rng.normal(0.0, cfg.color_noise_sigma, rgb.shape).astype(np.float32)
    rgb = np.clip(rgb, 0.0, 1.0)
    if _coin(rng, cfg.grayscale_p):
        rgb = np.repeat(rgb @ np.array([[0.299], [0.587], [0.114]], dtype=np.float32), 3, axis=1)
    if _coin(rng, cfg.color_drop_p):
        rgb = np.full_like(rgb, cfg.color_drop_value)
    return rgb.astype(np.float32, copy=False)


def _augment_light(xyz: np.ndarray, rgb: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> None:
    """Shade across the cloud and cast shadows on (N, 3) rgb in place, from (N, 3) normalised xyz."""
    if cfg.shade_max > 0 and _coin(rng, cfg.shade_p):
        d = rng.normal(size=3)
        t = xyz @ (d / np.linalg.norm(d)).astype(np.float32)
        lo, hi = float(t.min()), float(t.max())
        t = (t - lo) * np.float32(2.0 / max(hi - lo, 1e-9)) - np.float32(1.0)
        rgb *= (1.0 + np.float32(rng.uniform(0.0, cfg.shade_max)) * t)[:, None]
    if _coin(rng, cfg.shadow_p):
        k = int(rng.integers(cfg.shadow_count[0], cfg.shadow_count[1] + 1))
        centres = xyz[rng.integers(0, len(xyz), k)]
        radii = rng.uniform(*cfg.shadow_radius, k)
        dims = rng.uniform(*cfg.shadow_dim, k).astype(np.float32)
        inside = ((xyz[:, None, :] - centres[None]) ** 2).sum(-1) < radii**2
        rgb *= np.where(inside, dims[None], np.float32(1.0)).min(axis=1)[:, None]


def _augment_organs(
    rgb: np.ndarray, labels: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig
) -> None:
    """Each organ class's own brightness and saturation factor on (N, 3) rgb in place ((N,) `labels`)."""
    if cfg.organ_light_range == (1.0, 1.0) and cfg.organ_saturation_range == (1.0, 1.0):
        return
    if not _coin(rng, cfg.organ_light_p):
        return
    lo, hi = np.log(cfg.organ_light_range[0]), np.log(cfg.organ_light_range[1])
    for c in np.unique(labels):
        gain = np.float32(np.exp(rng.uniform(lo, hi)))
        sat = np.float32(rng.uniform(*cfg.organ_saturation_range))
        m = labels == c
        part = rgb[m]
        grey = part.mean(axis=1, keepdims=True)
        rgb[m] = (grey + (part - grey) * sat) * gain


def augment(
    points: np.ndarray,
    rng: np.random.Generator,
    cfg: AugmentConfig | None = None,
    labels: np.ndarray | None = None,
) -> np.ndarray:
    """Random geometry (rotation, tilt, scale, jitter) and colour changes of one normalised cloud.

    Args:
        points: (N, C>=3) float32 normalised xyz (+ rgb in columns 3:6, changed when C >= 6).
        rng: source of randomness (same generator state -> same output).
        cfg: augmentation settings (basic defaults when None).
        labels: (N,) class ids, for the per-organ light (`AugmentConfig.organ_light_p`; skipped, drawing
            nothing, without them).

    Returns:
        (N, C) float32 augmented copy.
    """
    cfg = cfg or AugmentConfig()
    out = np.array(points, dtype=np.float32, copy=True)
    _augment_xyz(out[:, :3], rng, cfg)
    if out.shape[1] >= 6:
        if labels is not None:
            _augment_organs(out[:, 3:6], np.asarray(labels).reshape(-1), rng, cfg)
        _augment_light(out[:, :3], out[:, 3:6], rng, cfg)
        out[:, 3:6] = _augment_rgb(out[:, 3:6], rng, cfg)
    return out


def _drop_mask(xyz: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray | None:
    if cfg.drop_max <= 0 or not _coin(rng, cfg.drop_p):
        return None
    return rng.random(len(xyz)) >= rng.uniform(0.0, cfg.drop_max)


def _falloff_mask(xyz: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray | None:
    if cfg.falloff_max <= 0 or not _coin(rng, cfg.falloff_p):
        return None
    phi = rng.uniform(0.0, 2.0 * np.pi)
    t = xyz[:, 0] * np.cos(phi) + xyz[:, 1] * np.sin(phi)
    t = (t - t.min()) / max(float(np.ptp(t)), 1e-9)
    return rng.random(len(xyz)) >= rng.uniform(0.0, cfg.falloff_max) * t


def _crop_mask(xyz: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray | None:
    if not _coin(rng, cfg.crop_p):
        return None
    d = rng.normal(size=3)
    proj = xyz @ (d / np.linalg.norm(d))
    return proj <= np.quantile(proj, rng.uniform(cfg.crop_min_keep, 1.0))


def _occlude_mask(xyz: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray | None:
    if not _coin(rng, cfg.occlude_p):
        return None
    k = int(rng.integers(cfg.occluder_count[0], cfg.occluder_count[1] + 1))
    centres = xyz[rng.integers(0, len(xyz), k)]
    radii = rng.uniform(*cfg.occluder_radius_m, k)
    d2 = ((xyz[:, None, :] - centres[None]) ** 2).sum(-1)
    return (d2 >= radii**2).all(axis=1)


def thin_cloud(points: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Rows of a metric cloud kept after random density drop, density falloff, crop and occluders.

    Each step (see :class:`AugmentConfig`) acts on what the previous ones left and is skipped when it would
    leave fewer than ``cfg.min_points`` points, so the result is never empty.

    Args:
        points: (M, C>=3) xyz in metres first.
        rng: source of randomness (no draws when no step is enabled).
        cfg: augmentation settings.

    Returns:
        (K,) int64 sorted row indices, K <= M.
    """
    keep = np.arange(len(points), dtype=np.int64)
    if not cfg.thins:
        return keep
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    for step in (_drop_mask, _falloff_mask, _crop_mask, _occlude_mask):
        mask = step(xyz[keep], rng, cfg)
        if mask is not None and int(mask.sum()) >= cfg.min_points:
            keep = keep[mask]
    return keep
