"""Seed ensembles and augmentations of the MLP pick model's point nets on development heads; prints JSON.

The fit's own measure (`perception.fit_pick_model`): the heads each set's clouds give (`collect_heads`: true
labels, the rule's heads matched to true ones), the MLP point nets' clipped offset applied to the rule's
point, the share of matched heads within 5 mm, per member (seed) and for the mean of the first 3 and of all
members (the ensemble of `MlpPickModel.point_nets`). Fast next to `bench/pick_model_dev.py` (no error net,
no re-run of the pipeline), so it compares training choices; the shipped choice is then measured with
`bench/pick_model_dev.py`. Development sets only (the `test` split of dev_*):

    .venv/bin/python bench/pick_ensemble_dev.py --train data/pick_train_cultivars800
        data/pick_train_cultivars_b data/pick_train_potted [data/pick_train_cultivars_c ...]
        --dev data/dev_cultivars data/dev_cultivars2 data/dev_real data/dev_shifted data/dev_overcast
        --seeds 0 1000 2000 3000 4000 [--scale-aug 0.9 1.1] [--cache runs/heads_cache.pkl]

`--scale-aug S ...` adds copies of every (mirrored) training head scaled by S (points and offsets).
`--cache` keeps the collected heads in a pickle (written by this script only; keyed by folder and split).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402

from perception.fit_pick_model import HeadSample, MlpConfig, _train_net, collect_heads, mlp_xy  # noqa: E402
from perception.pick_model import mlp_forward  # noqa: E402
from perception.picking import PickingConfig  # noqa: E402


def _heads(folder: str, split: str, cache: dict) -> list[HeadSample]:
    key = f"{os.path.abspath(folder)}:{split}"
    if key not in cache:
        cache[key] = collect_heads(folder, split)
    return cache[key]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--train", nargs="+", required=True, help="training sets (train split)")
    parser.add_argument("--dev", nargs="+", required=True, help="development sets (test split)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="one point net per seed")
    parser.add_argument("--scale-aug", nargs="*", type=float, default=[], help="scaled copies of the heads")
    parser.add_argument("--cache", default=None, help="pickle of collected heads (read and updated)")
    args = parser.parse_args(argv)
    cache: dict = {}
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as f:
            cache = pickle.load(f)
    heads = [h for d in args.train for h in _heads(d, "train", cache)]
    heads = [m for h in heads for m in (h, h.mirrored())]
    base = list(heads)
    for s in args.scale_aug:
        scaled = np.array([s, s, s, 1.0, 1.0])
        heads += [
            HeadSample(h.filament * s, h.fruit_ball * s, h.centre * s, h.c, h.target * scaled) for h in base
        ]
    dev = {d: mlp_xy(_heads(d, "test", cache)) for d in args.dev}
    if args.cache:
        with open(args.cache, "wb") as f:
            pickle.dump(cache, f)
    x, y = mlp_xy(heads)
    cfg = MlpConfig()
    mean, std = x.mean(axis=0), x.std(axis=0)
    scale = np.where(std > 1e-6, std, 1.0)
    y_mean, y_scale = y.mean(axis=0), y.std(axis=0) + 1e-6
    huber = cfg.huber_mm / float(y_scale[:3].mean())
    t0 = time.perf_counter()
    nets = [_train_net((x - mean) / scale, (y - y_mean) / y_scale, cfg, huber, s) for s in args.seeds]
    clip_mm = PickingConfig().pick_model_max_shift_m * 1000.0

    def within(off: np.ndarray, yd: np.ndarray) -> float:
        n = np.linalg.norm(off[:, :3], axis=1, keepdims=True)
        off = off[:, :3] * np.minimum(1.0, clip_mm / np.maximum(n, 1e-9))
        return round(float((np.linalg.norm(yd[:, :3] - off, axis=1) <= 5.0).mean() * 100.0), 2)

    out: dict[str, object] = {
        "command": "python bench/pick_ensemble_dev.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "train_heads_mirrored": len(x),
        "fit_seconds": round(time.perf_counter() - t0, 1),
    }
    for d, (xd, yd) in dev.items():
        outs = np.stack([mlp_forward(n, (xd - mean) / scale) * y_scale + y_mean for n in nets])
        row = {"heads": len(xd), "rule": within(np.zeros_like(yd), yd)}
        row.update({f"seed_{s}": within(o, yd) for s, o in zip(args.seeds, outs)})
        for k in sorted({3, len(nets)}):
            if 1 < k <= len(nets):
                row[f"mean_of_{k}"] = within(outs[:k].mean(axis=0), yd)
        out[d] = row
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
