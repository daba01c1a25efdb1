"""Which heads the network loses, by stage, and how bright their organs are; prints JSON. Diagnosis only, on
development sets (the truth is read here to score; nothing is tuned on it).

    .venv/bin/python bench/organ_light.py data/dev_shifted_big [--weights W] [--votes 4] [--brighten 80]
    .venv/bin/python bench/organ_light.py data/seg_train --split train --colours-only

Per set (`--split`, default test):
- `colours`: per head stage, the median max(r, g, b) and HSV saturation of the true filament and fruit-ball
  points within 35 mm of a true picking point (at most `--clouds` clouds, evenly spread), and the median over
  clouds of their filament points' median max(r, g, b) (`filament_value_per_cloud`);
- unless `--colours-only`, per stage of the visible harvestable heads: how many, within 5 mm with true labels
  and end to end (`perception.picking_eval.evaluate_clouds`, the shipped pick model, `--votes` network votes,
  cloud i drawn with ``default_rng([0, i])`` as `bench/rule_dev.py`), lost (true labels within 5 mm, end to
  end not) and the shares of the true filament / ball points near those heads the network labels fruit ball
  / filament;
- with `--brighten N`: on the first N clouds (preprocessed as `perceive` does, one vote), the filament and
  ball recall of the network on the cloud as it is, with only its true filament points three times brighter,
  and with the whole cloud three times brighter (colours clipped to 1): a diagnosis with the truth, not a
  method.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from perception.labels import FILAMENT, FRUIT_BALL  # noqa: E402
from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split  # noqa: E402
from perception.preprocess import preprocess  # noqa: E402
from perception.segment import Segmenter  # noqa: E402

NEAR_M = 0.035
"""Points within this of a true picking point count as that head's (metres)."""


