"""The picking rule without a camera centre (`perception.view_free`) on development sets; prints JSON.

Per dataset (true labels, the env's perception call through `perception.picking_eval.evaluate_clouds`): the
heads within 5 mm with the clouds' true cameras, with no camera and the view estimated from the heads'
fruit-ball caps (`PickingConfig.view_free`, the default), and with no camera and no view correction
(`view_free=False`, the rule before). With `--perturb`, the first dataset is also read subsampled to 30 %,
voxelised at 4 mm (Open3D), quantised to 4 mm depth steps along the rays, and cropped to its upper half and
to 70 % of its width, each with and without its camera. Development seeds only, never a test set (the sets:
`bench/pick_model_dev.py`'s docstring; dense and surface: `safflower dataset --split test --noise off
--plants 12 --seed 43100 --capture dense`, `... --seed 43150 --capture surface`):

    .venv/bin/python bench/view_free_dev.py data/dev_real data/dev_cultivars data/dev_shifted \\
        data/dev_overcast data/dev_fused data/dev_dense data/dev_surface --perturb > view_free_dev.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split, summarise  # noqa: E402

RULE = PickingConfig(variant="corrected")
PERTURBATIONS = ("subsample_30pct", "voxel_4mm", "depth_steps_4mm", "crop_upper_half", "crop_70pct_width")


def _score(files: list[Path], cfg: PickingConfig, camera: bool) -> dict[str, object]:
    records = evaluate_clouds(files, cfg, use_view_point=camera)
    s = summarise(records)
    views = [p.view for r in records for p in r.usable]
    return {
        "heads_within_5mm": round(100.0 * s["success_rate"], 2),
        "heads": s["n_gt"],
        "picks_with_estimated_view": views.count("estimated"),
        "usable_picks": len(views),
    }


def _perturb(data: dict[str, np.ndarray], kind: str, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A copy of one dataset cloud as another capture would give it (rows dropped or depths moved)."""
    pts = np.asarray(data["points"])
    keep = np.ones(len(pts), bool)
    if kind == "subsample_30pct":
        keep = rng.random(len(pts)) < 0.3
    elif kind == "crop_upper_half":
        keep = pts[:, 2] > np.median(pts[:, 2])
    elif kind == "crop_70pct_width":
        keep = pts[:, 0] > np.percentile(pts[:, 0], 30)
    elif kind == "voxel_4mm":
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[:, :3].astype(np.float64)))
        _, _, traced = cloud.voxel_down_sample_and_trace(0.004, cloud.get_min_bound(), cloud.get_max_bound())
        keep = np.zeros(len(pts), bool)
        keep[[int(np.asarray(t)[0]) for t in traced]] = True
    elif kind == "depth_steps_4mm":
        cam = np.asarray(data["camera_poses"]).reshape(-1, 4, 4)[0, :3, 3]
        rel = pts[:, :3] - cam
        r = np.linalg.norm(rel, axis=1)
        pts = pts.copy()
        pts[:, :3] = cam + rel * (np.round(r / 0.004) * 0.004 / r)[:, None]
    out = dict(data)
    out["points"] = pts[keep]
    for key in ("labels", "instance"):
        out[key] = np.asarray(data[key])[keep]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", help="dataset folders (their test split)")
    parser.add_argument("--perturb", action="store_true", help="also the first set read as other captures")
    args = parser.parse_args()
    report: dict[str, object] = {"rule": "corrected, true labels", "sets": {}}
    for folder in args.data:
        files = list_split(folder, "test")
        report["sets"][folder] = {
            "camera": _score(files, RULE, True),
            "no_camera_estimated_view": _score(files, RULE, False),
            "no_camera_no_correction": _score(files, replace(RULE, view_free=False), False),
        }
    if args.perturb:
        files = list_split(args.data[0], "test")
        perturbed: dict[str, object] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for kind in PERTURBATIONS:
                folder = Path(tmp) / kind / "test"
                folder.mkdir(parents=True)
                for i, path in enumerate(files):
                    with np.load(path) as d:
                        data = {k: d[k] for k in d.files}
                    np.savez(folder / path.name, **_perturb(data, kind, np.random.default_rng([11, i])))
                copies = list_split(folder.parent, "test")
                perturbed[kind] = {
                    "camera": _score(copies, RULE, True),
                    "no_camera": _score(copies, RULE, False),
                }
        report["perturbed"] = {"set": args.data[0], **perturbed}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
