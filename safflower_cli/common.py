"""The options that mean the same in every `safflower` subcommand that has them, and the turning of parsed
flags into library values (a `Segmenter`, a `PreprocessConfig`).

A subcommand prints exactly one JSON object on stdout (`perception.cli_common.print_report`); its messages,
warnings, tables and progress bars go to stderr.
"""

from __future__ import annotations

import argparse
import re
from typing import TYPE_CHECKING

from perception.cli_common import SPLITS
from perception.frames import UP_AXES
from perception.pick_model import load_pick_model
from perception.pipeline import DEFAULT_VOTES, UP_CHOICES
from perception.preprocess import PreprocessConfig

if TYPE_CHECKING:
    from perception.segment import Segmenter

NEGATIVE_CAMERA = re.compile(r"^-\d+$|^-\d*\.\d+$|^-?[\d.eE+-]+(,[-+]?[\d.eE+-]+){2}$")
"""What argparse takes for a value rather than an option: its negative numbers, and `X,Y,Z` triples that start
with a minus (`--camera -0.6,0,0.5`)."""


def accept_negative_camera(parser: argparse.ArgumentParser) -> None:
    """Let `--camera -0.6,0,0.5` parse (argparse would take the value for an option; `--camera=-0.6,...`
    works either way)."""
    parser._negative_number_matcher = NEGATIVE_CAMERA  # argparse's own hook for values that start with '-'


def add_segmenter_arguments(parser: argparse.ArgumentParser) -> None:
    """`--no-density-matching` and `--votes`, for every command that segments with a checkpoint
    (`perception.segment.Segmenter`)."""
    parser.add_argument(
        "--no-density-matching",
        action="store_true",
        help="always N network points (default: as many as bring a sparse cloud to the training samples' "
        "density, when the checkpoint records it; perception.data.density_matched_sample)",
    )
    parser.add_argument(
        "--votes",
        type=int,
        default=DEFAULT_VOTES,
        help=f"samples of each cloud the network labels, class probabilities summed (default "
        f"{DEFAULT_VOTES}; 1: one pass, as the env perceives)",
    )


def add_dataset_up_argument(parser: argparse.ArgumentParser) -> None:
    """`--up` for the commands that score a labelled dataset (`eval-seg`, `eval-picking`): one fixed axis,
    every cloud (and its picking points, head axes and camera poses) turned z-up as it is read."""
    parser.add_argument(
        "--up", choices=tuple(UP_AXES), default="z",
        help="the dataset's up axis (default z, as `safflower dataset` writes); each cloud is turned z-up "
        "before it is scored (labels unchanged; saved predictions and figures in that frame)",
    )  # fmt: skip


def add_user_cloud_arguments(parser: argparse.ArgumentParser) -> None:
    """`--up` and `--remove-ground`, for the commands that read a user's cloud (`segment`, `view`)."""
    parser.add_argument(
        "--up", choices=UP_CHOICES, default="z",
        help="the file's up axis (default z; many photogrammetry and phone scans are y-up); auto: the axis "
        "the network labels most confidently (6 extra network passes)",
    )  # fmt: skip
    parser.add_argument(
        "--remove-ground", action="store_true",
        help="drop the floor or table a scanned plant stands on (the largest near-horizontal plane under "
        "it, Open3D RANSAC) before perception",
    )  # fmt: skip


def check_votes(args: argparse.Namespace) -> None:
    """Refuse a `--votes` below 1 (one line naming the flag)."""
    if args.votes < 1:
        raise ValueError(f"--votes must be >= 1, got {args.votes}")


def segmenter_from_args(args: argparse.Namespace, colourless: bool = False) -> Segmenter:
    """The `Segmenter` of `--weights` (`auto`: the shipped model that fits a cloud with or without colours,
    `perception.segment.auto_weights`) with the options of `add_segmenter_arguments`."""
    check_votes(args)
    from perception.segment import Segmenter  # heavy: torch, only when a command segments (not --gt-labels)

    weights = args.weights
    if str(weights) == "auto":
        from perception.segment import auto_weights  # heavy: torch (as above)

        weights = auto_weights(weights, colourless)
    return Segmenter.from_weights(
        weights,
        density_matching=not args.no_density_matching,
        votes=args.votes,
    )


WEIGHTS_HELP = (
    "a checkpoint file (RUN/best.pt) or shipped weights by name (those in assets/weights: pointsafnet, "
    "pointsafnet_xyz, pointnet2, ...)"
)
"""The help of every command's `--weights` (`add_weights_argument`)."""


def add_weights_argument(parser: argparse.ArgumentParser, auto: bool = True) -> None:
    """`--weights` of the commands that segment one user cloud (`segment`, `view`): a checkpoint or shipped
    weights by name; with `auto` the default picks pointsafnet, or pointsafnet_xyz for a colourless cloud."""
    parser.add_argument(
        "--weights",
        default="auto" if auto else "pointsafnet",
        help=WEIGHTS_HELP + ("; default auto: pointsafnet, or pointsafnet_xyz for a cloud without colours"
                             if auto else "; default pointsafnet"),
    )  # fmt: skip


def add_pick_model_argument(parser: argparse.ArgumentParser) -> None:
    """`--pick-model MODEL|none` (`PickingConfig.pick_model`; `pick_model_from_args` reads it)."""
    parser.add_argument(
        "--pick-model",
        metavar="MODEL",
        nargs="?",
        const="shipped",
        default="shipped",
        help="the learned per-head correction on top of the corrected rule: shipped (default, as the env), "
        "none (the geometric rule alone), or the path of a model JSON (safflower_cli.fit_pick_model)",
    )


def pick_model_from_args(args: argparse.Namespace) -> str | None:
    """`PickingConfig.pick_model` of `--pick-model` (None for "none"), loaded once here so that a bad file
    fails before any work (a one-line error)."""
    if args.pick_model == "none":
        return None
    load_pick_model(args.pick_model)
    return args.pick_model


def add_max_points_argument(parser: argparse.ArgumentParser) -> None:
    """`--max-points` of the commands that perceive a user's cloud."""
    parser.add_argument(
        "--max-points", type=int, default=PreprocessConfig().max_points,
        help="perceive at most this many points, a random subset (default "
        f"{PreprocessConfig().max_points}; 0: all): every other point is labelled from its nearest perceived "
        "point",
    )  # fmt: skip


def user_preprocess_config(args: argparse.Namespace) -> PreprocessConfig:
    """`perceive`'s preprocessing for a user's cloud: its default, with `--remove-ground` and
    `--max-points` (0: no cap)."""
    cap = getattr(args, "max_points", PreprocessConfig().max_points)
    if cap is not None and cap < 0:
        raise ValueError(f"--max-points must be >= 0 (0: all points), got {cap}")
    return PreprocessConfig(sampling="random", remove_ground=bool(args.remove_ground), max_points=cap or None)


DEVICE_HELP = "torch device: auto (CUDA when present, else CPU), cpu, cuda or cuda:N (default auto)"


def add_split_argument(parser: argparse.ArgumentParser, default: str, what: str = "split to read") -> None:
    """`--split`, one of `SPLITS`, for every command that reads one split of a dataset."""
    parser.add_argument(
        "--split", default=default, choices=SPLITS, help=f"{what}: train, val or test (default {default})"
    )


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    """`--device` (`perception.evaluate.resolve_device`), for every command that runs torch models."""
    parser.add_argument("--device", default="auto", help=DEVICE_HELP)
