"""How the tuft-brightness stage check (`perception.pipeline.estimate_stages`) separates decayed heads on the
training data's validation split, for a grid of its two thresholds (JSON on stdout).

For every validation cloud (true labels, the pipeline's preprocessing and corrected picking rule, all camera
centres) each usable pick is matched to the head whose true picking point is nearest (within 3 cm); a pick
is flagged when its tuft's median max(r, g, b) is below the absolute threshold and below the relative
factor x the cloud's brightest tuft. Reported: the fraction of decayed and of harvestable heads flagged.
The shipped thresholds are the largest relative factor, then absolute value, whose harvestable false-flag
rate stays <= 2 % here (the rule fixed before looking: a wrongly flagged head is a harvestable head the
harvester skips). Run: `python bench/stage_thresholds.py --data data/seg_train --split val`.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from perception.labels import STAGES  # noqa: E402
from perception.pipeline import DECAYED_MAX_RELATIVE, DECAYED_MAX_VALUE, perceive, tuft_values  # noqa: E402

FACTORS = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8)
VALUES = (0.40, 0.45, 0.50)
MATCH_M = 0.03
MAX_FALSE_FLAG = 0.02


def collect(data: str, split: str) -> list[tuple[str, float, float]]:
    """(stage, tuft value, the cloud's brightest tuft value) of every matched usable pick."""
    rows = []
    for path in sorted(glob.glob(os.path.join(data, split, "*.npz"))):
        d = np.load(path)
        views = np.asarray(d["camera_poses"], dtype=np.float64)[:, :3, 3]
        seen = perceive(d["points"], labels=d["labels"], view_points=views)
        values = tuft_values(seen.points, seen.labels, seen.picks)
        if len(values) < 2:
            continue
        brightest = max(values.values())
        truth = np.asarray(d["picking_points"], dtype=np.float64)
        for i, pick in enumerate(seen.picks):
            if not pick.ok or i not in values or len(truth) == 0:
                continue
            dist = np.linalg.norm(truth - np.asarray(pick.point), axis=1)
            k = int(np.argmin(dist))
            if dist[k] <= MATCH_M:
                rows.append((STAGES[int(d["stages"][k])], values[i], brightest))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data/seg_train")
    parser.add_argument("--split", default="val")
    args = parser.parse_args()
    rows = collect(args.data, args.split)
    stage = np.array([r[0] for r in rows])
    v = np.array([r[1] for r in rows])
    b = np.array([r[2] for r in rows])
    dec = stage == "decayed"
    grid = []
    for value in VALUES:
        for factor in FACTORS:
            flag = (v < value) & (v < factor * b)
            grid.append({
                "value": value, "factor": factor,
                "decayed_flagged": float(flag[dec].mean()) if dec.any() else None,
                "harvestable_flagged": float(flag[~dec].mean()) if (~dec).any() else None,
            })  # fmt: skip
    ok = [
        g for g in grid if g["harvestable_flagged"] is not None and g["harvestable_flagged"] <= MAX_FALSE_FLAG
    ]
    best = max(ok, key=lambda g: (g["decayed_flagged"] or 0.0, g["factor"], g["value"])) if ok else None
    out = {
        "data": args.data, "split": args.split, "picks": len(rows), "decayed": int(dec.sum()),
        "shipped": {"value": DECAYED_MAX_VALUE, "factor": DECAYED_MAX_RELATIVE},
        "rule": f"most decayed flagged with harvestable_flagged <= {MAX_FALSE_FLAG}",
        "chosen": best, "grid": grid,
    }  # fmt: skip
    json.dump(out, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
