"""Perceived growth stage of each picked head: is its filament tuft decayed?

A harvester must skip decayed heads, and it has only the perceived cloud to tell them (never the truth).
Decayed florets are dark brown, duller than blooming ones, and collapsed onto the ball
(`safflower-morphology.md`: "collapsed below horizontal, shrunk, dark"), so each tuft gets four features
(`STAGE_FEATURES`):

- ``value``: median max(r, g, b) of its filament points (rgb 0..1);
- ``relative``: ``value`` / the brightest tuft's of the same plant (this cloud's, or an earlier perception's,
  `reference`, when brighter: same light, same camera);
- ``saturation``: median (max - min) / max of its rgb;
- ``offset_mm``: how far the filament centroid sits beyond the fruit-ball centre along the head axis, mm.

A logistic model on the standardised features (`StageModel`) flags a tuft as decayed when its score
exceeds a threshold. The shipped model (`assets/weights/stage.json`) is fitted (`perception.stage_fit`) by
``python -m safflower_cli.stage --data data/seg_train --out assets/weights/stage.json`` (`make stage-model`):
weights on the training split, the threshold on the validation split (the most decayed tufts flagged with
at most 2 % of the other tufts flagged, the rule fixed before looking), true labels and the pipeline's
preprocessing and corrected rule. A pick without a tuft of `STAGE_MIN_POINTS` filament points or without
fruit-ball points, a cloud without colour, and a cloud with one tuft and no reference get no estimate.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from perception.labels import FILAMENT
from perception.picking import PickResult

STAGE_FEATURES = ("value", "relative", "saturation", "offset_mm")
"""Tuft features of the stage model, in this order."""
STAGE_TUFT_RADIUS_M = 0.05
"""Filament points within this distance of a pick's filament centroid (the nearest pick's) form its tuft."""
STAGE_MIN_POINTS = 10
"""Fewer tuft points than this: no stage estimate."""
MAX_FALSE_FLAG = 0.02
"""The fitting rule: at most this fraction of the validation split's non-decayed tufts flagged."""
MATCH_M = 0.03
"""A pick is matched to the head whose true picking point is nearest, within this distance (fitting only)."""


def tuft_masks(points: np.ndarray, labels: np.ndarray, picks: list[PickResult]) -> dict[int, np.ndarray]:
    """Per pick with a tuft: a boolean mask over the filament points ``points[labels == FILAMENT]`` of its
    tuft (within `STAGE_TUFT_RADIUS_M` of its filament centroid, nearest tuft only, at least
    `STAGE_MIN_POINTS`), by pick index."""
    fil = points[labels == FILAMENT]
    with_tuft = [i for i, p in enumerate(picks) if p.n_filament > 0]
    if len(fil) == 0 or not with_tuft:
        return {}
    centres = np.stack([np.asarray(picks[i].filament_centroid, dtype=np.float64) for i in with_tuft])
    dist, owner = cKDTree(centres).query(fil[:, :3].astype(np.float64))
    out = {}
    for k, i in enumerate(with_tuft):
        mine = (owner == k) & (dist <= STAGE_TUFT_RADIUS_M)
        if int(mine.sum()) >= STAGE_MIN_POINTS:
            out[i] = mine
    return out


def tuft_values(
    points: np.ndarray,
    labels: np.ndarray,
    picks: list[PickResult],
    masks: dict[int, np.ndarray] | None = None,
) -> dict[int, float]:
    """Per pick with a tuft (`tuft_masks`, or `masks` when already computed), the median max(r, g, b) of its
    filament points, by pick index; {} for a cloud without colour ((K, 3))."""
    if points.shape[1] < 6:
        return {}
    rgb = points[labels == FILAMENT, 3:6]
    masks = tuft_masks(points, labels, picks) if masks is None else masks
    return {i: float(np.median(rgb[m].max(axis=1))) for i, m in masks.items()}


