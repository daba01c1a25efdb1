"""Plant appearance: the colours the generator paints on each organ, drawn per plant from wide ranges.

A living safflower plant is green almost everywhere: involucre and bracts, leaves, stems and peduncles share
overlapping hues; what separates them is shape and place, not colour (`shared/notes/safflower-morphology.md`,
"Appearance that a perception model must not lean on"). `AppearanceConfig` holds the ranges; `sample_palette`
draws one plant's `Palette` from them with its own random stream (seeded from the plant seed), so the
geometry of a seed never depends on its appearance.

Modes:
- ``"classic"``: the fixed palette of the first releases (kept for comparison: every organ one flat colour).
- ``"randomised"``: per plant, one base green (HSV hue/saturation/value drawn from the config), per-organ
  offsets that keep fruit ball, leaf and stem overlapping, stage colours of the florets shifted in hue,
  saturation and value, a lignified tan lower stem, senescent (yellow to brown) lower leaves, brown dry bracts
  on decayed heads, lighter bract tips with yellow spines, a pale leaf midrib and a lighter leaf underside,
  and per-vertex mottling.

Sources of the ranges: the colour facts of `safflower-morphology.md` (all estimates there: "treat all colour
numbers as ranges to randomise over, never as constants"); hue 65-135 degrees spans yellow-green to
blue-green foliage, value 0.2-0.7 dark glossy to pale leaves; stage colours opening (245,205,40), bloom
(240,140,30)-(225,80,30), decaying (175,40,30), decayed (110,40,30)-(90,60,40), bracts (70,110,40).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.colors import hsv_to_rgb, rgb_to_hsv

from perception.validate import check_choice
from safflower_env.labels import STAGES
from safflower_env.plant._checks import _check_range, _check_value

__all__ = ["APPEARANCES", "AppearanceConfig", "Palette", "sample_palette"]

Range = tuple[float, float]
MODES = ("classic", "randomised")


@dataclass(frozen=True)
class AppearanceConfig:
    """Ranges of a plant's colours (HSV: hue in degrees, saturation and value in 0..1).

    Attributes:
        mode: "classic" (the fixed palette) or "randomised".
        green_hue_deg: hue of the plant's base green, degrees.
        green_saturation: saturation of the base green.
        green_value: value (brightness) of the base green.
        organ_hue_spread_deg: each of fruit ball, leaf and stem shifts its hue by up to +- this, degrees.
        organ_value_spread: each organ scales its value by a factor in [1 - s, 1 + s].
        floret_hue_shift_deg: the florets' stage colours shift their hue by up to +- this, degrees.
        floret_saturation_scale: stage colours' saturation is scaled by a factor in this range.
        floret_value_scale: stage colours' value is scaled by a factor in this range.
        tan_hue_deg: hue of the lignified lower stem, degrees.
        lignified_fraction: the stem is tan up to this fraction of the plant height (then blends to green).
        senescent_fraction: leaves attached below this fraction of the height senesce (yellow, then brown).
        mottle: per-vertex brightness noise amplitude (fraction).
    """

    mode: str = "randomised"
    green_hue_deg: Range = (65.0, 135.0)
    green_saturation: Range = (0.3, 0.85)
    green_value: Range = (0.2, 0.7)
    organ_hue_spread_deg: float = 12.0
    organ_value_spread: float = 0.25
    floret_hue_shift_deg: float = 12.0
    floret_saturation_scale: Range = (0.7, 1.1)
    floret_value_scale: Range = (0.7, 1.1)
    tan_hue_deg: Range = (35.0, 55.0)
    lignified_fraction: Range = (0.0, 0.5)
    senescent_fraction: Range = (0.0, 0.4)
    mottle: Range = (0.02, 0.12)

    def __post_init__(self) -> None:
        check_choice("AppearanceConfig", "mode", self.mode, MODES)
        for name, lo, hi in (
            ("green_hue_deg", 0.0, 360.0),
            ("green_saturation", 0.0, 1.0),
            ("green_value", 0.0, 1.0),
            ("floret_saturation_scale", 0.0, 3.0),
            ("floret_value_scale", 0.0, 3.0),
            ("tan_hue_deg", 0.0, 360.0),
            ("lignified_fraction", 0.0, 1.0),
            ("senescent_fraction", 0.0, 1.0),
            ("mottle", 0.0, 0.5),
        ):
            _check_range(self, name, lo, hi)
        for name, hi in (
            ("organ_hue_spread_deg", 90.0),
            ("organ_value_spread", 0.9),
            ("floret_hue_shift_deg", 90.0),
        ):
            _check_value(self, name, 0.0, hi)
            object.__setattr__(self, name, float(getattr(self, name)))


APPEARANCES: dict[str, AppearanceConfig] = {
    "classic": AppearanceConfig(mode="classic"),
    "randomised": AppearanceConfig(),
    # The shifted-domain palette of the cross-domain protocol (never used for training): glaucous, greyish
    # blue-greens, paler and less saturated than the training range, with redder florets.
    "glaucous": AppearanceConfig(
        green_hue_deg=(138.0, 165.0),
        green_saturation=(0.12, 0.32),
        green_value=(0.45, 0.8),
        floret_hue_shift_deg=20.0,
        floret_saturation_scale=(0.9, 1.2),
        floret_value_scale=(0.6, 0.9),
        tan_hue_deg=(25.0, 35.0),
        lignified_fraction=(0.3, 0.7),
        senescent_fraction=(0.3, 0.6),
        mottle=(0.1, 0.2),
    ),
}
"""Named appearance settings: "randomised" is the default; "glaucous" is held out for the shifted domain."""


def _rgb(h_deg: float, s: float, v: float) -> np.ndarray:
    return hsv_to_rgb([(h_deg % 360.0) / 360.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1))]) * 255.0


def _shift(
    rgb: tuple[int, int, int] | np.ndarray, dh_deg: float, s_scale: float, v_scale: float
) -> np.ndarray:
    h, s, v = rgb_to_hsv(np.asarray(rgb, dtype=np.float64) / 255.0)
    return _rgb(h * 360.0 + dh_deg, s * s_scale, v * v_scale)


@dataclass(frozen=True)
class Palette:
    """One plant's colours, RGB 0..255 float arrays (3,), and its own random stream for per-vertex noise.

    Attributes:
        ball: stage name -> (rgb at the base, rgb at the neck) of the involucre.
        bract, bract_tip, spine: outer bract blade, its lighter tip, and yellow spines.
        floret: stage name -> (base rgb, tip rgb) of the florets.
        dry: brown of the dry bracts of decayed heads (None: decayed bracts stay green, as in "classic").
        leaf, midrib, leaf_back_gain: leaf blade, pale midrib, per-channel gain of the underside.
        leaf_spine: leaf marginal spine colour.
        senescent_yellow, senescent_brown: colours lower leaves age to.
        senescent_fraction: leaves attached below this height fraction senesce.
        stem_green, stem_tan: upper (green) and lignified (tan) stem colour.
        lignified_fraction: height fraction up to which the stem is tan.
        mottle: per-vertex brightness noise amplitude.
        rng: the palette's random stream (per-vertex mottling), independent of the geometry's.
    """

    ball: dict[str, tuple[np.ndarray, np.ndarray]]
    bract: np.ndarray
    bract_tip: np.ndarray
    spine: np.ndarray
    floret: dict[str, tuple[np.ndarray, np.ndarray]]
    dry: np.ndarray | None
    leaf: np.ndarray
    midrib: np.ndarray
    leaf_back_gain: np.ndarray
    leaf_spine: np.ndarray
    senescent_yellow: np.ndarray
    senescent_brown: np.ndarray
    senescent_fraction: float
    stem_green: np.ndarray
    stem_tan: np.ndarray
    lignified_fraction: float
    mottle: float
    rng: np.random.Generator

    def mottled(self, colors: np.ndarray) -> np.ndarray:
        """`colors` (..., 3) with per-vertex brightness noise of amplitude `mottle` (same shape)."""
        if self.mottle <= 0:
            return colors
        gain = 1.0 + self.rng.uniform(-self.mottle, self.mottle, colors.shape[:-1] + (1,))
        return colors * gain

    def bract_colors(self, stage: str) -> tuple[np.ndarray, np.ndarray]:
        """(blade, tip) colour of a head's outer bracts at `stage` (dry brown on decayed heads)."""
        if stage == "decayed" and self.dry is not None:
            return self.dry, self.dry * 1.15
        return self.bract, self.bract_tip

    def stem_color(self, height_fraction: np.ndarray) -> np.ndarray:
        """(N, 3) stem colour at heights `height_fraction` (N,) of the plant: tan low, green above."""
        t = np.clip(np.asarray(height_fraction, dtype=np.float64), 0.0, 1.0)
        if self.lignified_fraction > 0:  # randomised: tan up to the lignified height, blending over 20 %
            w = np.clip((t - self.lignified_fraction) / 0.2 + 0.5, 0.0, 1.0)[:, None]
        else:  # classic: the original smooth tan-to-green gradient
            w = (t**0.6)[:, None]
        return self.stem_tan + (self.stem_green - self.stem_tan) * w

    def senesce(self, colors: np.ndarray, height_fraction: float) -> np.ndarray:
        """Leaf colours (K, 3) of a leaf attached at `height_fraction`, aged towards yellow then brown."""
        if height_fraction >= self.senescent_fraction or self.senescent_fraction <= 0:
            return colors
        age = 1.0 - height_fraction / self.senescent_fraction  # 0 at the limit, 1 at the ground
        target = self.senescent_yellow + (self.senescent_brown - self.senescent_yellow) * age
        return colors + (target - colors) * min(1.0, 0.35 + age)