def _head_owner(points: np.ndarray, labels: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(M,) the true head (row of `truth`) each filament / fruit-ball point belongs to (nearest picking point
    within `NEAR_M`), -1 for the other points."""
    owner = np.full(len(points), -1, dtype=np.int64)
    head = (labels == FILAMENT) | (labels == FRUIT_BALL)
    if head.any() and len(truth):
        dist, idx = cKDTree(truth).query(points[head, :3])
        owner[head] = np.where(dist < NEAR_M, idx, -1)
    return owner


def _saturation(rgb: np.ndarray) -> np.ndarray:
    hi, lo = rgb.max(axis=1), rgb.min(axis=1)
    return np.where(hi > 0, (hi - lo) / np.maximum(hi, 1e-9), 0.0)


def colours(files: list[Path], n_clouds: int) -> dict:
    """The `colours` block (module docstring)."""
    picks = np.unique(np.linspace(0, len(files) - 1, min(n_clouds, len(files))).round().astype(int))
    parts: dict[tuple[int, int], list[np.ndarray]] = {}
    per_cloud = []
    for i in picks:
        d = np.load(files[i])
        pts, lab = d["points"], d["labels"]
        truth = np.asarray(d["picking_points"], dtype=np.float64).reshape(-1, 3)
        owner = _head_owner(pts, lab, truth)
        if (lab == FILAMENT).any():
            per_cloud.append(float(np.median(pts[lab == FILAMENT, 3:6].max(axis=1))))
        for organ in (FILAMENT, FRUIT_BALL):
            sel = (owner >= 0) & (lab == organ)
            for stage in np.unique(d["stages"][owner[sel]]) if sel.any() else ():
                m = sel.copy()
                m[sel] = d["stages"][owner[sel]] == stage
                parts.setdefault((int(stage), organ), []).append(pts[m, 3:6])
    out: dict = {}
    for (stage, organ), rgbs in sorted(parts.items()):
        rgb = np.concatenate(rgbs)
        name = "filament" if organ == FILAMENT else "fruit_ball"
        out.setdefault(f"stage_{stage}", {})[name] = {
            "points": int(len(rgb)),
            "median_value": round(float(np.median(rgb.max(axis=1))), 3),
            "median_saturation": round(float(np.median(_saturation(rgb))), 3),
        }
    out["filament_value_per_cloud"] = round(float(np.median(per_cloud)), 3) if per_cloud else None
    out["clouds"] = int(len(picks))
    return out


def losses(files: list[Path], seg: Segmenter) -> dict:
    """Per stage: heads, within 5 mm with true labels and end to end, lost, confusions near the heads."""
    cfg = PickingConfig(variant="corrected", pick_model="shipped")
    true_rec, e2e_rec = evaluate_clouds(files, cfg), evaluate_clouds(files, cfg, segmenter=seg)
    rows: dict[int, dict[str, float]] = {}
    for path, a, b in zip(files, true_rec, e2e_rec):
        if not np.array_equal(a.kept_index, b.kept_index):  # the same preprocessing draws: the same rows
            raise RuntimeError(f"{path}: the two runs kept different points")
        lab, pred, stages = a.labels, b.labels, a.stages  # on the rows the preprocessing kept
        owner = _head_owner(a.points, lab, a.gt_points)
        for k in np.flatnonzero(a.visible & a.harvestable):
            ok_true = a.match[k] >= 0 and np.linalg.norm(a.error[k]) <= 0.005
            ok_e2e = b.match[k] >= 0 and np.linalg.norm(b.error[k]) <= 0.005
            r = rows.setdefault(int(stages[k]), dict.fromkeys(
                ("heads", "true_labels_5mm", "end_to_end_5mm", "lost", "fil", "fil_as_ball", "ball",
                 "ball_as_fil"), 0))  # fmt: skip
            r["heads"] += 1
            r["true_labels_5mm"] += int(ok_true)
            r["end_to_end_5mm"] += int(ok_e2e)
            r["lost"] += int(ok_true and not ok_e2e)
            mine = owner == k
            r["fil"] += int((mine & (lab == FILAMENT)).sum())
            r["fil_as_ball"] += int((mine & (lab == FILAMENT) & (pred == FRUIT_BALL)).sum())
            r["ball"] += int((mine & (lab == FRUIT_BALL)).sum())
            r["ball_as_fil"] += int((mine & (lab == FRUIT_BALL) & (pred == FILAMENT)).sum())
    out = {}
    for stage, r in sorted(rows.items()):
        out[f"stage_{stage}"] = {k: r[k] for k in ("heads", "true_labels_5mm", "end_to_end_5mm", "lost")} | {
            "filament_labelled_fruit_ball": round(r["fil_as_ball"] / max(r["fil"], 1), 4),
            "fruit_ball_labelled_filament": round(r["ball_as_fil"] / max(r["ball"], 1), 4),
        }
    return out


def brighten(files: list[Path], seg: Segmenter, n: int) -> dict:
    """The `--brighten` block (module docstring)."""
    counts = {m: np.zeros((2, 2)) for m in ("as_is", "true_filament_x3", "whole_cloud_x3")}
    for i, path in enumerate(files[:n]):
        d = np.load(path)
        pre = preprocess(
            d["points"].astype(np.float32), rng=np.random.default_rng([0, i]), labels=d["labels"]
        )
        pts, lab = pre.points, pre.labels
        for mode, c in counts.items():
            q = pts.copy()
            if mode == "true_filament_x3":
                q[lab == FILAMENT, 3:6] = np.clip(q[lab == FILAMENT, 3:6] * 3.0, 0.0, 1.0)
            elif mode == "whole_cloud_x3":
                q[:, 3:6] = np.clip(q[:, 3:6] * 3.0, 0.0, 1.0)
            pred = seg.predict(q, np.random.default_rng([1, i]))
            for row, organ in enumerate((FILAMENT, FRUIT_BALL)):
                c[row] += ((pred[lab == organ] == organ).sum(), (lab == organ).sum())
    out: dict = {"clouds": min(n, len(files))}
    for m, c in counts.items():
        out[m] = {"filament_recall": round(c[0, 0] / max(c[0, 1], 1), 4)}
        out[m]["fruit_ball_recall"] = round(c[1, 0] / max(c[1, 1], 1), 4)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+")
    parser.add_argument("--split", default="test")
    parser.add_argument("--weights", default="assets/weights/pointsafnet.pt")
    parser.add_argument("--votes", type=int, default=4)
    parser.add_argument("--clouds", type=int, default=120, help="clouds for the colour medians")
    parser.add_argument("--colours-only", action="store_true")
    parser.add_argument("--brighten", type=int, default=0, metavar="N")
    args = parser.parse_args(argv)
    out: dict = {"weights": args.weights, "votes": args.votes, "split": args.split}
    for data in args.data:
        files = list_split(Path(data), args.split)
        row: dict = {"colours": colours(files, args.clouds)}
        if not args.colours_only:
            row["by_stage"] = losses(files, Segmenter.from_weights(args.weights, votes=args.votes))
        if args.brighten:
            row["brighten"] = brighten(files, Segmenter.from_weights(args.weights, votes=1), args.brighten)
        out[Path(data).name] = row
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