def tuft_features(
    points: np.ndarray,
    labels: np.ndarray,
    picks: list[PickResult],
    reference: float | None = None,
    masks: dict[int, np.ndarray] | None = None,
) -> dict[int, np.ndarray]:
    """Per pick with a tuft and fruit-ball points, its (4,) `STAGE_FEATURES` row, by pick index.

    Args:
        points: (K, 6) xyz metres + rgb 0..1; labels: (K,) class ids; picks: the rule's results.
        reference: the brightest tuft value seen earlier of the same plant, or None.
        masks: `tuft_masks(points, labels, picks)` when already computed.

    Returns:
        {} when the cloud has no colour, no tuft, or one tuft and no reference.
    """
    if points.shape[1] < 6:
        return {}
    fil = points[labels == FILAMENT]
    masks = tuft_masks(points, labels, picks) if masks is None else masks
    if not masks or (len(masks) < 2 and reference is None):
        return {}
    rgb = {i: fil[m, 3:6].astype(np.float64) for i, m in masks.items()}
    value = {i: float(np.median(c.max(axis=1))) for i, c in rgb.items()}
    brightest = max(max(value.values()), reference or 0.0)
    if brightest <= 0:
        return {}
    out = {}
    for i, c in rgb.items():
        pick = picks[i]
        if pick.n_fruit_ball <= 0:
            continue
        top = c.max(axis=1)
        saturation = float(np.median((top - c.min(axis=1)) / np.maximum(top, 1e-3)))
        offset = np.asarray(pick.filament_centroid, float) - np.asarray(pick.ball_center, float)
        offset_mm = 1000.0 * float(offset @ np.asarray(pick.axis, float))
        out[i] = np.array([value[i], value[i] / brightest, saturation, offset_mm])
    return out


@dataclass(frozen=True)
class StageModel:
    """Logistic decayed-tuft model: ``score = ((x - mean) / scale) @ weights + bias``, decayed when
    ``score > threshold`` (x: the (4,) `STAGE_FEATURES` row)."""

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    weights: tuple[float, ...]
    bias: float
    threshold: float
    features: tuple[str, ...] = STAGE_FEATURES

    def __post_init__(self) -> None:
        n = len(self.features)
        if tuple(self.features) != STAGE_FEATURES:
            raise ValueError(f"StageModel.features must be {STAGE_FEATURES}, got {tuple(self.features)}")
        arrays = (self.mean, self.scale, self.weights)
        if any(len(a) != n for a in arrays) or not np.all(np.isfinite(np.concatenate(arrays))):
            raise ValueError(f"StageModel mean, scale and weights must be {n} finite numbers each")
        if min(self.scale) <= 0 or not np.isfinite([self.bias, self.threshold]).all():
            raise ValueError("StageModel scale must be positive and bias, threshold finite")

    def score(self, x: np.ndarray) -> np.ndarray:
        """(N,) scores of (N, 4) feature rows (higher: more likely decayed)."""
        z = (np.asarray(x, np.float64) - np.asarray(self.mean)) / np.asarray(self.scale)
        return z @ np.asarray(self.weights) + self.bias

    def decayed(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: the rows flagged as decayed."""
        return self.score(x) > self.threshold

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict) -> StageModel:
        keys = ("mean", "scale", "weights", "features")
        try:
            kw = {k: (tuple(d[k]) if k in keys else float(d[k])) for k in (*keys, "bias", "threshold")}
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(
                f"not a stage model (needs {', '.join((*keys, 'bias', 'threshold'))}): {err}"
            ) from err
        return cls(**kw)

    @classmethod
    def load(cls, path: str | Path) -> StageModel:
        """Read a model written by ``python -m safflower_cli.stage --out PATH``."""
        with open(path) as f:
            d = json.load(f)
        return cls.from_json(d.get("model", d))


def shipped_stage_path() -> Path:
    return Path(str(importlib.resources.files("assets").joinpath("weights", "stage.json")))


@functools.lru_cache(maxsize=1)
def shipped_stage_model() -> StageModel:
    """The shipped `assets/weights/stage.json` (raises FileNotFoundError with the command that makes it)."""
    path = shipped_stage_path()
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing; fit it with: python -m safflower_cli.stage --data data/seg_train "
            f"--out {path}"
        )
    return StageModel.load(path)


def estimate_stages(
    points: np.ndarray,
    labels: np.ndarray,
    picks: list[PickResult],
    reference: float | None = None,
    model: StageModel | None = None,
    masks: dict[int, np.ndarray] | None = None,
) -> list[str | None]:
    """Per pick, "decayed" when the stage model flags its tuft, else None (not estimated or not decayed).

    Args:
        points: (K, 6) xyz metres + rgb 0..1; labels: (K,) class ids; picks: the rule's results.
        reference: an earlier brightest-tuft value (`Perception.brightest_tuft`), or None.
        model: the stage model (default: the shipped one).
        masks: `tuft_masks(points, labels, picks)` when already computed.

    Returns:
        One entry per pick.
    """
    out: list[str | None] = [None] * len(picks)
    feats = tuft_features(points, labels, picks, reference, masks)
    if not feats:
        return out
    model = shipped_stage_model() if model is None else model
    idx = list(feats)
    for i, flag in zip(idx, model.decayed(np.stack([feats[i] for i in idx]))):
        if flag:
            out[i] = "decayed"
    return out
