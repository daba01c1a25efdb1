"""`safflower eval-picking`: offline evaluation of picking points on a labelled dataset split
(`perception.picking_eval`: the perception path, the matching and the metrics' definitions)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from perception.cli_common import print_report
from perception.picking import VARIANTS, PickingConfig
from perception.picking_eval import (
    DEFINITIONS,
    draw_png,
    evaluate_clouds,
    list_split,
    save_predictions,
    summarise,
)
from perception.validate import check_output
from safflower_cli.common import (
    WEIGHTS_HELP,
    add_dataset_up_argument,
    add_pick_model_argument,
    add_segmenter_arguments,
    add_split_argument,
    pick_model_from_args,
    segmenter_from_args,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower eval-picking`."""
    parser.add_argument("--data", type=Path, required=True, help="dataset folder (with train/val/test)")
    add_split_argument(parser, "test", "split to evaluate")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--weights", help="segmentation weights, end to end: " + WEIGHTS_HELP)
    src.add_argument("--gt-labels", action="store_true", help="use the files' ground-truth labels")
    parser.add_argument("--json", type=Path, required=True, help="where to write the JSON summary")
    parser.add_argument(
        "--save-predictions", type=Path, metavar="PDIR",
        help="one .npz of predictions per cloud, in PDIR (outside the dataset)",
    )  # fmt: skip
    parser.add_argument("--tolerance-mm", type=float, default=5.0, help="success radius, mm (default 5)")
    parser.add_argument("--gate-mm", type=float, default=20.0, help="matching gate, mm (default 20)")
    parser.add_argument(
        "--variant",
        choices=VARIANTS,
        default="corrected",
        help="picking rule (default corrected, as the env)",
    )
    add_pick_model_argument(parser)
    parser.add_argument("--min-visible-points", type=int, default=20, help="visibility threshold per organ")
    parser.add_argument("--max-clouds", type=int, default=None, help="evaluate only the first N clouds")
    parser.add_argument("--png", type=Path, help="figure with a few clouds, labels, points and OBBs")
    parser.add_argument(
        "--force", action="store_true", help="replace existing outputs (--json, --png, a non-empty PDIR)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the preprocessing and the segmenter's point sampling"
    )
    views = parser.add_mutually_exclusive_group()
    views.add_argument(
        "--no-view-point",
        action="store_true",
        help="do not pass the clouds' camera centres to the rule (corrected variant only)",
    )
    views.add_argument(
        "--estimate-view-point",
        action="store_true",
        help="ignore the files' camera poses and estimate each single-view cloud's camera centre from its "
        "pixel lattice (perception.frames.estimate_camera_centre), as `safflower segment` does without one",
    )
    add_dataset_up_argument(parser)
    add_segmenter_arguments(parser)


def _segmenter(args: argparse.Namespace) -> object:
    try:
        return segmenter_from_args(args)  # imports torch (lazily: it is heavy)
    except ImportError as exc:
        raise ValueError(
            f"--weights needs perception.segment.Segmenter, which cannot be imported ({exc}); "
            "use --gt-labels to evaluate the picking rule alone"
        ) from None


