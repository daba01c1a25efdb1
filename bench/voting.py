"""Test-time voting on the development split (JSON on stdout): PointSafNet's mIoU and accuracy with 1, 2, 4
and 8 votes (`perception.segment.Segmenter`, votes: samples of each cloud whose class probabilities are
summed), scored at every point (what `safflower segment` gives) and at the first vote's network points (the
README tables' points), and the network's wall time per cloud on one torch thread. Chooses
`perception.pipeline.DEFAULT_VOTES`; never run on a test set.

    .venv/bin/python bench/voting.py --data data/seg_train --split val > docs/results/voting_val.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.data import CloudDataset  # noqa: E402
from perception.evaluate import evaluate_segmenter  # noqa: E402
from perception.pipeline import DEFAULT_VOTES  # noqa: E402
from perception.segment import Segmenter, resolve_weights  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/seg_train")
    parser.add_argument("--split", default="val")
    parser.add_argument("--weights", default="pointsafnet")
    parser.add_argument("--votes", type=int, nargs="+", default=[1, 2, 4, 8])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for k in args.votes:
        seg = Segmenter.from_weights(args.weights, votes=k)
        ds = CloudDataset(args.data, args.split, num_points=seg.num_points, sampling=seg.sampling)
        row: dict[str, object] = {"votes": k}
        for scored, per_point in (("every_point", True), ("network_points", False)):
            t0 = time.perf_counter()
            m, _ = evaluate_segmenter(seg, ds, per_point=per_point)
            row[scored] = {"miou": m["miou"], "accuracy": m["accuracy"], "iou": m["iou"]}
            row[f"{scored}_s_per_cloud"] = round((time.perf_counter() - t0) / len(ds), 4)
        rows.append(row)
        print(f"votes {k}: mIoU every point {row['every_point']['miou']:.4f}, network points "
              f"{row['network_points']['miou']:.4f}", file=sys.stderr)  # fmt: skip
    out = {
        "data": args.data,
        "split": args.split,
        "weights": str(resolve_weights(args.weights)),
        "n_clouds": len(ds),
        "default_votes": DEFAULT_VOTES,
        "torch_threads": 1,
        "rows": rows,
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
