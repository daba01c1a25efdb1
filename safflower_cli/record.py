"""`safflower record`: record scripted episodes as a Minari dataset (`agents.record.record`), then load it
back and report its size."""

from __future__ import annotations

import argparse

from agents.record import DATASET_IDS, load, record
from perception.cli_common import print_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower record`."""
    parser.add_argument(
        "--task", choices=sorted(DATASET_IDS), default="reach", help="reach (default) or harvest"
    )
    parser.add_argument("--episodes", type=int, default=10, help="episodes to record (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i (default 0)")
    parser.add_argument(
        "--target-source", choices=("oracle", "perception"), default="oracle", help="targets (default oracle)"
    )
    parser.add_argument("--out", default="datasets", help="dataset root (MINARI_DATASETS_PATH layout)")
    parser.add_argument("--force", action="store_true", help="replace an existing dataset")


def run(args: argparse.Namespace) -> int:
    """`safflower record`: write the dataset, then load it back and report its size."""
    folder = record(
        args.out,
        args.task,
        args.episodes,
        args.seed,
        args.target_source,
        args.force,
        progress=not args.no_progress,
    )
    ds = load(args.out, args.task)
    print_report({"dataset": str(folder), "episodes": ds.total_episodes, "steps": ds.total_steps})
    return 0
