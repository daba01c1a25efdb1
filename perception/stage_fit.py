"""Fitting the decayed-tuft stage model (`perception.stage.StageModel`; `python -m safflower_cli.stage`,
`make stage-model`): feature rows of a dataset's perceived tufts, logistic weights on the training split, the
threshold on the validation split.

It sits above `perception.pipeline` (it perceives the clouds it learns from), which itself estimates stages
with `perception.stage`: the fitting lives apart so that neither module imports the other's importer.
"""

from __future__ import annotations

import glob
import os

import numpy as np

from perception.labels import STAGES
from perception.picking_types import PickingConfig
from perception.pipeline import perceive
from perception.stage import MATCH_M, MAX_FALSE_FLAG, STAGE_FEATURES, StageModel, tuft_features

__all__ = ["collect", "fit_stage_model", "rates"]


def collect(data: str, split: str, limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows (N, 4) and decayed flags (N,) of the matched usable picks of a dataset split.

    True labels, the pipeline's preprocessing and corrected rule with all camera centres; each usable pick
    with features is matched to the head whose true picking point is nearest (within `MATCH_M`).
    """
    xs, ys = [], []
    files = sorted(glob.glob(os.path.join(data, split, "*.npz")))[:limit]
    if not files:
        raise FileNotFoundError(f"no .npz clouds in {os.path.join(data, split)}")
    for path in files:
        d = np.load(path)
        views = np.asarray(d["camera_poses"], dtype=np.float64)[:, :3, 3]
        # The rule alone (the shipped stage.json was fitted so): the pick only matches a tuft to its head.
        seen = perceive(d["points"], labels=d["labels"], view_points=views, estimate_stage=False,
                        picking_config=PickingConfig(pick_model=None, variant="corrected"))  # fmt: skip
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
    import torch  # heavy: only when a model is fitted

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
