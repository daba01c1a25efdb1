"""`safflower calibrate WEIGHTS --data DIR`: record in a checkpoint how dense its training samples were
(`perception.calibrate.calibrate`)."""

from __future__ import annotations

import argparse

from perception.calibrate import calibrate
from perception.cli_common import print_report
from perception.data import SPACING_KEY
from safflower_cli.common import add_split_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``safflower calibrate``."""
    parser.add_argument("weights", help="checkpoint file (RUN/best.pt) or shipped model name")
    parser.add_argument("--data", required=True, help="the dataset folder the model was trained on")
    add_split_argument(parser, "train", "split to measure")
    parser.add_argument("--out", default=None, help="write here (default: the checkpoint, with --force)")
    parser.add_argument("--force", action="store_true", help="replace an existing output file")


def run(args: argparse.Namespace) -> int:
    """Run ``safflower calibrate``; reports the file written and the spacing (metres) as JSON."""
    dst, spacing = calibrate(args.weights, args.data, args.split, args.out, args.force)
    print_report({"wrote": str(dst), SPACING_KEY: spacing})
    return 0
