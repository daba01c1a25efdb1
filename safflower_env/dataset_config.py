"""What `safflower_env.dataset.generate_dataset` generates (`DatasetConfig`) and the seeds and draws that make
it deterministic: each plant's seed from (dataset seed, split, index), the stratified split assignment and
the randomised view cameras."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from perception.cli_common import SPLITS
from perception.validate import check_choice, check_flag, check_number, check_pair
from safflower_env.labels import STAGES, stage_code
from safflower_env.plant.appearance import APPEARANCES
from safflower_env.plant.config import PRESET_CHOICES
from safflower_env.sensors.photometric import LIGHTINGS, RESPONSES

__all__ = [
    "CAPTURES",
    "SPLIT_CHOICES",
    "DatasetConfig",
    "assign_splits",
    "dominant_stage",
    "plant_seed",
    "sample_view_cameras",
]


SPLIT_CHOICES: tuple[str, ...] = ("all", *SPLITS)


_SPLIT_SALT = {"train": 1, "val": 2, "test": 3, "all": 4}
"""Seed salt per requested split: the plants of `--split train` and `--split test` never coincide."""


CAPTURES: tuple[str, ...] = ("single", "fused", "dense", "surface", "mixed")
"""Capture kinds: "single" (`cameras` fused RGB-D cameras per view, the default), "fused" (three cameras
around the plant), "dense" (an all-round photogrammetry-like capture: `dense_views` views fused, noise-free
depth plus `safflower_env.sensors.photogrammetry` artefacts), "surface" (an area-uniform sample of the whole
mesh surface, occluded parts included, like `safflower plant --points`), "mixed" (one of them per view)."""


_MIXED_CAPTURE_P = {"single": 0.55, "fused": 0.15, "dense": 0.1, "surface": 0.2}


@dataclass(frozen=True)
class DatasetConfig:
    """Everything that defines a dataset (same config -> identical files).

    Attributes:
        plants: number of plants, >= 1.
        seed: dataset seed, >= 0.
        views: views rendered per plant (one cloud each), 1..64.
        cameras: cameras fused per view, 1..8 (spread evenly in azimuth around the plant, jittered).
        noise: depth noise preset, "off" or "realistic".
        split: "all" (8:1:1 train/val/test, stratified by stage mix) or one split that gets every cloud.
        preset: plant variety, a name of `safflower_env.plant.config.PRESET_CHOICES` ("mixed": a training
            variety per plant).
        txt: also write the `x y z r g b label` text export.
        distance_range_m: camera distance from the look-at point, metres, within [0.15, 3].
        elevation_range_rad: camera elevation above the horizontal through the look-at point, radians,
            within [-pi/2, pi/2] (default 5-50 degrees).
        width, height: sensor image size, pixels (D435-class default 640 x 480).
        crop_margin_m: margin around the plant's bounding box for the crop box, metres, in [0, 1].
        split_ratios: train/val/test fractions for split="all" (positive, summing to 1).
        appearance: plant colour ranges, a name of `safflower_env.plant.appearance.APPEARANCES`.
        lighting: light randomisation per view, a name of `safflower_env.sensors.photometric.LIGHTINGS`.
        response: camera colour response per view, a name of `safflower_env.sensors.photometric.RESPONSES`.
        capture: one of `CAPTURES`; "fused", "dense" and "mixed" need `cameras == 1`.
        hfov_deg: horizontal field of view of the sensor camera, degrees, in [20, 120].
        dense_views: views fused by a "dense" capture, 4..48.
    """

    plants: int = 10
    seed: int = 0
    views: int = 1
    cameras: int = 1
    noise: str = "realistic"
    split: str = "all"
    preset: str = "potted"
    txt: bool = False
    distance_range_m: tuple[float, float] = (0.5, 1.0)
    elevation_range_rad: tuple[float, float] = (math.radians(5.0), math.radians(50.0))
    width: int = 640
    height: int = 480
    crop_margin_m: float = 0.05
    split_ratios: tuple[float, float, float] = (0.8, 0.1, 0.1)
    appearance: str = "randomised"
    lighting: str = "fixed"
    response: str = "ideal"
    capture: str = "single"
    hfov_deg: float = 87.0
    dense_views: int = 12

    def __post_init__(self) -> None:
        check_number("DatasetConfig", "plants", self.plants, 1, 10**6, integer=True)
        check_number("DatasetConfig", "seed", self.seed, 0, 2**63 - 1, integer=True)
        check_number("DatasetConfig", "views", self.views, 1, 64, integer=True)
        check_number("DatasetConfig", "cameras", self.cameras, 1, 8, integer=True)
        check_choice("DatasetConfig", "noise", self.noise, ("off", "realistic"))
        check_choice("DatasetConfig", "split", self.split, SPLIT_CHOICES)
        if self.split == "all" and self.plants < 3:  # assign_splits gives each split >= 1 plant from 3 on
            raise ValueError(
                f"DatasetConfig.plants={self.plants} with split='all' leaves the val and test splits empty; "
                "give at least 3 plants (or one split, e.g. --split train)"
            )

        check_choice("DatasetConfig", "preset", self.preset, PRESET_CHOICES)
        check_choice("DatasetConfig", "appearance", self.appearance, tuple(APPEARANCES))
        check_choice("DatasetConfig", "lighting", self.lighting, tuple(LIGHTINGS))
        check_choice("DatasetConfig", "response", self.response, tuple(RESPONSES))
        check_choice("DatasetConfig", "capture", self.capture, CAPTURES)
        if self.capture not in ("single", "surface") and self.cameras != 1:
            raise ValueError(f"DatasetConfig.capture={self.capture!r} needs cameras=1, got {self.cameras}")
        check_number("DatasetConfig", "hfov_deg", self.hfov_deg, 20.0, 120.0)
        check_number("DatasetConfig", "dense_views", self.dense_views, 4, 48, integer=True)
        check_flag("DatasetConfig", "txt", self.txt)
        check_pair("DatasetConfig", "distance_range_m", self.distance_range_m, 0.15, 3.0)
        check_pair(
            "DatasetConfig", "elevation_range_rad", self.elevation_range_rad, -math.pi / 2, math.pi / 2
        )
        check_number("DatasetConfig", "width", self.width, 16, 4096, integer=True)
        check_number("DatasetConfig", "height", self.height, 16, 4096, integer=True)
        check_number("DatasetConfig", "crop_margin_m", self.crop_margin_m, 0.0, 1.0)
        r = tuple(self.split_ratios)
        if len(r) != 3 or any(not isinstance(x, (int, float)) or x <= 0 for x in r) or abs(sum(r) - 1) > 1e-6:
            raise ValueError(
                f"DatasetConfig.split_ratios must be 3 positive fractions summing to 1, got {r!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of the fields."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def plant_seed(seed: int, split: str, index: int) -> int:
    """The 63-bit generator seed of plant `index` of a dataset (`seed`, requested `split`)."""
    state = np.random.SeedSequence([int(seed), _SPLIT_SALT[split], int(index)]).generate_state(1, np.uint64)
    return int(state[0] >> np.uint64(1))


def _view_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """Generator for plant `index`'s camera poses and depth noise (independent of its plant seed stream)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), _SPLIT_SALT[split], int(index), 7]))


