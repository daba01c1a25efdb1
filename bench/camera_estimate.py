"""How well `perception.frames.estimate_camera_centre` finds the camera of each cloud (JSON on stdout).

For every dataset folder given (its `test` split): the lattice score of the best centre found, whether it
passes `max_score` (an estimate is returned), and its distance to the first camera's true centre. Run it on
development sets to choose `max_score` (how it was chosen, seeds never used for a test set):

    safflower dataset --out /tmp/dev_mix --plants 160 --seed 42000 --noise realistic --split test \
        --preset mixed --lighting randomised --response randomised
    safflower dataset --out /tmp/dev_fused --plants 12 --seed 43000 --noise realistic --split test --cameras 3
    safflower dataset --out /tmp/dev_dense --plants 6 --seed 43100 --noise off --split test --capture dense
    python -c "from perception.data import write_synthetic_dataset as w; \
        w('/tmp/dev_prim', {'test': 12}, seed=43200, num_points=60000, view=True)"
    .venv/bin/python bench/camera_estimate.py /tmp/dev_mix /tmp/dev_fused /tmp/dev_dense /tmp/dev_prim

Dense views (the region and fine samples of `estimate_camera_centre`, against the uniform sample it used
before: `--region-points 0`), on the development sets of `bench/pick_model_dev.py`'s docstring:

    .venv/bin/python bench/camera_estimate.py data/dev_close2 data/dev_overcast data/dev_shifted \
        data/dev_fused data/dev_dense --clouds 20 --workers 1 > docs/results/camera_estimate_dev.json
    (the same with --region-points 0 > docs/results/camera_estimate_dev_uniform.json)
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception.frames import estimate_camera_centre  # noqa: E402

SEARCH: dict[str, int] = {}  # estimate_camera_centre's search settings (--directions, --starts, --max-evals)


def _one(path: str) -> tuple[float, float, float]:
    d = np.load(path)
    t0 = time.process_time()
    centre, score = estimate_camera_centre(d["points"][:, :3], max_score=1.0, **SEARCH)
    cpu = time.process_time() - t0
    return score, float(np.linalg.norm(centre - d["camera_poses"][0, :3, 3])), cpu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", help="dataset folders (their test split)")
    parser.add_argument("--clouds", type=int, default=40, help="first N clouds of each")
    parser.add_argument("--max-score", type=float, default=0.03, help="the estimator's acceptance threshold")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--directions", type=int, default=None, help="candidates per sphere (default: the estimator's)"
    )
    parser.add_argument(
        "--starts", type=int, default=None, help="Nelder-Mead starts (default: the estimator's)"
    )
    parser.add_argument(
        "--max-evals", type=int, default=None, help="scores per start (default: the estimator's)"
    )
    parser.add_argument(
        "--region-points",
        type=int,
        default=None,
        help="points of the region a dense cloud's sample is drawn from (default: the estimator's; 0: all)",
    )
    args = parser.parse_args(argv)
    for key in ("directions", "starts", "max_evals", "region_points"):
        if getattr(args, key) is not None:
            SEARCH[key] = getattr(args, key)
    out = {"max_score": args.max_score, "search": dict(SEARCH) or "defaults", "sets": {}}
    for folder in args.data:
        files = sorted(glob.glob(os.path.join(folder, "test", "*.npz")))[: args.clouds]
        with Pool(args.workers) as pool:
            res = pool.map(_one, files)
        scores, errors = np.array([r[0] for r in res]), np.array([r[1] for r in res])
        cpu = np.array([r[2] for r in res])
        ok = scores <= args.max_score
        out["sets"][os.path.basename(os.path.normpath(folder))] = {
            "clouds": len(files),
            "estimated": int(ok.sum()),
            "score_range": [round(float(scores.min()), 4), round(float(scores.max()), 4)],
            "median_error_m": round(float(np.median(errors[ok])), 4) if ok.any() else None,
            "max_error_m": round(float(errors[ok].max()), 4) if ok.any() else None,
            "cpu_s_per_cloud_median": round(float(np.median(cpu)), 3),
        }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