def _classic(
    stage_colors: dict[str, tuple[tuple[int, ...], tuple[int, ...]]], rng: np.random.Generator
) -> Palette:
    a = np.array
    return Palette(
        ball={
            "opening": (a([80.0, 118.0, 42.0]), a([128.0, 146.0, 62.0])),
            "bloom": (a([80.0, 118.0, 42.0]), a([128.0, 146.0, 62.0])),
            "wilting": (a([80.0, 118.0, 42.0]), a([140.0, 140.0, 58.0])),
            "decayed": (a([96.0, 96.0, 44.0]), a([120.0, 104.0, 54.0])),
        },
        bract=a([70.0, 110.0, 40.0]),
        bract_tip=a([150.0, 150.0, 60.0]),
        spine=a([205.0, 190.0, 90.0]),
        floret={k: (a(b, dtype=float), a(t, dtype=float)) for k, (b, t) in stage_colors.items()},
        dry=None,
        leaf=a([46.0, 96.0, 34.0]),
        midrib=a([104.0, 146.0, 66.0]),
        leaf_back_gain=a([1.2, 1.15, 1.2]),
        leaf_spine=a([205.0, 195.0, 110.0]),
        senescent_yellow=a([190.0, 170.0, 60.0]),
        senescent_brown=a([110.0, 80.0, 45.0]),
        senescent_fraction=0.0,
        stem_green=a([104.0, 148.0, 58.0]),
        stem_tan=a([166.0, 150.0, 88.0]),
        lignified_fraction=0.0,
        mottle=0.0,
        rng=rng,
    )


