"""What a scan's floor and pot cost end to end, and what `--remove-ground` wins back (JSON on stdout).

A user's reconstruction keeps what the plant stands on. Each of the first `--clouds` test clouds of every
`--data` set (default: the in-domain `data/heldout_realistic` and the shifted `data/shifted_realistic`;
z up) gets a soil-coloured floor disc 0.15 m below its lowest point (0.5 m radius, half as many points as
the plant) and a pot wall (a quarter as many) around its stem base; PointSafNet (one vote) + the corrected
rule then runs on the plain cloud, on the cloud with floor and pot, and on both with
`PreprocessConfig(remove_ground=True)`. Heads within 5 mm of a harvestable head's picking point (Hungarian
matching) and picks matching none are counted. `false_grounds`: on every test cloud of the plant-only sets
(no floor in them), how often `ground_plane_mask` finds a ground anyway and how many points it drops.

    .venv/bin/python bench/ground_scan.py > docs/results/ground_scan.json
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.picking_eval import match_points  # noqa: E402
from perception.pipeline import perceive  # noqa: E402
from perception.preprocess import PreprocessConfig, ground_plane_mask  # noqa: E402
from perception.segment import Segmenter  # noqa: E402

PLANT_ONLY_SETS = (
    "heldout_realistic", "heldout_off", "heldout_fused3_realistic", "heldout_dense", "heldout_surface",
    "shifted_realistic", "shifted_overcast", "shifted_raycast", "shifted_primitives",
)  # fmt: skip


def with_floor_and_pot(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """`points` (M, 6) plus a floor disc and a pot wall (M / 2 and M / 4 points, soil colours)."""
    z0 = float(points[:, 2].min())
    base = np.median(points[points[:, 2] < z0 + 0.03, :2], axis=0)
    n, m = len(points) // 2, len(points) // 4
    r, a = 0.5 * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    floor = np.column_stack([base + np.column_stack([r * np.cos(a), r * np.sin(a)]),
                             z0 - 0.15 + rng.normal(0, 0.002, n)])  # fmt: skip
    a2, h = rng.uniform(0, 2 * np.pi, m), rng.uniform(0, 0.15, m)
    pot = np.column_stack([base + 0.11 * np.column_stack([np.cos(a2), np.sin(a2)]), z0 - 0.15 + h])
    rgb = np.clip(rng.normal([0.35, 0.25, 0.18], 0.05, (n + m, 3)), 0, 1)
    return np.vstack([points, np.column_stack([np.vstack([floor, pot]), rgb])]).astype(np.float32)


RUNS = {"plain": (False, False), "floor_and_pot": (True, False), "plain_remove_ground": (False, True),
        "floor_and_pot_remove_ground": (True, True)}  # fmt: skip
"""Run name -> (floor and pot added, `remove_ground`)."""


def scan_runs(folder: str, seg: Segmenter, clouds: int) -> dict:
    """Heads within 5 mm and unmatched picks of the first `clouds` test clouds of `folder`, per run."""
    out: dict = {"clouds": 0, **{k: {"heads": 0, "within_5mm": 0, "unmatched_picks": 0} for k in RUNS}}
    rng = np.random.default_rng(0)
    files = sorted(glob.glob(os.path.join(folder, "test", "*.npz")))[:clouds]
    out["clouds"] = len(files)
    for i, f in enumerate(files):
        d = np.load(f)
        plain = d["points"].astype(np.float32)
        scan = with_floor_and_pot(plain, rng)
        gt = d["picking_points"][d["harvestable"]]
        for name, (ground, remove) in RUNS.items():
            seen = perceive(
                scan if ground else plain, seg, view_points=d["camera_poses"][0, :3, 3],
                preprocess_config=PreprocessConfig(sampling="random", remove_ground=remove),
                rng=np.random.default_rng(i),
            )  # fmt: skip
            pred = np.array([p.point for p in seen.picks if p.ok]).reshape(-1, 3)
            gm, pm = match_points(pred, gt, 0.005)
            out[name]["heads"] += len(gt)
            out[name]["within_5mm"] += int((gm >= 0).sum())
            out[name]["unmatched_picks"] += int((pm < 0).sum())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", nargs="+", default=["data/heldout_realistic", "data/shifted_realistic"])
    parser.add_argument("--clouds", type=int, default=20)
    parser.add_argument("--weights", default="pointsafnet")
    parser.add_argument(
        "--data-root", default="data", help="where the plant-only sets of `false_grounds` are"
    )
    args = parser.parse_args(argv)
    seg = Segmenter.from_weights(args.weights, votes=1)
    sets = {os.path.basename(os.path.normpath(f)): scan_runs(f, seg, args.clouds) for f in args.data}
    false = {}
    for name in PLANT_ONLY_SETS:
        paths = sorted(glob.glob(os.path.join(args.data_root, name, "test", "*.npz")))
        if paths:
            masks = [ground_plane_mask(np.load(p)["points"][:, :3]) for p in paths]
            false[name] = {"clouds": len(paths), "found": sum(ok for _, ok in masks),
                           "points_dropped": int(sum((~keep).sum() for keep, _ in masks))}  # fmt: skip
    print(json.dumps({"weights": args.weights, "votes": 1, "sets": sets, "false_grounds": false}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