def run(args: argparse.Namespace) -> int:
    """Run `safflower eval-picking`; prints a short table, writes the JSON (and optional outputs)."""
    if not args.tolerance_mm > 0:
        raise ValueError(f"--tolerance-mm must be > 0, got {args.tolerance_mm}")
    if not args.gate_mm >= args.tolerance_mm:
        raise ValueError(f"--gate-mm must be >= --tolerance-mm ({args.tolerance_mm}), got {args.gate_mm}")
    if args.min_visible_points < 1:
        raise ValueError(f"--min-visible-points must be >= 1, got {args.min_visible_points}")
    split_dir = args.data / args.split
    inputs = (split_dir,) if args.gt_labels else (split_dir, args.weights)
    check_output(args.json, args.force, what="--json", inputs=inputs)
    if args.png is not None:
        check_output(args.png, args.force, what="--png", inputs=inputs)
    if args.save_predictions is not None:  # never into the dataset it reads, with or without --force
        check_output(args.save_predictions, args.force, what="--save-predictions", folder=True,
                     inputs=(args.data,))  # fmt: skip
    files = list_split(args.data, args.split)
    if args.max_clouds is not None:
        if args.max_clouds < 1:
            raise ValueError(f"--max-clouds must be >= 1, got {args.max_clouds}")
        files = files[: args.max_clouds]
    segmenter = None if args.gt_labels else _segmenter(args)
    cfg = PickingConfig(variant=args.variant, pick_model=pick_model_from_args(args))
    records = evaluate_clouds(
        files,
        cfg,
        None,
        args.gate_mm,
        args.min_visible_points,
        use_view_point=not args.no_view_point,
        estimate_view_point=args.estimate_view_point,
        segmenter=segmenter,
        seed=args.seed,
        progress=not args.no_progress,
        up=args.up,
    )
    summary = summarise(records, args.tolerance_mm)
    summary = {
        "data": str(args.data),
        "split": args.split,
        "up": args.up,
        "labels": "ground truth" if args.gt_labels else f"segmenter {args.weights}",
        "votes": None if args.gt_labels else args.votes,
        "density_matching": None if args.gt_labels else not args.no_density_matching,
        "variant": args.variant,
        "pick_model": cfg.pick_model,
        "view_points": "estimated from each cloud"
        if args.estimate_view_point
        else ("none" if args.no_view_point else "the files' camera poses"),
        "tolerance_mm": args.tolerance_mm,
        "gate_mm": args.gate_mm,
        "min_visible_points": args.min_visible_points,
        **summary,
        "definitions": DEFINITIONS,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(summary, indent=2) + "\n")
    if args.save_predictions is not None:
        save_predictions(args.save_predictions, records)
    if args.png is not None:
        draw_png(args.png, records)
    _print_table(summary)
    keys = ("n_clouds", "n_gt", "n_pred", "false_picks", "success_rate", "success_rate_at", "median_error_mm")
    report = {"json": str(args.json), "png": args.png, "predictions": args.save_predictions}
    report.update(split=args.split, labels=summary["labels"], **{k: summary[k] for k in keys})
    print_report(report)
    return 0


def _fmt(x: float | None, pct: bool = False) -> str:
    if x is None:
        return "-"
    return f"{100 * x:.1f}%" if pct else f"{x:.2f}"


def _print_table(s: dict) -> None:
    """The summary as a short table on stderr (stdout holds the JSON report)."""
    print(
        f"eval-picking: {s['n_clouds']} clouds ({s['split']}), labels: {s['labels']}, "
        f"variant {s['variant']}, "
        f"{s['n_gt']} harvestable visible heads ({s['not_visible']} not visible), {s['n_pred']} picks, "
        f"{s['false_picks']} false, {s['picks_on_non_harvestable']} on non-harvestable heads",
        file=sys.stderr,
    )
    print(
        f"{'heads':<14}{'n':>5}{'@3mm':>8}{'@5mm':>8}{'@10mm':>8}{'|x|':>7}{'|y|':>7}{'|z|':>7}{'med':>7}{'p90':>7}",
        file=sys.stderr,
    )
    rows = [("harvestable", s)] + list(s["per_stage"].items())
    for name, st in rows:
        at, mae = st["success_rate_at"], st["mean_abs_error_mm"]
        print(
            f"{name:<14}{st['n_gt']:>5}{_fmt(at['3mm'], True):>8}{_fmt(at['5mm'], True):>8}"
            f"{_fmt(at['10mm'], True):>8}{_fmt(mae['x']):>7}{_fmt(mae['y']):>7}{_fmt(mae['z']):>7}"
            f"{_fmt(st['median_error_mm']):>7}{_fmt(st['p90_error_mm']):>7}",
            file=sys.stderr,
        )
    cal = s.get("confidence_calibration")
    if cal and cal["n_misses"]:
        print(
            f"confidence: {cal['misses_in_least_confident_10pct']} of {cal['n_misses']} misses in the least "
            f"confident {cal['least_confident_10pct_picks']} of {cal['n_picks']} picks",
            file=sys.stderr,
        )
