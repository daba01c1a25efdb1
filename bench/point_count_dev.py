"""How few network points PointSafNet's perception can take: per-point segmentation and end-to-end picking
on a dev set against the fewest points a density-matched sample may be thinned to (`min_density_factor`).

The env's clouds (one camera, ~2000 plant points after the outlier filter) are 2-3x denser at N = 1024 points
than the training samples were; `min_density_factor` < 1 thins such a sample to the training density (with as
many fewer centroids), which also cuts the network's cost. Run on a dev set only, never a test set:

    safflower dataset --out data/dev_val_realistic --plants 40 --seed 1000 --noise realistic --split val
    python bench/point_count_dev.py --data data/dev_val_realistic --split val \
        > docs/results/point_count_dev.json

Prints JSON: per factor, per-point mIoU / accuracy over the cleaned clouds (`evaluate_segmenter`, one vote, as
the env perceives), the corrected rule's end-to-end picking (`perception.picking_eval`), the median points fed
to the network and the median network time per cloud (one torch thread; ratios only within one run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.data import CloudDataset  # noqa: E402
from perception.evaluate import evaluate_segmenter  # noqa: E402
from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split, summarise  # noqa: E402
from perception.segment import Segmenter  # noqa: E402


def study(data: Path, split: str, factors: list[float], weights: str, seed: int) -> dict[str, object]:
    """Per `min_density_factor`: segmentation, picking and cost on `data`/`split`."""
    files = list_split(data, split)
    out: dict[str, object] = {"data": str(data), "split": split, "clouds": len(files), "weights": weights}
    for f in factors:
        seg = Segmenter.from_weights(weights, min_density_factor=f)
        ds = CloudDataset(data, split, num_points=seg.num_points)
        metrics, _ = evaluate_segmenter(seg, ds, seed=seed, per_point=True)
        fed, times = [], []
        for i in range(len(ds)):
            points, _ = ds.cloud(i)
            t = time.perf_counter()
            _, first = seg.predict_sampled(points, rng=np.random.default_rng([seed, i]))
            times.append(time.perf_counter() - t)
            fed.append(len(first))
        records = evaluate_clouds(files, PickingConfig(variant="corrected"), segmenter=seg, seed=seed)
        pick = summarise(records)
        out[f"min_density_factor_{f:g}"] = {
            "miou_per_point": round(float(metrics["miou"]), 4),
            "accuracy_per_point": round(float(metrics["accuracy"]), 4),
            "iou": {k: round(float(v), 4) for k, v in metrics["iou"].items()},
            "picking_success_rate": pick["success_rate"],
            "picking_median_error_mm": pick["median_error_mm"],
            "picking_false_picks": pick["false_picks"],
            "picking_n_gt": pick["n_gt"],
            "network_points_median": float(np.median(fed)),
            "predict_ms_median": round(float(np.median(times)) * 1e3, 2),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a dev dataset (never a test set)")
    parser.add_argument("--split", default="val")
    parser.add_argument("--weights", default="pointsafnet")
    parser.add_argument("--factors", type=float, nargs="+", default=[1.0, 0.75, 0.5, 0.35, 0.25])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(json.dumps(study(args.data, args.split, args.factors, args.weights, args.seed), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
