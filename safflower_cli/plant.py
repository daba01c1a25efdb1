"""`safflower plant`: generate one procedural safflower plant, export its files and a preview picture."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from perception.cli_common import print_report
from perception.validate import MAX_POINTS, check_out_dir
from safflower_env.labels import STAGES
from safflower_env.plant.config import PRESET_CHOICES, preset_config
from safflower_env.plant.generator import generate_plant
from safflower_env.plant.io import EXPORT_FILES, export_plant
from safflower_env.plant.preview import render_preview


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the `safflower plant` options to `parser`."""
    parser.add_argument(
        "--seed", type=int, default=0, help="generator seed (non-negative integer; default 0)"
    )
    parser.add_argument(
        "--stage", choices=STAGES, default=None, help="give every head this stage (default: mixed)"
    )
    parser.add_argument(
        "--preset", choices=PRESET_CHOICES, default="potted",
        help="plant variety, as `safflower dataset --preset` (default potted; randomised: a cultivar drawn "
        "from the seed; mixed: a training variety or cultivar drawn from the seed)",
    )  # fmt: skip
    parser.add_argument("--out", type=Path, required=True, help="output folder (created if needed)")
    parser.add_argument(
        "--points", type=int, default=20000, help=f"points in the labelled surface sample (1..{MAX_POINTS:,})"
    )
    parser.add_argument("--no-preview", action="store_true", help="skip preview.png")
    parser.add_argument("--force", action="store_true", help="replace the plant files of a non-empty --out")


def run(args: argparse.Namespace) -> int:
    """Generate, export and preview one plant; prints what it wrote. Returns the exit status."""
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if not 1 <= args.points <= MAX_POINTS:
        raise ValueError(f"--points must be in 1..{MAX_POINTS:,}, got {args.points:,}")
    check_out_dir(args.out, args.force, (*EXPORT_FILES, "preview.png"))
    config = preset_config(args.preset, args.seed)
    if args.stage is not None:
        config = dataclasses.replace(config, stage=args.stage)
    plant = generate_plant(config, args.seed)
    written = export_plant(plant, args.out, n_points=args.points)
    if not args.no_preview:
        written["preview"] = render_preview(plant, Path(args.out) / "preview.png")
    summary = {
        "seed": plant.seed,
        "preset": args.preset,
        "height_m": round(float(plant.height_m), 4),
        "heads": [{"id": h.id, "stage": h.stage, "harvestable": bool(h.harvestable)} for h in plant.heads],
        "faces": len(plant.faces),
        "colliders": len(plant.colliders),
        "wrote": {kind: str(path) for kind, path in written.items()},
    }
    print_report(summary)  # one JSON object on stdout, as every command
    return 0
