"""The corrected picking rule alone (no learned correction) on development sets; prints JSON.

Per set: heads within 3 / 5 mm, heads tilted 30-60 degrees within 5 mm, false picks, duplicate picks (two
usable picks nearest one true head), misses split by error band and lateral vs along-axis error, failed
head reasons. `--picks FILE.npz` saves every usable pick (for a bit-for-bit comparison of two trees with
`--compare OLD.npz`). Development sets only (built as in `bench/pick_model_dev.py`), never a test set:

    .venv/bin/python bench/rule_dev.py data/dev_overcast data/dev_shifted data/dev_cultivars ...
    .venv/bin/python bench/rule_dev.py data/dev_shifted --weights pointsafnet   # end to end

True labels unless `--weights` (PointSafNet end to end, as `safflower eval-picking --weights`); the rule
alone unless `--set 'pick_model="shipped"'`; one network vote per cloud (the env's) unless `--votes`.
`--centroid-scale F` runs the network's set abstractions on F times their centroids (the weights do not
depend on the count; `PointNet2Seg.forward`'s `centroid_scale`): what fewer centroids, a cheaper network,
cost in picks.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402

from bench.pick_model_dev import picking_row  # noqa: E402
from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split, summarise  # noqa: E402


def diagnose(records) -> dict[str, object]:
    """Duplicate picks, miss bands, lateral / along-axis split of the misses."""
    dup = bands5_10 = bands10 = unmatched = lateral = 0
    for r in records:
        usable = r.usable
        truth = r.gt_points
        if len(usable) and len(truth):
            near = [int(np.argmin(np.linalg.norm(truth - p.point, axis=1))) for p in usable]
            dup += len(near) - len(set(near))
        for k in np.flatnonzero(r.visible & r.harvestable):
            if r.match[k] < 0:
                unmatched += 1
                continue
            e = r.error[k]
            n = float(np.linalg.norm(e)) * 1000
            if n <= 5:
                continue
            if n <= 10:
                bands5_10 += 1
            else:
                bands10 += 1
            a = r.gt_axes[k] / max(float(np.linalg.norm(r.gt_axes[k])), 1e-12)
            along = abs(float(e @ a)) * 1000
            lateral += bool(np.sqrt(max(n * n - along * along, 0.0)) > along)
    return {"duplicates": dup, "miss_5_10mm": bands5_10, "miss_over_10mm": bands10,
            "unmatched": unmatched, "misses_mostly_lateral": lateral}  # fmt: skip


class _FewerCentroids:
    """A network called with `scale` times the centroid scale it is given (`--centroid-scale`)."""

    def __init__(self, model, scale: float) -> None:
        self.model, self.scale = model, scale

    def __call__(self, x, centroid_scale: float = 1.0):
        return self.model(x, centroid_scale=centroid_scale * self.scale)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", nargs="+", help="dataset folders (test split)")
    parser.add_argument("--picks", default=None, help="save every usable pick to this .npz")
    parser.add_argument("--compare", default=None, help="an earlier --picks file: count clouds that differ")
    parser.add_argument("--set", action="append", default=[], help="PickingConfig KEY=JSON override")
    parser.add_argument("--weights", default=None, help="segmenter weights (end to end); else true labels")
    parser.add_argument("--no-view-point", action="store_true", help="no camera centre (the view estimate)")
    parser.add_argument(
        "--votes", type=int, default=1, help="network samples voted per cloud (default 1, as the env)"
    )
    parser.add_argument(
        "--centroid-scale", type=float, default=1.0, help="times the set abstractions' centroids (default 1)"
    )
    args = parser.parse_args(argv)
    segmenter = None
    if args.weights is not None:
        from perception.segment import Segmenter

        segmenter = Segmenter.from_weights(args.weights, votes=args.votes)
        if args.centroid_scale != 1.0:
            segmenter.inference_model = _FewerCentroids(segmenter.inference_model, args.centroid_scale)
    over = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    cfg = replace(PickingConfig(variant="corrected"), **({"pick_model": None} | over))
    out: dict[str, object] = {"config": over, "labels": args.weights or "ground truth"}
    if args.weights is not None:
        out["votes"] = args.votes
        if args.centroid_scale != 1.0:
            out["centroid_scale"] = args.centroid_scale
    out["camera"] = "none" if args.no_view_point else "the true camera centre"
    saved: dict[str, np.ndarray] = {}
    for data in args.data:
        records = evaluate_clouds(
            list_split(data, "test"), cfg, segmenter=segmenter, use_view_point=not args.no_view_point
        )
        s = summarise(records)
        out[os.path.basename(data.rstrip("/"))] = {
            **picking_row(records, s),
            **diagnose(records),
            "failed": s["failed_head_reasons"],
        }
        for r in records:
            saved[f"{os.path.basename(data.rstrip('/'))}/{r.name}"] = np.array(
                [r_.point for r_ in r.usable], dtype=np.float64
            ).reshape(-1, 3)
    if args.picks:
        np.savez(args.picks, **saved)
    if args.compare:
        old = np.load(args.compare)
        diff = [k for k in saved if k in old and not np.array_equal(old[k], saved[k])]
        out["clouds_compared"] = sum(k in old for k in saved)
        out["clouds_differing"] = len(diff)
        out["differing"] = diff[:40]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
