"""`safflower eval-seg`: evaluate segmentation weights on a dataset split (`perception.evaluate`: what is
scored, the JSON keys and the figures)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from perception.cli_common import note, print_report
from perception.data import CloudDataset, check_split, matching_spacing
from perception.evaluate import (
    evaluate_model,
    evaluate_segmenter,
    markdown_table,
    resolve_device,
    save_confusion_png,
)
from perception.labels import CLASS_NAMES
from perception.models import load_checkpoint, load_checkpoint_payload
from perception.segment import Segmenter, resolve_weights
from perception.validate import check_output
from safflower_cli.common import (
    WEIGHTS_HELP,
    add_dataset_up_argument,
    add_device_argument,
    add_segmenter_arguments,
    add_split_argument,
    check_votes,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``safflower eval-seg``."""
    parser.add_argument("--weights", nargs="+", required=True, help="one or several: " + WEIGHTS_HELP)
    parser.add_argument("--data", required=True, help="dataset folder with train/ val/ test/")
    add_split_argument(parser, "test", "split to evaluate")
    parser.add_argument(
        "--json", required=True, help="output JSON file (and beside it STEM_confusion.png per model)"
    )
    parser.add_argument(
        "--save-predictions",
        metavar="PDIR",
        help="one .npz per cloud into PDIR (outside the dataset): points (N, 6) in metres, labels, pred",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace existing outputs (--json, its PNGs, a non-empty PDIR)"
    )
    parser.add_argument("--markdown", action="store_true", help="print a Table-3-style markdown table")
    parser.add_argument("--num-points", type=int, default=None, help="points per cloud (default: as trained)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the per-cloud point sampling")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument(
        "--per-point",
        action="store_true",
        help="score every point of each cloud, labelled as `safflower segment` labels it (nearest sampled "
        "point); default: the network's sampled points",
    )
    add_dataset_up_argument(parser)
    add_segmenter_arguments(parser)
    add_device_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Evaluate each ``--weights`` file; write JSON (+ confusion PNGs); print a summary or markdown table."""
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    check_votes(args)
    if args.num_points is not None and args.num_points < 1:
        raise ValueError(f"--num-points must be >= 1, got {args.num_points}")
    device = resolve_device(args.device)
    split_dir = Path(args.data) / args.split
    weights = [resolve_weights(w) for w in args.weights]
    inputs = (split_dir, *weights)
    out = check_output(args.json, args.force, what="--json", inputs=inputs)
    if len(weights) == 1:
        tags = [""]
    else:  # the model names, read before any work: every output is checked first
        tags = [f"_{load_checkpoint_payload(w, 'cpu')['name']}_{k}" for k, w in enumerate(weights, 1)]
    pngs = [
        check_output(out.with_name(f"{out.stem}{t}_confusion.png"), args.force, what="its PNG", inputs=inputs)
        for t in tags
    ]
    if args.save_predictions is not None:  # never into the dataset it reads, with or without --force
        check_output(
            args.save_predictions, args.force, what="--save-predictions", folder=True, inputs=(args.data,)
        )
    check_split(split_dir)
    results = []
    for path in weights:
        keep = args.save_predictions is not None
        result, metrics, meta, classes, dataset, preds = _evaluate_weights(args, path, device, keep)
        results.append(result)
        save_confusion_png(
            np.array(metrics["confusion"]),
            pngs[len(results) - 1],
            title=f"{meta['name']} ({meta['profile']}) on {args.split}",
            class_names=classes,
        )
        if keep:
            pdir = Path(args.save_predictions) / (meta["name"] if len(weights) > 1 else "")
            pdir.mkdir(parents=True, exist_ok=True)
            for f, (x, y, p) in zip(dataset.files, preds):
                np.savez(pdir / f.name, points=x, labels=y, pred=p.astype(np.int64))
        if not args.markdown:
            ious = ", ".join(f"{c} {v:.3f}" for c, v in result["iou"].items() if v is not None)
            note("eval-seg", f"{meta['name']} ({meta['profile']}) {args.split}: n={result['n_clouds']} "
                 f"acc {result['accuracy']:.4f} mIoU {result['miou']:.4f} "
                 f"mIoU/cloud {result['miou_per_cloud']:.4f} [{ious}]")  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    keys = ("model", "weights", "accuracy", "miou", "miou_per_cloud", "n_clouds")
    report = {
        "json": str(out),
        "confusion_png": [str(p) for p in pngs],
        "split": args.split,
        "predictions": args.save_predictions,
        "results": [{k: r[k] for k in keys} for r in results],
    }
    if args.markdown:
        report["markdown"] = markdown_table(results)
        print(report["markdown"], file=sys.stderr)
    print_report(report)
    return 0


def _evaluate_weights(args: argparse.Namespace, path: Path, device: torch.device, keep: bool) -> tuple:
    """One checkpoint scored on the split: (its JSON result, the metrics, the checkpoint's meta, its class
    names, the dataset read, the kept predictions)."""
    model, meta = load_checkpoint(path, map_location=device)
    n = int(meta.get("num_points", 1024)) if args.num_points is None else args.num_points
    classes = tuple(meta.get("classes", CLASS_NAMES))
    dataset = CloudDataset(
        args.data, args.split, num_points=n, sampling=meta.get("sampling", "fps"), classes=classes,
        up=args.up,
    )  # fmt: skip
    spacing = None if args.no_density_matching else matching_spacing(model, meta, n)
    label = None if args.no_progress else f"eval-seg {meta['name']}"
    if args.per_point or args.votes > 1:
        seg = Segmenter(model, meta, n, device, density_matching=spacing is not None, votes=args.votes)
        metrics, preds = evaluate_segmenter(seg, dataset, args.seed, keep, classes, label, args.per_point)
    else:
        metrics, preds = evaluate_model(
            model, dataset, device, args.seed, args.batch_size, keep_predictions=keep,
            class_names=classes, progress=label, reference_spacing_m=spacing,
        )  # fmt: skip
    result = {
        "accuracy": metrics["accuracy"],
        "iou": metrics["iou"],
        "miou": metrics["miou"],
        "miou_per_cloud": metrics["miou_per_cloud"],
        "n_clouds": metrics["n_clouds"],
        "model": meta["name"],
        "channels": "xyz" if model.build_info["kwargs"]["in_channels"] == 3 else "xyzrgb",
        "profile": meta["profile"],
        "params": meta["params"],
        "weights": str(path),
        "split": args.split,
        "up": args.up,
        "num_points": n,
        "scored": "every point" if args.per_point else "network points",
        "votes": args.votes,
        "density_matching": spacing is not None,
        "density_matched_clouds": metrics["density_matched_clouds"],
        "reference_spacing_m": spacing,
        "seed": args.seed,
        "confusion": metrics["confusion"],
    }
    return result, metrics, meta, classes, dataset, preds