def sample_palette(
    cfg: AppearanceConfig,
    stage_colors: dict[str, tuple[tuple[int, ...], tuple[int, ...]]],
    seed: int,
) -> Palette:
    """Draw one plant's palette.

    Args:
        cfg: the ranges.
        stage_colors: stage name -> (base rgb, tip rgb) of the florets from the plant's `HeadConfig`.
        seed: the plant seed; the palette's stream is `SeedSequence([seed, 0xC010])`, apart from the geometry.

    Returns:
        `Palette`.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC010]))
    if cfg.mode == "classic":
        return _classic(stage_colors, rng)
    u = rng.uniform
    h0, s0, v0 = u(*cfg.green_hue_deg), u(*cfg.green_saturation), u(*cfg.green_value)
    dh, dv = cfg.organ_hue_spread_deg, cfg.organ_value_spread

    def organ(hue_bias: float = 0.0, sat: float = 1.0, val: float = 1.0) -> np.ndarray:
        return _rgb(h0 + hue_bias + u(-dh, dh), s0 * sat * u(0.85, 1.15), v0 * val * u(1 - dv, 1 + dv))

    leaf = organ()
    ball = organ(val=1.1)
    bract = organ()
    stem = organ(hue_bias=-5.0, sat=0.85, val=1.15)
    yellow = _rgb(u(48.0, 60.0), u(0.55, 0.8), u(0.6, 0.85))
    fh, (fs0, fs1), (fv0, fv1) = cfg.floret_hue_shift_deg, cfg.floret_saturation_scale, cfg.floret_value_scale
    floret = {}
    for stage in STAGES:
        base, tip = stage_colors[stage]
        d, ss, vv = u(-fh, fh), u(fs0, fs1), u(fv0, fv1)
        floret[stage] = (_shift(base, d, ss, vv), _shift(tip, d + u(-4, 4), ss, vv))
    low, high = ball * u(0.8, 0.95), ball * u(1.0, 1.2)
    dry = _rgb(u(30.0, 50.0), u(0.35, 0.6), u(0.3, 0.5))
    ball_by_stage = {
        "opening": (low, high),
        "bloom": (low, high),
        "wilting": (low, high + (yellow - high) * u(0.1, 0.4)),
        "decayed": (low + (dry - low) * u(0.5, 1.0), high + (dry * 1.2 - high) * u(0.5, 1.0)),
    }
    return Palette(
        ball=ball_by_stage,
        bract=bract,
        bract_tip=bract + (yellow - bract) * u(0.3, 0.6),
        spine=yellow,
        floret=floret,
        dry=dry,
        leaf=leaf,
        midrib=leaf + (_rgb(h0 - 10.0, s0 * 0.5, min(1.0, v0 * 1.6 + 0.1)) - leaf) * u(0.4, 0.8),
        leaf_back_gain=np.array([1.0, 1.0, 1.0]) * u(1.05, 1.3) + u(-0.05, 0.05, 3),
        leaf_spine=yellow,
        senescent_yellow=_rgb(u(45.0, 60.0), u(0.45, 0.75), u(0.5, 0.75)),
        senescent_brown=_rgb(u(20.0, 38.0), u(0.4, 0.65), u(0.22, 0.4)),
        senescent_fraction=u(*cfg.senescent_fraction),
        stem_green=stem,
        stem_tan=_rgb(u(*cfg.tan_hue_deg), u(0.25, 0.5), u(0.45, 0.7)),
        lignified_fraction=max(u(*cfg.lignified_fraction), 1e-6),
        mottle=u(*cfg.mottle),
        rng=rng,
    )
