"""Where PointSafNet's usable picks land on a test set (JSON on stdout): duplicates of one head, distance to
the nearest true picking point, picks far from every true head point. Diagnosis only (nothing is tuned on
it); the truth is read here to score.

    .venv/bin/python bench/shifted_picks.py --data data/shifted_realistic --split test
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.labels import FILAMENT, FRUIT_BALL  # noqa: E402
from perception.pipeline import DEFAULT_VOTES, perceive  # noqa: E402
from perception.segment import Segmenter  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/shifted_realistic")
    parser.add_argument("--split", default="test")
    parser.add_argument("--weights", default="pointsafnet")
    parser.add_argument("--votes", type=int, default=DEFAULT_VOTES, help="as `safflower eval-picking` labels")
    args = parser.parse_args(argv)
    seg = Segmenter.from_weights(args.weights, votes=args.votes)
    dists, far, dup, total = [], 0, 0, 0
    for i, path in enumerate(sorted(glob.glob(os.path.join(args.data, args.split, "*.npz")))):
        d = np.load(path)
        seen = perceive(
            d["points"], seg, view_points=d["camera_poses"][:, :3, 3], rng=np.random.default_rng([0, i])
        )
        truth = np.asarray(d["picking_points"], dtype=np.float64).reshape(-1, 3)
        head_pts = d["points"][(d["labels"] == FILAMENT) | (d["labels"] == FRUIT_BALL), :3]
        if len(truth) == 0 or len(head_pts) == 0:
            continue
        tree = cKDTree(head_pts)
        nearest = [int(np.argmin(np.linalg.norm(truth - p.point, axis=1))) for p in seen.usable]
        dists += [float(np.min(np.linalg.norm(truth - p.point, axis=1))) for p in seen.usable]
        far += sum(tree.query(p.point)[0] > 0.02 for p in seen.usable)
        total += len(nearest)
        dup += len(nearest) - len(set(nearest))
    dd = np.asarray(dists)
    out = {
        "data": args.data, "split": args.split, "weights": args.weights, "votes": args.votes,
        "usable_picks": total,
        "sharing_a_nearest_head": dup, "more_than_2cm_from_every_true_head_point": int(far),
        "distance_to_nearest_picking_point": {
            "under_5mm": float((dd < 0.005).mean()), "5_to_20mm": float(((dd >= 0.005) & (dd < 0.02)).mean()),
            "over_20mm": float((dd >= 0.02).mean()),
        },
    }  # fmt: skip
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
