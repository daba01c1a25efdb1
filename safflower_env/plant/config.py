"""Configuration of the procedural safflower plant: frozen, validated dataclasses and presets.

All lengths are metres, all angles radians. A `(lo, hi)` tuple is a range that the generator draws from
uniformly (integers inclusive at both ends). Defaults follow `/work/shared/notes/safflower-morphology.md`;
the default `PlantConfig()` is the "potted" preset (a compact single plant like the paper's detached-plant
captures). Every invalid value raises `ValueError` naming the field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safflower_env.labels import STAGES
from safflower_env.plant._checks import _check_range, _check_rgb, _check_value
from safflower_env.plant.appearance import AppearanceConfig

Range = tuple[float, float]
IntRange = tuple[int, int]

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class StageShape:
    """Shape and colour of a head's filament tuft at one growth stage (the paper's Figure 12).

    Attributes:
        length_fraction: exposed fraction of the drawn floret length (opening heads show short florets).
        half_angle_rad: cone half-angle of the outermost florets from the head axis, radians (bloom 52-70
            degrees so that the fan spans about twice the ball diameter).
        droop_rad: extra bend of the distal part of each floret away from the axis, radians (wilting florets
            droop onto the ball; decayed ones collapse below horizontal).
        droop_start: fraction of the floret length where the droop begins (0..1).
        base_rgb: floret colour at its base, 0..255.
        tip_rgb: floret colour at its tip, 0..255.
    """

    length_fraction: Range = (0.9, 1.0)
    half_angle_rad: Range = (35 * _DEG, 60 * _DEG)
    droop_rad: Range = (0.0, 15 * _DEG)
    droop_start: float = 0.35
    base_rgb: tuple[int, int, int] = (240, 140, 30)
    tip_rgb: tuple[int, int, int] = (225, 80, 30)

    def __post_init__(self) -> None:
        _check_range(self, "length_fraction", 0.05, 1.0)
        _check_range(self, "half_angle_rad", 0.0, 100 * _DEG)
        _check_range(self, "droop_rad", 0.0, 170 * _DEG)
        _check_value(self, "droop_start", 0.0, 0.95)
        _check_rgb(self, "base_rgb")
        _check_rgb(self, "tip_rgb")


def _opening() -> StageShape:
    return StageShape((0.4, 0.6), (10 * _DEG, 20 * _DEG), (0.0, 0.0), 0.35, (245, 205, 40), (250, 220, 70))


def _bloom() -> StageShape:
    return StageShape(
        (0.9, 1.0), (52 * _DEG, 70 * _DEG), (0.0, 20 * _DEG), 0.35, (240, 140, 30), (225, 80, 30)
    )


def _wilting() -> StageShape:
    return StageShape(
        (0.8, 1.0), (25 * _DEG, 45 * _DEG), (85 * _DEG, 125 * _DEG), 0.25, (190, 55, 30), (165, 35, 30)
    )


def _decayed() -> StageShape:
    return StageShape(
        (0.5, 0.7), (50 * _DEG, 75 * _DEG), (90 * _DEG, 130 * _DEG), 0.25, (110, 40, 30), (90, 60, 40)
    )


@dataclass(frozen=True)
class HeadConfig:
    """One capitulum: fruit ball (involucre), reflexed outer bracts and the filament tuft.

    Attributes:
        fruit_ball_diameter_m: ovoid ball diameter range, metres (measured 19.5-29.0 mm).
        fruit_ball_height_m: ovoid ball height range along the head axis, metres (17.1-27.3 mm).
        neck_diameter_m: diameter of the filament/fruit-ball junction, metres (2.8-6.6 mm).
        floret_count: florets per head (real heads 20-180; the default keeps the triangle budget).
        floret_length_m: full floret length, metres (20-30 mm); the stage shows `length_fraction` of it.
            Ball height and floret length are drawn correlated with the ball diameter (bigger heads have
            taller balls and longer florets), each still uniform over its range.
        floret_radius_m: floret tube radius, metres.
        floret_sides: polygon sides of each floret tube (3 = triangular prism).
        floret_rings: rings along each floret tube (>= 2).
        bract_count: reflexed outer bracts per head.
        bract_length_m: outer bract length, metres (real ones up to ~38 mm).
        bract_spine_m: spine length at a bract tip, metres (~2 mm).
        peduncle_length_m: stalk length from the branch end to the ball, metres.
        peduncle_radius_m: stalk radius, metres.
        ball_sides: vertices around the ball; ball_rings: rings along it.
        opening, bloom, wilting, decayed: tuft shape and colour per stage.
    """

    fruit_ball_diameter_m: Range = (0.0195, 0.029)
    fruit_ball_height_m: Range = (0.0171, 0.0273)
    neck_diameter_m: Range = (0.0028, 0.0066)
    floret_count: IntRange = (45, 100)
    floret_length_m: Range = (0.020, 0.030)
    floret_radius_m: Range = (0.0004, 0.0006)
    floret_sides: int = 3
    floret_rings: int = 6
    bract_count: IntRange = (6, 10)
    bract_length_m: Range = (0.008, 0.016)
    bract_spine_m: float = 0.002
    peduncle_length_m: Range = (0.02, 0.05)
    peduncle_radius_m: float = 0.0016
    ball_sides: int = 16
    ball_rings: int = 10
    opening: StageShape = field(default_factory=_opening)
    bloom: StageShape = field(default_factory=_bloom)
    wilting: StageShape = field(default_factory=_wilting)
    decayed: StageShape = field(default_factory=_decayed)

    def __post_init__(self) -> None:
        _check_range(self, "fruit_ball_diameter_m", 0.005, 0.06)
        _check_range(self, "fruit_ball_height_m", 0.005, 0.06)
        _check_range(self, "neck_diameter_m", 0.001, 0.015)
        _check_range(self, "floret_count", 1, 300, integer=True)
        _check_range(self, "floret_length_m", 0.005, 0.06)
        _check_range(self, "floret_radius_m", 0.0001, 0.002)
        _check_value(self, "floret_sides", 3, 8, integer=True)
        _check_value(self, "floret_rings", 2, 20, integer=True)
        _check_range(self, "bract_count", 0, 20, integer=True)
        _check_range(self, "bract_length_m", 0.002, 0.04)
        _check_value(self, "bract_spine_m", 0.0, 0.006)
        _check_range(self, "peduncle_length_m", 0.005, 0.2)
        _check_value(self, "peduncle_radius_m", 0.0003, 0.006)
        _check_value(self, "ball_sides", 6, 64, integer=True)
        _check_value(self, "ball_rings", 4, 40, integer=True)
        if self.neck_diameter_m[1] >= self.fruit_ball_diameter_m[0]:
            raise ValueError(
                f"HeadConfig.neck_diameter_m max {self.neck_diameter_m[1]} must be below "
                f"fruit_ball_diameter_m min {self.fruit_ball_diameter_m[0]}"
            )
        for stage in STAGES:
            if not isinstance(getattr(self, stage), StageShape):
                raise ValueError(f"HeadConfig.{stage} must be a StageShape, got {getattr(self, stage)!r}")

    def stage_shape(self, stage: str) -> StageShape:
        """The `StageShape` of a stage name; raises ValueError for unknown names."""
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; valid stages: {', '.join(STAGES)}")
        return getattr(self, stage)


@dataclass(frozen=True)
class LeafConfig:
    """Lanceolate, spine-toothed leaves, spirally arranged (137.5 degrees).

    Attributes:
        length_m: leaf length range low on the plant, metres (50-150 mm).
        width_m: leaf width range low on the plant, metres (13-50 mm).
        top_size_fraction: leaves near the top are scaled by this fraction (smaller near the heads).
        stem_leaves: leaves on the main stem.
        branch_leaves: leaves per primary branch.
        elevation_rad: leaf base angle above horizontal, radians.
        droop_rad: total downward bend from base to tip (arc plus tip droop), radians.
        fold: midrib fold: edge rise as a fraction of the local half-width (0 = flat leaf).
        spines_low, spines_high: marginal spines per side at the stem base and near the top.
        spine_length_m: marginal spine length range, metres.
        rows: vertices along the leaf; cols: vertices across (odd, >= 3).
        double_sided: add a back face (slightly offset) so the leaf renders from both sides.
    """

    length_m: Range = (0.05, 0.12)
    width_m: Range = (0.018, 0.038)
    top_size_fraction: float = 0.45
    stem_leaves: IntRange = (8, 13)
    branch_leaves: IntRange = (1, 2)
    elevation_rad: Range = (25 * _DEG, 55 * _DEG)
    droop_rad: Range = (30 * _DEG, 80 * _DEG)
    fold: Range = (0.15, 0.35)
    spines_low: int = 1
    spines_high: int = 6
    spine_length_m: Range = (0.0012, 0.003)
    rows: int = 9
    cols: int = 5
    double_sided: bool = True

    def __post_init__(self) -> None:
        _check_range(self, "length_m", 0.005, 0.4)
        _check_range(self, "width_m", 0.002, 0.15)
        _check_value(self, "top_size_fraction", 0.05, 1.0)
        _check_range(self, "stem_leaves", 0, 60, integer=True)
        _check_range(self, "branch_leaves", 0, 20, integer=True)
        _check_range(self, "elevation_rad", -60 * _DEG, 90 * _DEG)
        _check_range(self, "droop_rad", 0.0, 150 * _DEG)
        _check_range(self, "fold", 0.0, 1.0)
        _check_value(self, "spines_low", 0, 30, integer=True)
        _check_value(self, "spines_high", 0, 30, integer=True)
        _check_range(self, "spine_length_m", 0.0, 0.01)
        _check_value(self, "rows", 3, 40, integer=True)
        _check_value(self, "cols", 3, 15, integer=True)
        if self.cols % 2 == 0:
            raise ValueError(f"LeafConfig.cols = {self.cols} must be odd (a midrib column), e.g. 5")
        if not isinstance(self.double_sided, bool):
            raise ValueError(f"LeafConfig.double_sided must be a bool, got {self.double_sided!r}")


@dataclass(frozen=True)
class PlantConfig:
    """The whole plant: stem, branches, heads, leaves, stages and colours.

    Attributes:
        height_m: main stem height range, metres (potted 0.35-0.7; field mean ~0.9).
        stem_base_diameter_m: main stem diameter at the ground, metres (field mean 15.8 mm).
        stem_top_fraction: stem diameter at the top as a fraction of the base diameter.
        primary_branches: number of primary branches.
        first_branch_height_m: height of the lowest branch, metres (field 0.2-0.4 m).
        top_branch_fraction: highest branch attachment as a fraction of the stem height.
        branch_angle_rad: primary branch angle from the parent axis at its base, radians (25-45 degrees).
        branch_reach_m: horizontal distance of a branch end from the stem, metres.
        branch_top_fraction: branch-end height as a fraction of the stem height.
        secondary_branch_prob: chance that a primary branch carries one secondary branch.
        heads_per_branch: capitula at each branch end (on short peduncles).
        max_heads: cap on heads per plant (the terminal head included).
        min_head_separation_m: heads closer than this (tuft centres) are dropped: keeps tufts apart.
        max_head_tilt_rad: every head axis lies within this angle of +z, radians.
        stage: None for a mixed-stage plant (terminal head oldest), or one stage name for all heads.
        stage_weights: relative frequency of (opening, bloom, wilting, decayed) on a mixed plant.
        wilting_harvestable: whether wilting heads count as harvestable (opening and bloom always do,
            decayed never).
        color_jitter: per-plant and per-head colour variation (fraction of each channel).
        stem_sides: polygon sides of stem and branch tubes.
        head: capitulum configuration.
        leaf: leaf configuration.
        appearance: colour ranges (`safflower_env.plant.appearance`); drawn from a stream of its own, so
            the geometry of a seed is the same for every appearance.
    """

    height_m: Range = (0.35, 0.7)
    stem_base_diameter_m: Range = (0.006, 0.009)
    stem_top_fraction: float = 0.45
    primary_branches: IntRange = (2, 4)
    first_branch_height_m: Range = (0.12, 0.25)
    top_branch_fraction: float = 0.8
    branch_angle_rad: Range = (25 * _DEG, 45 * _DEG)
    branch_reach_m: Range = (0.07, 0.15)
    branch_top_fraction: Range = (0.72, 0.92)
    secondary_branch_prob: float = 0.0
    heads_per_branch: IntRange = (1, 2)
    max_heads: int = 8
    min_head_separation_m: float = 0.07
    max_head_tilt_rad: float = 40 * _DEG
    stage: str | None = None
    stage_weights: tuple[float, float, float, float] = (0.3, 0.45, 0.15, 0.1)
    wilting_harvestable: bool = True
    color_jitter: float = 0.08
    stem_sides: int = 8
    head: HeadConfig = field(default_factory=HeadConfig)
    leaf: LeafConfig = field(default_factory=LeafConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)

    def __post_init__(self) -> None:
        _check_range(self, "height_m", 0.15, 2.0)
        _check_range(self, "stem_base_diameter_m", 0.002, 0.04)
        _check_value(self, "stem_top_fraction", 0.1, 1.0)
        _check_range(self, "primary_branches", 0, 12, integer=True)
        _check_range(self, "first_branch_height_m", 0.02, 1.5)
        _check_value(self, "top_branch_fraction", 0.2, 0.98)
        _check_range(self, "branch_angle_rad", 5 * _DEG, 80 * _DEG)
        _check_range(self, "branch_reach_m", 0.01, 0.6)
        _check_range(self, "branch_top_fraction", 0.3, 1.1)
        _check_value(self, "secondary_branch_prob", 0.0, 1.0)
        _check_range(self, "heads_per_branch", 1, 5, integer=True)
        _check_value(self, "max_heads", 1, 60, integer=True)
        _check_value(self, "min_head_separation_m", 0.0, 0.5)
        _check_value(self, "max_head_tilt_rad", 0.0, 80 * _DEG)
        if self.stage is not None and self.stage not in STAGES:
            raise ValueError(f"PlantConfig.stage = {self.stage!r} must be None or one of {', '.join(STAGES)}")
        w = self.stage_weights
        try:
            ok = len(w) == 4 and all(math.isfinite(float(x)) and float(x) >= 0 for x in w) and sum(w) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(
                f"PlantConfig.stage_weights = {w!r} must be 4 non-negative numbers (opening, bloom, "
                "wilting, decayed) with a positive sum"
            )
        object.__setattr__(self, "stage_weights", tuple(float(x) for x in w))
        if not isinstance(self.wilting_harvestable, bool):
            raise ValueError(
                f"PlantConfig.wilting_harvestable must be a bool, got {self.wilting_harvestable!r}"
            )
        _check_value(self, "color_jitter", 0.0, 0.5)
        _check_value(self, "stem_sides", 3, 32, integer=True)
        if not isinstance(self.head, HeadConfig):
            raise ValueError(f"PlantConfig.head must be a HeadConfig, got {type(self.head).__name__}")
        if not isinstance(self.leaf, LeafConfig):
            raise ValueError(f"PlantConfig.leaf must be a LeafConfig, got {type(self.leaf).__name__}")
        if not isinstance(self.appearance, AppearanceConfig):
            raise ValueError(
                f"PlantConfig.appearance must be an AppearanceConfig, got {type(self.appearance).__name__}"
            )

    def harvestable(self, stage: str) -> bool:
        """Whether a head of `stage` should be picked under this configuration."""
        if stage == "wilting":
            return self.wilting_harvestable
        return stage in ("opening", "bloom")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (nested dicts, lists for tuples)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlantConfig:
        """Inverse of `to_dict`; unknown keys raise ValueError naming them."""
        return _from_dict(cls, data, "PlantConfig")


_NESTED = {"head": HeadConfig, "leaf": LeafConfig, "opening": StageShape, "bloom": StageShape,
           "wilting": StageShape, "decayed": StageShape, "appearance": AppearanceConfig}  # fmt: skip


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; valid keys: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _NESTED and isinstance(value, dict):
            kwargs[key] = _from_dict(_NESTED[key], value, f"{where}.{key}")
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def potted_config() -> PlantConfig:
    """The product default: a compact single plant (0.35-0.7 m, 2-4 branches, 3-8 well separated heads)."""
    return PlantConfig()


def field_config() -> PlantConfig:
    """A full Xinjiang field plant (mean 0.9 m, 3-8 primary branches, secondary branches, up to 20 heads)."""
    return PlantConfig(
        height_m=(0.65, 1.15),
        stem_base_diameter_m=(0.012, 0.019),
        primary_branches=(3, 8),
        first_branch_height_m=(0.2, 0.4),
        top_branch_fraction=0.85,
        branch_reach_m=(0.1, 0.28),
        branch_top_fraction=(0.75, 0.97),
        secondary_branch_prob=0.5,
        heads_per_branch=(1, 3),
        max_heads=20,
        min_head_separation_m=0.06,
        head=HeadConfig(floret_count=(30, 80), floret_rings=5, peduncle_length_m=(0.02, 0.07)),
        leaf=LeafConfig(
            length_m=(0.07, 0.15), width_m=(0.018, 0.045), stem_leaves=(10, 16), branch_leaves=(1, 3)
        ),
    )


def dwarf_config() -> PlantConfig:
    """A dwarf cultivar: 0.3-0.45 m, few short branches, 2-5 heads close to the leaves."""
    return PlantConfig(
        height_m=(0.3, 0.45),
        stem_base_diameter_m=(0.005, 0.008),
        primary_branches=(1, 3),
        first_branch_height_m=(0.08, 0.16),
        branch_reach_m=(0.05, 0.1),
        max_heads=5,
        min_head_separation_m=0.06,
        leaf=LeafConfig(length_m=(0.04, 0.09), width_m=(0.015, 0.03), stem_leaves=(6, 10)),
    )


def spiny_config() -> PlantConfig:
    """A strongly spined cultivar: spiny leaf margins low and high, long spine-tipped outer bracts."""
    return PlantConfig(
        head=HeadConfig(bract_count=(9, 14), bract_length_m=(0.016, 0.03), bract_spine_m=0.003),
        leaf=LeafConfig(spines_low=3, spines_high=10, spine_length_m=(0.002, 0.0045), width_m=(0.02, 0.045)),
    )


def branchy_config() -> PlantConfig:
    """A many-headed field type: 0.6-1.0 m, 4-8 branches with secondaries, up to 24 smaller heads, tilted."""
    return PlantConfig(
        height_m=(0.6, 1.0),
        stem_base_diameter_m=(0.009, 0.015),
        primary_branches=(4, 8),
        first_branch_height_m=(0.2, 0.35),
        branch_reach_m=(0.08, 0.22),
        secondary_branch_prob=0.7,
        heads_per_branch=(1, 3),
        max_heads=24,
        min_head_separation_m=0.055,
        max_head_tilt_rad=55 * _DEG,
        head=HeadConfig(
            fruit_ball_diameter_m=(0.0195, 0.025),
            fruit_ball_height_m=(0.0171, 0.023),
            floret_count=(30, 70),
            floret_rings=5,
            bract_count=(4, 8),
        ),
        leaf=LeafConfig(length_m=(0.06, 0.13), stem_leaves=(10, 15), branch_leaves=(1, 3)),
    )


def tall_spineless_config() -> PlantConfig:
    """Held out for the shifted domain (never used for training): a tall (1.05-1.3 m), spineless cultivar
    with large, dense, strongly tilted heads on long peduncles and long outer bracts."""
    return PlantConfig(
        height_m=(1.05, 1.3),
        stem_base_diameter_m=(0.014, 0.02),
        primary_branches=(5, 9),
        first_branch_height_m=(0.35, 0.5),
        top_branch_fraction=0.88,
        branch_reach_m=(0.12, 0.3),
        branch_top_fraction=(0.8, 0.98),
        secondary_branch_prob=0.6,
        heads_per_branch=(2, 3),
        max_heads=30,
        min_head_separation_m=0.06,
        max_head_tilt_rad=65 * _DEG,
        head=HeadConfig(
            fruit_ball_diameter_m=(0.024, 0.029),
            fruit_ball_height_m=(0.022, 0.0273),
            floret_count=(110, 160),
            floret_rings=5,
            bract_count=(10, 14),
            bract_length_m=(0.02, 0.032),
            bract_spine_m=0.0,
            peduncle_length_m=(0.04, 0.1),
        ),
        leaf=LeafConfig(
            length_m=(0.1, 0.18),
            width_m=(0.03, 0.06),
            stem_leaves=(12, 18),
            branch_leaves=(1, 3),
            spines_low=0,
            spines_high=0,
        ),
    )


PRESETS: dict[str, PlantConfig] = {
    "potted": potted_config(),
    "field": field_config(),
    "dwarf": dwarf_config(),
    "spiny": spiny_config(),
    "branchy": branchy_config(),
    "tall_spineless": tall_spineless_config(),
}
"""Named configurations (varieties); "potted" is the default of the whole product. "tall_spineless" is held
out for the shifted-domain test set and never used for training."""


def _span(rng: np.random.Generator, lo: float, hi: float, width: float) -> Range:
    """A sub-range of [lo, hi] of ``width`` times its length at a uniform position."""
    a = float(rng.uniform(lo, hi - width * (hi - lo)))
    return (a, a + width * (hi - lo))


def _ispan(rng: np.random.Generator, lo: int, hi: int, width: int) -> IntRange:
    """An integer sub-range of [lo, hi] holding ``width + 1`` values at a uniform position."""
    a = int(rng.integers(lo, hi - width + 1))
    return (a, a + width)


def random_cultivar(rng: np.random.Generator) -> PlantConfig:
    """One cultivar drawn from the envelope of documented safflower sizes (`safflower-morphology.md`).

    Cultivars differ continuously, not as five presets: each call draws a height class in 0.3-1.4 m (plant
    height 0.3-1.5 m in general) with the stem diameter (5-20 mm; field mean 15.8 mm), first-branch height
    (~0.3-0.4 of the height) and branch reach scaling with it, 1-9 primary branches, 0-0.7 secondary-branch
    probability, 3-30 heads, head tilt up to 20-65 degrees; fruit balls inside 19.5-29 mm (height 17.1-27.3
    mm, following the diameter), 25-170 florets, 4-14 outer bracts of 8-34 mm (up to ~38 mm), with or
    without yellow spines; leaves 40-160 mm x 13-50 mm, from spineless to strongly spined. The plant of a
    seed then draws its own values inside these (narrow) ranges as usual.
    Held-out varieties (``tall_spineless``) are named presets, never drawn here.

    Args:
        rng: source of the cultivar's traits (same state -> same config).

    Returns:
        A validated `PlantConfig` (default appearance; the dataset's appearance replaces it).
    """
    h = float(rng.uniform(0.33, 1.38))  # the plant's height range is 0.92-1.08 h: 0.3-1.49 m
    size = (h - 0.33) / 1.05  # 0 (dwarf) .. 1 (tallest)
    stem_d = 0.005 + 0.013 * size + float(rng.uniform(0.0, 0.003))
    ball = _span(rng, 0.0195, 0.029, 0.45)
    ball_h = (max(0.0171, ball[0] * 0.85), min(0.0273, max(ball[1] * 0.95, ball[0] * 0.85 + 0.002)))
    bract_lo = float(rng.uniform(0.008, 0.026))
    bract_spine = 0.0 if rng.random() < 0.3 else float(rng.uniform(0.001, 0.003))
    spines_high = 0 if rng.random() < 0.25 else int(rng.integers(2, 11))
    leaf_len = _span(rng, 0.04, 0.16, 0.45)
    leaf_w = _span(rng, 0.013, 0.05, 0.5)
    first = h * float(rng.uniform(0.28, 0.42))
    branches = _ispan(rng, 1, 9, int(rng.integers(1, 4)))
    heads = int(rng.integers(3, 31))
    return PlantConfig(
        height_m=(0.92 * h, 1.08 * h),
        stem_base_diameter_m=(0.85 * stem_d, 1.1 * stem_d),
        primary_branches=branches,
        first_branch_height_m=(0.85 * first, 1.1 * first),
        top_branch_fraction=float(rng.uniform(0.78, 0.9)),
        branch_angle_rad=_span(rng, 20 * _DEG, 50 * _DEG, 0.5),
        branch_reach_m=(0.05 + 0.08 * size, 0.1 + 0.2 * size),
        branch_top_fraction=(float(rng.uniform(0.7, 0.8)), float(rng.uniform(0.9, 0.98))),
        secondary_branch_prob=float(rng.uniform(0.0, 0.7)) * size,
        heads_per_branch=(1, int(rng.integers(1, 4))),
        max_heads=heads,
        min_head_separation_m=float(rng.uniform(0.055, 0.08)),
        max_head_tilt_rad=float(rng.uniform(20, 65)) * _DEG,
        head=HeadConfig(
            fruit_ball_diameter_m=ball,
            fruit_ball_height_m=ball_h,
            floret_count=_ispan(rng, 25, 170, int(rng.integers(20, 60))),
            floret_rings=int(rng.integers(4, 7)),
            bract_count=_ispan(rng, 4, 14, int(rng.integers(2, 5))),
            bract_length_m=(bract_lo, bract_lo + float(rng.uniform(0.004, 0.008))),
            bract_spine_m=bract_spine,
            peduncle_length_m=_span(rng, 0.015, 0.1, 0.4),
        ),
        leaf=LeafConfig(
            length_m=leaf_len,
            width_m=leaf_w,
            stem_leaves=_ispan(rng, 6, 18, int(rng.integers(3, 6))),
            branch_leaves=(1, int(rng.integers(1, 4))),
            spines_low=min(spines_high, int(rng.integers(0, 4))),
            spines_high=spines_high,
        ),
    )


TRAINING_VARIETIES: tuple[str, ...] = ("potted", "field", "dwarf", "spiny", "branchy")
"""The named varieties that the "mixed" preset draws from (besides random cultivars)."""

MIXED_RANDOM_FRACTION = 0.5
"""Share of the "mixed" preset's plants that are a `random_cultivar`; the rest is a training variety."""

PRESET_CHOICES: tuple[str, ...] = (*PRESETS, "randomised", "mixed")


def preset_config(name: str, seed: int) -> PlantConfig:
    """The `PlantConfig` of preset `name` for the plant of `seed`.

    "randomised": a `random_cultivar` drawn from the seed; "mixed" (training): a random cultivar for a share
    `MIXED_RANDOM_FRACTION` of the seeds, else one of `TRAINING_VARIETIES` (uniformly). Both use their own
    random stream of the seed, so the plant's other draws do not change.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7A51]))
    if name == "mixed":
        if rng.random() < MIXED_RANDOM_FRACTION:
            return random_cultivar(rng)
        name = TRAINING_VARIETIES[int(rng.integers(len(TRAINING_VARIETIES)))]
    elif name == "randomised":
        return random_cultivar(rng)
    if name not in PRESETS:
        raise ValueError(f"unknown plant preset {name!r}; valid presets: {', '.join(PRESET_CHOICES)}")
    return PRESETS[name]
