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
exceeds a threshold. The shipped model (`assets/weights/stage.json`) is fitted by
``python -m perception.stage --data data/seg_train --out assets/weights/stage.json`` (`make stage-model`):
weights on the training split, the threshold on the validation split (the most decayed tufts flagged with
at most 2 % of the other tufts flagged, the rule fixed before looking), true labels and the pipeline's
preprocessing and corrected rule. A pick without a tuft of `STAGE_MIN_POINTS` filament points or without
fruit-ball points, a cloud without colour, and a cloud with one tuft and no reference get no estimate.
"""

from __future__ import annotations

import argparse
import functools
import glob
import importlib.resources
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from perception.labels import FILAMENT, STAGES
from perception.picking import PickResult
from perception.validate import check_output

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
        """Read a model written by ``python -m perception.stage --out PATH``."""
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
            f"{path} is missing; fit it with: python -m perception.stage --data data/seg_train --out {path}"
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


# ----------------------------------------------------------------------------------------------------------
# Fitting (`python -m perception.stage`)


def collect(data: str, split: str, limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows (N, 4) and decayed flags (N,) of the matched usable picks of a dataset split.

    True labels, the pipeline's preprocessing and corrected rule with all camera centres; each usable pick
    with features is matched to the head whose true picking point is nearest (within `MATCH_M`).
    """
    from perception.pipeline import perceive

    xs, ys = [], []
    files = sorted(glob.glob(os.path.join(data, split, "*.npz")))[:limit]
    if not files:
        raise FileNotFoundError(f"no .npz clouds in {os.path.join(data, split)}")
    for path in files:
        d = np.load(path)
        views = np.asarray(d["camera_poses"], dtype=np.float64)[:, :3, 3]
        seen = perceive(d["points"], labels=d["labels"], view_points=views, estimate_stage=False)
        truth = np.asarray(d["picking_points"], dtype=np.float64).reshape(-1, 3)
        feats = tuft_features(seen.points, seen.labels, seen.picks)
        for i, x in feats.items():
            if not seen.picks[i].ok or len(truth) == 0:
                continue
            dist = np.linalg.norm(truth - np.asarray(seen.picks[i].point), axis=1)
            k = int(np.argmin(dist))
            if dist[k] <= MATCH_M:
                xs.append(x)
                ys.append(STAGES[int(d["stages"][k])] == "decayed")
    return np.asarray(xs, np.float64).reshape(-1, len(STAGE_FEATURES)), np.asarray(ys, bool)


def fit_stage_model(
    x_train: np.ndarray, y_train: np.ndarray, x_val: np.ndarray, y_val: np.ndarray, l2: float = 1e-3
) -> StageModel:
    """Weights by L2-regularised logistic regression on the training rows (torch L-BFGS); the threshold the
    lowest score that flags at most `MAX_FALSE_FLAG` of the validation split's non-decayed rows."""
    import torch

    if y_train.all() or not y_train.any() or y_val.all():
        raise ValueError("fitting needs decayed and other tufts in the training split and others in val")
    mean, scale = x_train.mean(axis=0), x_train.std(axis=0) + 1e-9
    a = torch.tensor((x_train - mean) / scale)
    t = torch.tensor(y_train, dtype=torch.float64)
    w = torch.zeros(a.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], max_iter=500, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(a @ w + b, t) + l2 * (w * w).sum()
        loss.backward()
        return loss

    opt.step(closure)
    untuned = StageModel(tuple(mean), tuple(scale), tuple(w.detach().tolist()), float(b.item()), 0.0)
    others = np.sort(untuned.score(x_val[~y_val]))
    allowed = int(np.floor(MAX_FALSE_FLAG * len(others)))  # flag at most this many others
    threshold = float(others[len(others) - allowed - 1])  # scores strictly above it are flagged
    return StageModel(untuned.mean, untuned.scale, untuned.weights, untuned.bias, threshold)


def rates(model: StageModel, x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Fractions of decayed and of other rows flagged."""
    flag = model.decayed(x) if len(x) else np.zeros(0, bool)
    return {
        "decayed_flagged": float(flag[y].mean()) if y.any() else float("nan"),
        "others_flagged": float(flag[~y].mean()) if (~y).any() else float("nan"),
        "decayed": int(y.sum()),
        "others": int((~y).sum()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fit the decayed-tuft stage model (perception.stage).")
    parser.add_argument("--data", default="data/seg_train", help="dataset with train/ and val/ splits")
    parser.add_argument("--out", required=True, help="model JSON to write")
    parser.add_argument("--limit", type=int, default=None, help="use the first N training clouds only")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    try:
        out = check_output(args.out, args.force, what="--out")
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        x_tr, y_tr = collect(args.data, "train", args.limit)
        x_va, y_va = collect(args.data, "val")
        model = fit_stage_model(x_tr, y_tr, x_va, y_va)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    report = {
        "model": model.to_json(),
        "data": args.data,
        "train_clouds_limit": args.limit,
        "rule": f"threshold: most decayed flagged with <= {MAX_FALSE_FLAG} of the other val tufts flagged",
        "train": rates(model, x_tr, y_tr),
        "val": rates(model, x_va, y_va),
        "seconds": round(time.perf_counter() - t0, 1),
        "command": "python -m perception.stage " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("train", "val", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
