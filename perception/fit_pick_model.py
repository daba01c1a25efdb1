"""Fit the learned per-head correction of the picking rule (`perception.pick_model`).

``python -m safflower_cli.fit_pick_model --data data/pick_train_cultivars800 data/pick_train_cultivars_b
data/pick_train_cultivars_c data/pick_train_cultivars_d data/pick_train_potted --out
assets/weights/pick_model.json`` (`make pick-model`, which also makes the five training sets: random
cultivars seeds 44000, 46000, 47000 and 49000, 800 plants each, potted plants seed 45000, 200 plants;
12,718 heads): for every single-view cloud of the `train` splits, the pipeline's outlier filter and
true labels (`perception.picking_eval.evaluate_clouds`), then each head as the rule separates it through
the corrected rule WITHOUT the model, with the cloud's camera centre, matched to a visible harvestable head
(`collect_heads`); the targets are the true picking point's offset from the rule's point and the true axis,
in the head frame.

- The MLP (`fit_mlp_pick_model`, the shipped model, ``--kind mlp``): each head also mirrored y -> -y in its
  frame (a symmetry), a seed ensemble of `MlpConfig.members` point nets (5; two tanh layers of
  `MlpConfig.hidden` units each), AdamW with a one-cycle schedule, Huber loss; then an error net on the
  log out-of-fold residuals (`MlpConfig.folds` single point nets each fitted without one fold, so the
  error it learns is the error on heads it has not seen). torch on the CPU, one thread, fixed seeds: the
  same file from the same data.
- The ridge model (``--kind ridge``, `fit_pick_model`): closed-form ridge regression (`RIDGE`) on
  standardised features, then the log residual error regressed on the same features.

Chosen on development sets only (seeds 41000, 42000, 30000, 43000, 43500), never on a test set. Matched
dev heads within 5 mm (the fit's own measure: the clipped offset applied to the rule's matched heads) on
cultivars 41000 / 42000: the rule 91.5 / 90.5 %; ridge 94.6 / 93.3 % (400 + 200 plants; 94.0 / 93.5 % on
the shipped data: the linear model does not gain from more heads); the MLP on 400 + 200 plants 93.6-94.6 /
93.5-95.0 % (hidden 64-128, 60-150 epochs, weight decay 1e-3-0.03, Huber 2-5 mm, with or without the
mirror: no better than ridge, it fits its training heads to 99.8 %: too few heads), on 800 + 200 plants
95.5 / 95.7 % (hidden 128) and 95.9 / 96.5 % (hidden 256, 40 epochs); on the shipped 1600 + 200 plants
hidden 256, 40 epochs 97.3 / 96.8 % (60 epochs 96.5 / 96.8 %, hidden 384 97.1 / 96.1 %, Huber 5 mm with
30 epochs and 3 folds 96.7 / 96.5 %). The training seed alone moves these by about half a point (seed 1
instead of 0: 96.7 / 96.5 %), so the choice among the 256-unit variants is within that noise; the shipped
seed 0 is the default, not a pick.

The seed ensemble (`bench/pick_ensemble_dev.py`, the same measure on the first five dev sets, seeds 0, 1000,
2000, 3000, 4000; its output `docs/results/pick_ensemble_dev.json`). Cultivars 41000 / 42000: on the three
earlier training sets the five single nets 96.07-97.10 / 96.96-97.40 %, their mean 97.10 / 97.61 %; on the
five shipped sets (two more random-cultivar seeds, 47000 and 49000: 3,200 + 200 plants) single nets
96.89-97.31 / 96.96-98.05 %, their mean 97.72 / 97.83 % (the shipped choice; potted 99.32 -> 100 %,
shifted-like 93.75 % either way, overcast-like 91.43 % either way, its single nets 85.71-94.29 %: 35 heads).
Scale augmentation (copies of every head scaled by 0.9 and 1.1, points and offsets) lost on the three sets:
single nets 96.07-96.89 / 95.88-96.96 %, their mean 97.52 / 97.40 % (shifted-like 93.75, overcast-like 91.43
%). The spread of the members added to the expected error (`MlpConfig.spread_weight` 2, kept at 0) moved no
point and put fewer misses in the least confident 10 % off-domain (`bench/pick_model_dev.py` with the
shipped file's ``spread_weight`` set to 2: shifted-like 0 of 4, overcast-like 1 of 4, against 3 of 4 and 3
of 4 at 0). The miss analysis that chose these (`bench/pick_misses_dev.py --model
runs/pick_model_mlp_s12.json`, `docs/results/pick_misses_dev.json`: 29 of the one net's 35 misses on the two
cultivar sets are lateral, 31 are rule misses it did not fix, 10 lie in heads the rule split or merged, 11
in the 52 heads with 50-100 points) found no single category to target with features; more heads and less
seed noise were the levers left; the ensemble's 28 misses (`docs/results/pick_misses_dev_ensemble.json`): 21
lateral, 2 axial, 5 unmatched, 9 in the 19 split or merged heads, 10 in the 52 heads with 50-100 points:
head separation and sparse heads are what is left. The error net is the one-net fit's (member 0 too, so
``members=1`` gives that fit).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.pick_model import (
    AXIS_SCALE,
    ERROR_FLOOR_MM,
    N_FEATURES,
    N_MLP_FEATURES,
    MlpPickModel,
    PickModel,
    head_local,
    mlp_features,
    mlp_forward,
    ridge_features,
)
from perception.picking import PickingConfig, head_point_sets, pick_head
from perception.picking_eval import evaluate_clouds, list_split, match_points
from perception.validate import read_npz

__all__ = [
    "RIDGE",
    "HeadSample",
    "MlpConfig",
    "collect",
    "collect_heads",
    "fit_mlp_pick_model",
    "fit_pick_model",
    "mlp_xy",
    "rates",
    "ridge_xy",
]

MATCH_GATE_M = 0.02
"""A pick is matched to a true head within this distance (the evaluation's gate)."""
RIDGE = 10.0
"""Ridge strength on the standardised features (1, 10 and 100 tried on the development sets: 10 best)."""


@dataclass(frozen=True)
class HeadSample:
    """One training head in its frame (`perception.pick_model.head_local`): filament, fruit ball (N, 3) mm
    and the rule's ball centre (3,) mm relative to the rule's point, c = d·ê, and the target (5,): the true
    point's offset (3, mm) and the true axis x, y times AXIS_SCALE (2), all in the head frame."""

    filament: np.ndarray
    fruit_ball: np.ndarray
    centre: np.ndarray
    c: float
    target: np.ndarray

    def mirrored(self) -> HeadSample:
        """The same head reflected y -> -y in its frame (a symmetry of the frame: x, the view, and z, the
        axis, stay)."""
        flip = np.array([1.0, -1.0, 1.0])
        return HeadSample(
            self.filament * flip,
            self.fruit_ball * flip,
            self.centre * flip,
            self.c,
            self.target * np.array([1.0, -1.0, 1.0, 1.0, -1.0]),
        )


def collect_heads(data: str | Path, split: str = "train", limit: int | None = None) -> list[HeadSample]:
    """The heads of `data/split` with their targets.

    Noisy single-view clouds (one camera pose; clean clouds keep the rule alone), through the pipeline's
    outlier filter and true labels (`perception.picking_eval.evaluate_clouds`), the heads as the rule
    separates them (`perception.picking.head_point_sets`) and picks them without the model, with the cloud's
    camera centre; each usable pick matched (Hungarian, 20 mm gate) to a visible harvestable head.
    """
    cfg = PickingConfig(variant="corrected", pick_model=None)
    files = list_split(data, split)[:limit]
    out: list[HeadSample] = []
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
            local = head_local(fil, ball, res.point, res.axis, res.ball_center, cam)
            if local is None:
                continue
            fil_l, ball_l, centre_l, c, frame = local
            offset = (rec.gt_points[row] - res.point) @ frame.T * 1000.0
            axis = frame @ (axes[row] / np.linalg.norm(axes[row]))
            out.append(
                HeadSample(fil_l, ball_l, centre_l, c, np.concatenate([offset, axis[:2] * AXIS_SCALE]))
            )
    return out


def ridge_xy(heads: list[HeadSample]) -> tuple[np.ndarray, np.ndarray]:
    """The ridge model's features (N, N_FEATURES) (`perception.pick_model.head_features`), targets (N, 5)."""
    xs = [ridge_features(h.filament, h.fruit_ball, h.centre, h.c) for h in heads]
    y = np.asarray([h.target for h in heads], np.float64).reshape(-1, 5)
    return np.asarray(xs, np.float64).reshape(-1, N_FEATURES), y


def mlp_xy(heads: list[HeadSample]) -> tuple[np.ndarray, np.ndarray]:
    """The MLP's features (N, N_MLP_FEATURES) (`perception.pick_model.mlp_features`) and targets (N, 5)."""
    x = [mlp_features(h.filament, h.fruit_ball, h.centre, h.c) for h in heads]
    y = np.asarray([h.target for h in heads], np.float64).reshape(-1, 5)
    return np.asarray(x, np.float64).reshape(-1, N_MLP_FEATURES), y


def collect(
    data: str | Path, split: str = "train", limit: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Ridge features (N, N_FEATURES) and targets (N, 5) of `collect_heads`."""
    return ridge_xy(collect_heads(data, split, limit))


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


def rates(model: PickModel | MlpPickModel | None, x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Fractions of heads within 3 and 5 mm before (model None) or after the model's offset."""
    off = y[:, :3] if model is None else y[:, :3] - model.predict(x)[:, :3]
    err = np.linalg.norm(off, axis=1)
    return {f"within_{t}mm": round(float((err <= t).mean()), 4) for t in (3, 5)}


@dataclass(frozen=True)
class MlpConfig:
    """Training of `MlpPickModel` (torch on the CPU, one thread, fixed seed: deterministic).

    Attributes:
        hidden: units of each of the two hidden tanh layers.
        epochs: passes over the (mirrored) training heads; batch: heads per Adam step; lr: Adam's step.
        weight_decay: AdamW's decoupled weight decay.
        huber_mm: the point and axis loss is Huber with this threshold (target units: mm, axis x 10).
        folds: the error net learns the point net's out-of-fold residuals of this many folds.
        mirror: add each head mirrored y -> -y (`HeadSample.mirrored`).
        seed: torch and shuffling seed.
        members: point nets of the seed ensemble (net k > 0 seeded ``seed + 1000 k``; their mean is the
            model's point and axis).
        spread_weight: the model's `MlpPickModel.spread_weight` (mm of expected error per mm of the nets'
            spread; used when members > 1).
    """

    hidden: int = 256
    epochs: int = 40
    batch: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-3
    huber_mm: float = 2.0
    folds: int = 2
    mirror: bool = True
    seed: int = 0
    members: int = 5
    spread_weight: float = 0.0


def _train_net(x: np.ndarray, y: np.ndarray, cfg: MlpConfig, huber: float | None, seed: int) -> list:
    """An MLP (two tanh hidden layers) fitted to standardised (N, F) -> (N, K): its layers as numpy pairs."""
    import torch  # heavy: only when a model is fitted

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], cfg.hidden),
        torch.nn.Tanh(),
        torch.nn.Linear(cfg.hidden, cfg.hidden),
        torch.nn.Tanh(),
        torch.nn.Linear(cfg.hidden, y.shape[1]),
    ).double()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * max(1, -(-len(x) // cfg.batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=steps)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    loss_fn = torch.nn.HuberLoss(delta=huber) if huber is not None else torch.nn.MSELoss()
    for _ in range(cfg.epochs):
        order = torch.randperm(len(x), generator=g)
        for k in range(0, len(x), cfg.batch):
            idx = order[k : k + cfg.batch]
            opt.zero_grad()
            loss = loss_fn(net(xt[idx]), yt[idx])
            loss.backward()
            opt.step()
            sched.step()
    lins = [m for m in net if isinstance(m, torch.nn.Linear)]
    return [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in lins]


def _as_layers(layers: list) -> tuple:
    return tuple((tuple(tuple(r) for r in w.tolist()), tuple(b.tolist())) for w, b in layers)


def fit_mlp_pick_model(heads: list[HeadSample], cfg: MlpConfig | None = None) -> MlpPickModel:
    """`MlpPickModel` of training heads: `cfg.members` point nets (seeds ``cfg.seed + 1000 k``) on the
    (mirrored) heads' offsets and axes (Huber loss in target units), then the error net on log(out-of-fold
    residual + ERROR_FLOOR_MM) of `cfg.folds` single point nets each fitted without one fold (MSE; the first
    member and the error net are those of a one-net fit with the same `cfg.seed`)."""
    cfg = MlpConfig() if cfg is None else cfg
    if len(heads) < 2 * N_MLP_FEATURES:
        raise ValueError(f"fitting needs at least {2 * N_MLP_FEATURES} heads, got {len(heads)}")
    if cfg.mirror:
        heads = [m for h in heads for m in (h, h.mirrored())]
    x, y = mlp_xy(heads)
    mean, std = x.mean(axis=0), x.std(axis=0)
    # features constant on the training heads (the rule's centre lies on its axis: x = y = 0) keep scale 1,
    # so that a rounding difference at inference is not blown up by 1 / std
    scale = np.where(std > 1e-6, std, 1.0)
    z = (x - mean) / scale
    y_mean, y_scale = y.mean(axis=0), y.std(axis=0) + 1e-6
    # train in target units over a standardised output: Huber threshold in mm stays meaningful
    ys = (y - y_mean) / y_scale
    huber = cfg.huber_mm / float(y_scale[:3].mean())
    if cfg.members < 1:
        raise ValueError(f"MlpConfig.members must be >= 1, got {cfg.members}")
    point = [_train_net(z, ys, cfg, huber, cfg.seed + 1000 * k) for k in range(cfg.members)]
    # out-of-fold residuals (a mirrored pair stays in one fold)
    pair = np.arange(len(x)) // (2 if cfg.mirror else 1)
    fold = np.random.default_rng(cfg.seed).permutation(int(pair.max()) + 1)[pair] % cfg.folds
    resid = np.zeros(len(x))
    for f in range(cfg.folds):
        tr, te = fold != f, fold == f
        net = _train_net(z[tr], ys[tr], cfg, huber, cfg.seed + 1 + f)
        pred = mlp_forward(net, z[te]) * y_scale + y_mean
        resid[te] = np.linalg.norm(y[te, :3] - pred[:, :3], axis=1)
    e = np.log(resid + ERROR_FLOOR_MM)
    e_mean, e_scale = float(e.mean()), float(e.std()) + 1e-6
    error = _train_net(z, ((e - e_mean) / e_scale)[:, None], cfg, None, cfg.seed + 100)
    return MlpPickModel(
        mean=tuple(mean.tolist()),
        scale=tuple(scale.tolist()),
        point_nets=tuple(_as_layers(net) for net in point),
        error_layers=_as_layers(error),
        out_mean=(*y_mean.tolist(), e_mean),
        out_scale=(*y_scale.tolist(), e_scale),
        spread_weight=float(cfg.spread_weight) if cfg.members > 1 else 0.0,
    )
