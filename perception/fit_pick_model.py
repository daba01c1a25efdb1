"""Fit the learned per-head correction of the picking rule (`perception.pick_model`).

``python -m safflower_cli.fit_pick_model --data data/pick_train_cultivars data/pick_train_potted --out
assets/weights/pick_model.json`` (`make pick-model`, which also makes the two training sets): for every
single-view cloud of the `train` splits, the pipeline's outlier filter and true labels
(`perception.picking_eval.evaluate_clouds`), then each head as the rule separates it through the corrected
rule WITHOUT the model, with the cloud's camera centre, matched to a visible harvestable head; the targets are
the true picking point's offset from the rule's point and the true axis, in the head frame. Ridge
regression (`RIDGE`, on standardised features, closed form: deterministic), then the log residual error
of the corrected points regressed on the same features. The ridge strength and the feature set were
chosen on development sets (seeds 41000, 42000, 30000, 43000, 43500, 8000), never on a test set.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.pick_model import AXIS_SCALE, ERROR_FLOOR_MM, N_FEATURES, PickModel, head_features
from perception.picking import PickingConfig, head_point_sets, pick_head
from perception.picking_eval import evaluate_clouds, list_split, match_points
from perception.validate import read_npz

__all__ = ["RIDGE", "collect", "fit_pick_model", "rates"]

MATCH_GATE_M = 0.02
"""A pick is matched to a true head within this distance (the evaluation's gate)."""
RIDGE = 10.0
"""Ridge strength on the standardised features (1, 10 and 100 tried on the development sets: 10 best)."""


def collect(
    data: str | Path, split: str = "train", limit: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Features (N, N_FEATURES) and targets (N, 5): offset mm (3), true axis x, y times AXIS_SCALE (2).

    Noisy single-view clouds of `data/split` (one camera pose; clean clouds keep the rule alone), the heads
    as the rule separates them (`perception.picking.head_point_sets`), each usable pick matched (Hungarian,
    20 mm gate) to a visible harvestable head.
    """
    cfg = PickingConfig(variant="corrected", pick_model=None)
    files = list_split(data, split)[:limit]
    xs, ys = [], []
    for path, rec in zip(files, evaluate_clouds(files, cfg)):
        d = read_npz(path)
        poses = np.asarray(d["camera_poses"], dtype=np.float64).reshape(-1, 4, 4)
        if len(poses) != 1:
            continue
        cam = poses[0, :3, 3]
        heads, clean = head_point_sets(rec.points, rec.labels, cfg)
        if clean:
            continue
        picks = [(fil, ball, pick_head(fil, ball, cfg, cam, clean=False)) for fil, ball in heads]
        picks = [p for p in picks if p[2].ok]
        rows = np.flatnonzero(rec.visible & rec.harvestable)
        if not picks or not len(rows):
            continue
        axes = np.asarray(d["axes"], dtype=np.float64).reshape(-1, 3)
        gt_match, _ = match_points(np.array([p[2].point for p in picks]), rec.gt_points[rows], MATCH_GATE_M)
        for row, i in zip(rows, gt_match):
            if i < 0:
                continue
            fil, ball, res = picks[i]
            feats = head_features(fil, ball, res.point, res.axis, res.ball_center, cam)
            if feats is None:
                continue
            x, frame = feats
            offset = (rec.gt_points[row] - res.point) @ frame.T * 1000.0
            axis = frame @ (axes[row] / np.linalg.norm(axes[row]))
            xs.append(x)
            ys.append(np.concatenate([offset, axis[:2] * AXIS_SCALE]))
    return np.asarray(xs, np.float64).reshape(-1, N_FEATURES), np.asarray(ys, np.float64).reshape(-1, 5)


def fit_pick_model(x: np.ndarray, y: np.ndarray, ridge: float = RIDGE) -> PickModel:
    """Ridge fit of the (N, 5) targets, then of the log residual error of the corrected points."""
    if len(x) < 2 * N_FEATURES:
        raise ValueError(f"fitting needs at least {2 * N_FEATURES} heads, got {len(x)}")
    mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-6
    a = np.c_[(x - mean) / scale, np.ones(len(x))]
    reg = ridge * np.eye(a.shape[1])
    reg[-1, -1] = 0.0  # no penalty on the bias
    w = np.linalg.solve(a.T @ a + reg, a.T @ y)
    resid = np.linalg.norm(y[:, :3] - a @ w[:, :3], axis=1)
    w_err = np.linalg.solve(a.T @ a + reg, a.T @ np.log(resid + ERROR_FLOOR_MM))
    full = np.c_[w, w_err]
    return PickModel(
        mean=tuple(mean.tolist()),
        scale=tuple(scale.tolist()),
        weights=tuple(tuple(r) for r in full[:-1].tolist()),
        bias=tuple(full[-1].tolist()),
    )


def rates(model: PickModel | None, x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Fractions of heads within 3 and 5 mm before (model None) or after the model's offset."""
    off = y[:, :3] if model is None else y[:, :3] - model.predict(x)[:, :3]
    err = np.linalg.norm(off, axis=1)
    return {f"within_{t}mm": round(float((err <= t).mean()), 4) for t in (3, 5)}
