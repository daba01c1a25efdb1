"""The learned per-head picking correction (`perception.pick_model`) on development sets; prints JSON.

Per dataset: the corrected rule with and without the model (`PickingConfig.pick_model`), through
`perception.picking_eval.evaluate_clouds` (the env's perception call), true labels or a segmenter: heads
within 3 / 5 mm, the same over heads tilted 30-60 degrees from vertical (the true axis), the median head-axis
error (degrees, matched heads), false picks, and the confidence calibration of `summarise`. Development
seeds only, never a test set; the sets (`D="safflower dataset --split test --noise"`, `R="--preset randomised
--appearance randomised --lighting randomised --response randomised"`):

    $D realistic --out data/dev_cultivars --plants 120 --seed 41000 $R
    $D realistic --out data/dev_cultivars2 --plants 120 --seed 42000 $R
    $D realistic --out data/dev_real --plants 80 --seed 30000
    $D off --out data/dev_off --plants 80 --seed 8000
    $D realistic --out data/dev_fused --plants 40 --seed 30500 --cameras 3
    $D realistic --out data/dev_shifted --plants 40 --seed 43000 --preset tall_spineless --appearance glaucous
      --lighting low_sun --response shifted --width 848 --height 480 --hfov 70 --distance 0.6 1.2
    $D realistic --out data/dev_shifted_big --plants 300 --seed 43300 (the options of dev_shifted; fresh in
      2026-12: dev_shifted has chosen several releases' changes, see docs/results/shifted_big_dev)
    $D realistic --out data/dev_overcast --plants 40 --seed 43500 --preset randomised --appearance glaucous
      --lighting overcast --response shifted --width 1280 --height 720 --distance 0.35 0.5
    $D realistic --out data/dev_close --plants 80 --seed 53000 $R --width 1280 --height 720 --distance 0.3 0.5
    $D realistic --out data/dev_close2 --plants 240 --seed 53100 $R --width 1280 --height 720
      --distance 0.3 0.5
    $D realistic --out data/dev_far --plants 80 --seed 53500 $R --width 848 --height 480 --hfov 70
      --distance 1.0 1.5

    .venv/bin/python bench/pick_model_dev.py data/dev_cultivars data/dev_real [--weights W]
        [--models ridge=runs/pick_model_ridge.json mlp_s12=runs/pick_model_mlp_s12.json ensemble=shipped]
        [--json docs/results/pick_model_dev.json]
    .venv/bin/python bench/pick_model_dev.py data/dev_real --timing [--models ...]

`--models NAME=MODEL ...` (MODEL "shipped" or a JSON of `python -m safflower_cli.fit_pick_model`; default
``rule_and_model=shipped``) adds one row per model next to the rule's; `--json` also writes the result. The
earlier ridge model of `docs/results/pick_model_dev.json`'s ``ridge`` rows: ``python -m
safflower_cli.fit_pick_model --kind ridge --data data/pick_train_cultivars data/pick_train_potted --out
runs/pick_model_ridge.json`` (the 400-plant set of seed 44000: ``safflower dataset --out
data/pick_train_cultivars --plants 400 --seed 44000`` with the Makefile's PICK_TRAIN_R; it refits the
file shipped before the MLP, git bb27d62, to 1e-13), ``mlp_s12`` the one-net MLP shipped before the
seed ensemble (``git show 8373ab7:assets/weights/pick_model.json > runs/pick_model_mlp_s12.json``), and
``ensemble`` the shipped one. With `--weights` the
segmenter's labels of a cloud are computed once for all rows.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402

from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import CloudRecord, evaluate_clouds, list_split, summarise  # noqa: E402


def _tilted(records: list[CloudRecord], lo: float = 30.0, hi: float = 60.0) -> dict[str, object]:
    """Heads within 5 mm among the visible harvestable heads tilted lo..hi degrees; median axis error."""
    n = hits = 0
    axis_err = []
    for r in records:
        usable = r.usable
        for k in np.flatnonzero(r.visible & r.harvestable):
            true = r.gt_axes[k] / max(float(np.linalg.norm(r.gt_axes[k])), 1e-12)
            if r.match[k] >= 0:
                cos = float(np.clip(np.asarray(usable[r.match[k]].axis) @ true, -1.0, 1.0))
                axis_err.append(float(np.degrees(np.arccos(cos))))
            tilt = float(np.degrees(np.arccos(np.clip(true[2], -1.0, 1.0))))
            if lo <= tilt <= hi:
                n += 1
                hits += bool(r.match[k] >= 0 and np.linalg.norm(r.error[k]) * 1000.0 <= 5.0)
    return {
        "tilted_30_60_heads": n,
        "tilted_30_60_within_5mm": round(hits / n, 4) if n else None,
        "median_axis_error_deg": round(float(np.median(axis_err)), 2) if axis_err else None,
    }


def picking_row(records: list[CloudRecord], s: dict) -> dict[str, object]:
    """The dev benches' common row of a set from its records and their `summarise` `s`: heads, within 3 / 5
    mm, the tilted heads (`_tilted`), false picks and predictions."""
    return {
        "heads": s["n_gt"],
        "within_3mm": s["success_rate_at"]["3mm"],
        "within_5mm": s["success_rate_at"]["5mm"],
        **_tilted(records),
        "false_picks": s["false_picks"],
        "n_pred": s["n_pred"],
    }


class _CachedSegmenter:
    """A segmenter whose labels of a cloud are computed once: the rows of one dataset run the same clouds
    with the same per-cloud generator (`evaluate_clouds`' seed), so the labels are the same in every row."""

    def __init__(self, segmenter: object) -> None:
        self.segmenter = segmenter
        self.cache: dict[tuple[tuple[int, ...], bytes], np.ndarray] = {}

    def __getattr__(self, name: str) -> object:  # classes, confidence, ...: the wrapped segmenter's
        return getattr(self.segmenter, name)

    def predict(self, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        key = (points.shape, np.asarray(points).tobytes())
        if key not in self.cache:
            self.cache[key] = self.segmenter.predict(points, rng=rng)  # type: ignore[attr-defined]
        return self.cache[key]


def timing(data: str, models: dict[str, str], repeats: int = 5, limit: int = 30) -> dict[str, object]:
    """`perceive` (true labels, the camera centre) per cloud with and without each model, interleaved: the
    median over the first `limit` clouds of each variant's fastest of `repeats` calls, ms (the fastest call
    is the least disturbed by other load on a shared machine); and each model's `predict` on one head's
    features, the fastest of `repeats` means over 200 calls, µs."""
    import time

    from perception.pipeline import perceive
    from perception.validate import read_npz

    named: dict[str, str | None] = {"rule": None, **models}
    cfgs = {n: replace(PickingConfig(variant="corrected"), pick_model=m) for n, m in named.items()}
    best: dict[str, list[float]] = {m: [] for m in cfgs}
    for path in list_split(data, "test")[:limit]:
        d = read_npz(path)
        views = np.asarray(d["camera_poses"], dtype=np.float64)[:, :3, 3]
        runs: dict[str, list[float]] = {m: [] for m in cfgs}
        for _ in range(repeats):
            for m, cfg in cfgs.items():
                t0 = time.perf_counter()
                perceive(d["points"], labels=d["labels"], view_points=views, picking_config=cfg)
                runs[m].append(time.perf_counter() - t0)
        for m in cfgs:
            best[m].append(min(runs[m]))
    out: dict[str, object] = {f"perceive_ms_{n}": round(float(np.median(best[n])) * 1e3, 2) for n in cfgs}
    # the model's own cost: `predict` on one head's feature row (its cost does not depend on the values)
    from perception.pick_model import load_pick_model

    rows = np.random.default_rng(0).normal(size=(200, 1))
    for name, path in models.items():
        model = load_pick_model(path)
        x = np.repeat(rows, len(model.mean), axis=1)
        fastest = min(_time_rows(model, x) for _ in range(repeats))
        out[f"predict_us_per_head_{name}"] = round(fastest * 1e6, 1)
    return {**out, "clouds": min(limit, len(best["rule"]))}


def _time_rows(model: object, x: np.ndarray) -> float:
    """Mean seconds of one `model.predict` call on one row of `x`."""
    import time

    t0 = time.perf_counter()
    for row in x:
        model.predict(row)  # type: ignore[attr-defined]
    return (time.perf_counter() - t0) / len(x)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", nargs="+", help="dataset folders (test split)")
    parser.add_argument(
        "--weights", default=None, help="segmentation weights (end to end); default: true labels"
    )
    parser.add_argument("--timing", action="store_true", help="time perceive() with and without the model")
    parser.add_argument(
        "--models",
        nargs="+",
        default=["rule_and_model=shipped"],
        help="NAME=MODEL rows (MODEL: shipped or a JSON)",
    )
    parser.add_argument("--json", default=None, help="also write the result here")
    parser.add_argument("--force", action="store_true", help="replace an existing --json")
    args = parser.parse_args(argv)
    models: dict[str, str] = {}
    for spec in args.models:
        name, _, model = spec.partition("=")
        if not name or not model or name == "rule" or name in models:
            print(
                f"error: --models needs distinct NAME=MODEL (NAME not 'rule'), got {spec!r}", file=sys.stderr
            )
            return 2
        models[name] = model
    if args.json is not None and os.path.exists(args.json) and not args.force:
        print(f"error: {args.json} exists (pass --force to replace it)", file=sys.stderr)
        return 2
    if args.timing:
        return _emit({d: timing(d, models) for d in args.data}, args.json)
    segmenter = None
    if args.weights is not None:
        from perception.segment import Segmenter

        segmenter = _CachedSegmenter(Segmenter.from_weights(args.weights))
    out: dict[str, object] = {
        "labels": args.weights or "ground truth",
        "models": models,
        "command": "python bench/pick_model_dev.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    for data in args.data:
        files = list_split(data, "test")
        if segmenter is not None:
            segmenter.cache.clear()
        row = {}
        for name, model in (("rule", None), *models.items()):
            cfg = replace(PickingConfig(variant="corrected"), pick_model=model)
            records = evaluate_clouds(files, cfg, segmenter=segmenter)
            s = summarise(records)
            row[name] = {**picking_row(records, s), "confidence_calibration": s["confidence_calibration"]}
        out[data] = row
    return _emit(out, args.json)


def _emit(out: dict[str, object], path: str | None) -> int:
    text = json.dumps(out, indent=1)
    print(text)
    if path is not None:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