def dominant_stage(stages: Iterable[str]) -> int:
    """Stage code that occurs most often among a plant's heads (ties: the earliest stage; -1 if none)."""
    codes = [stage_code(s) for s in stages]
    if not codes:
        return -1
    return int(np.argmax(np.bincount(codes, minlength=len(STAGES))))


def assign_splits(
    strata: np.ndarray, ratios: tuple[float, float, float], rng: np.random.Generator
) -> np.ndarray:
    """Stratified train/val/test assignment.

    Items are shuffled, ordered by stratum, and val/test positions are spread evenly along that order, so
    every stratum gets its share of each split (up to rounding) and the global counts follow `ratios`
    (at least one val and one test item once there are 3 or more items).

    Args:
        strata: (P,) int stratum of each item (e.g. dominant stage code).
        ratios: train/val/test fractions.
        rng: shuffles items within strata.

    Returns:
        (P,) int64 split code per item: 0 train, 1 val, 2 test.
    """
    strata = np.asarray(strata)
    p = len(strata)
    n_val = int(round(p * ratios[1]))
    n_test = int(round(p * ratios[2]))
    if p >= 3:
        n_val, n_test = max(n_val, 1), max(n_test, 1)
    n_val, n_test = min(n_val, p), min(n_test, max(p - n_val, 0))
    order = np.lexsort((rng.permutation(p), strata))  # by stratum, random within a stratum
    codes_in_order = np.zeros(p, dtype=np.int64)
    held = n_val + n_test
    if held:
        positions = np.floor((np.arange(held) + 0.5) * p / held).astype(np.int64)  # spread along the order
        kinds = np.ones(held, dtype=np.int64)
        if n_test:
            kinds[np.floor((np.arange(n_test) + 0.5) * held / n_test).astype(np.int64)] = 2
        codes_in_order[positions] = kinds
    out = np.empty(p, dtype=np.int64)
    out[order] = codes_in_order
    return out


def sample_view_cameras(
    rng: np.random.Generator,
    target: np.ndarray,
    cameras: int,
    distance_range_m: tuple[float, float],
    elevation_range_rad: tuple[float, float],
    avoid_azimuth_rad: float | None = math.pi,
    avoid_half_width_rad: float = math.radians(50.0),
) -> np.ndarray:
    """Random camera positions for one view, spread evenly in azimuth around the target.

    The azimuths cover the circle except a sector around `avoid_azimuth_rad` (where the arm stands: a camera
    there would look through the arm), with a random offset and a small jitter.

    Args:
        rng: source of randomness.
        target: (3,) world look-at point, metres.
        cameras: number of cameras.
        distance_range_m: distance from the target, metres.
        elevation_range_rad: elevation above the target's horizontal plane, radians.
        avoid_azimuth_rad: centre of the excluded sector, radians about +z from +x (None: no sector).
        avoid_half_width_rad: half-width of the excluded sector, radians.

    Returns:
        (cameras, 3) float64 world positions, metres.
    """
    half = 0.0 if avoid_azimuth_rad is None else avoid_half_width_rad
    start = (0.0 if avoid_azimuth_rad is None else avoid_azimuth_rad) + half
    arc = 2 * math.pi - 2 * half
    step = 1.0 / cameras
    frac = (rng.uniform(0.0, 1.0) + np.arange(cameras) * step) % 1.0
    if cameras > 1:
        frac = np.clip(frac + rng.uniform(-0.15, 0.15, cameras) * step, 0.0, 1.0)
    azimuth = start + frac * arc
    elevation = rng.uniform(*elevation_range_rad, cameras)
    distance = rng.uniform(*distance_range_m, cameras)
    offset = np.column_stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    return np.asarray(target, float)[None, :] + distance[:, None] * offset
