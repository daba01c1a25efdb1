"""How often `--up auto` (`perception.pipeline.choose_up`) finds a cloud's up axis (JSON on stdout).

Each of the first `--clouds` clouds of every set is written with its up axis along z, y and -x (an exact
axis permutation of the z-up file), and `choose_up` picks among the six axes; the margin is the true axis's
score minus the best other one's (mean top class probability of one network pass). It also scores the
in-domain clouds labelled as they are and written y-up but read as z-up (no `--up`): what a wrong up axis
costs (mIoU over all their points, one vote).

    .venv/bin/python bench/up_axis.py > docs/results/up_axis.json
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

from perception.frames import rotate_points, up_rotation  # noqa: E402
from perception.metrics import confusion_matrix, mean_iou  # noqa: E402
from perception.pipeline import choose_up  # noqa: E402
from perception.segment import Segmenter  # noqa: E402

SETS = ("heldout_realistic", "shifted_realistic", "shifted_overcast", "shifted_raycast", "shifted_primitives",
        "heldout_dense")  # fmt: skip
TRUE_UPS = ("z", "y", "-x")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", default="data")
    parser.add_argument("--clouds", type=int, default=20)
    parser.add_argument("--weights", default="pointsafnet")
    args = parser.parse_args(argv)
    seg = Segmenter.from_weights(args.weights, votes=1)
    out: dict[str, object] = {"weights": args.weights, "true_ups": list(TRUE_UPS), "sets": {}}
    for name in SETS:
        files = sorted(glob.glob(os.path.join(args.data_root, name, "test", "*.npz")))[: args.clouds]
        if not files:
            continue
        right, margins = 0, []
        for i, f in enumerate(files):
            z_up = np.load(f)["points"].astype(np.float32)
            for up in TRUE_UPS:
                cloud = rotate_points(z_up, up_rotation(up).T)  # the z-up cloud as a file whose up is `up`
                chosen, scores = choose_up(cloud, seg, seed=i)
                right += chosen == up
                margins.append(scores[up] - max(v for k, v in scores.items() if k != up))
        out["sets"][name] = {  # type: ignore[index]
            "clouds": len(files),
            "trials": len(margins),
            "right": int(right),
            "margin_p5": round(float(np.percentile(margins, 5)), 4),
            "margin_median": round(float(np.median(margins)), 4),
        }
    files = sorted(glob.glob(os.path.join(args.data_root, "heldout_realistic", "test", "*.npz")))[
        : args.clouds
    ]
    if files:
        miou = {}
        for up in ("z", "y"):
            cm = np.zeros((4, 4), np.int64)
            for i, f in enumerate(files):
                d = np.load(f)
                cloud = rotate_points(d["points"].astype(np.float32), up_rotation(up).T)
                cm += confusion_matrix(d["labels"], seg.predict(cloud, np.random.default_rng(i)), 4)
            miou[f"written_{up}_up_read_as_z_up"] = round(100 * mean_iou(cm), 2)
        out["heldout_realistic_miou"] = {"clouds": len(files), **miou}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
