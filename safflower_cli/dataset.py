"""`safflower dataset`: labelled point clouds of procedural plants for segmentation training
(`safflower_env.dataset.generate_dataset`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from perception.cli_common import SPLITS, print_report
from perception.validate import check_output
from safflower_env.dataset import CAPTURES, SPLIT_CHOICES, DatasetConfig, finished_shards, generate_dataset
from safflower_env.labels import CLASS_NAMES
from safflower_env.plant.appearance import APPEARANCES
from safflower_env.plant.config import PRESET_CHOICES
from safflower_env.sensors.photometric import LIGHTINGS, RESPONSES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower dataset`."""
    d = DatasetConfig()
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--plants", type=int, default=d.plants, help=f"number of plants (default {d.plants})")
    parser.add_argument("--seed", type=int, default=d.seed, help="dataset seed (default 0)")
    parser.add_argument("--views", type=int, default=d.views, help="views (clouds) per plant (default 1)")
    parser.add_argument("--cameras", type=int, default=d.cameras, help="cameras fused per view (default 1)")
    parser.add_argument("--noise", choices=("realistic", "off"), default=d.noise, help="depth noise model")
    parser.add_argument("--split", choices=SPLIT_CHOICES, default=d.split, help="all = 8:1:1 train/val/test")
    parser.add_argument("--preset", choices=PRESET_CHOICES, default=d.preset,
                        help="plant variety (mixed: a training variety per plant)")  # fmt: skip
    parser.add_argument(
        "--appearance", choices=tuple(APPEARANCES), default=d.appearance, help="plant colours"
    )
    parser.add_argument("--lighting", choices=tuple(LIGHTINGS), default=d.lighting, help="lights per view")
    parser.add_argument(
        "--response", choices=tuple(RESPONSES), default=d.response, help="camera colour response"
    )
    parser.add_argument("--capture", choices=CAPTURES, default=d.capture, help="capture kind per view")
    parser.add_argument("--hfov", type=float, default=d.hfov_deg, help="camera horizontal FOV, degrees")
    parser.add_argument("--distance", type=float, nargs=2, default=d.distance_range_m, metavar=("MIN", "MAX"),
                        help="camera distance range, metres (default 0.5 1.0)")  # fmt: skip
    parser.add_argument("--width", type=int, default=d.width, help="sensor image width, px (default 640)")
    parser.add_argument("--height", type=int, default=d.height, help="sensor image height, px (default 480)")
    parser.add_argument("--txt", action="store_true", help="also write `x y z r g b label` text files")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1; same files)")
    parser.add_argument(
        "--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
        help="render on Ray: a local Ray with --workers CPUs, or ADDRESS (auto, HOST:PORT) of a cluster "
        "whose nodes share --out; same files, and an interrupted run resumes its finished shards",
    )  # fmt: skip
    parser.add_argument(
        "--force", action="store_true", help="replace the clouds of split folders holding files"
    )


def run(args: argparse.Namespace) -> int:
    """Run `safflower dataset`; reports each split's clouds and class points as one JSON object."""
    cfg = DatasetConfig(
        plants=args.plants,
        seed=args.seed,
        views=args.views,
        cameras=args.cameras,
        noise=args.noise,
        split=args.split,
        preset=args.preset,
        txt=args.txt,
        width=args.width,
        height=args.height,
        appearance=args.appearance,
        lighting=args.lighting,
        response=args.response,
        capture=args.capture,
        hfov_deg=args.hfov,
        distance_range_m=tuple(args.distance),
    )
    resuming = args.ray is not None and bool(finished_shards(args.out, cfg))
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {args.out} is a file, not a folder; choose a folder path")
    for split in SPLITS if cfg.split == "all" else (cfg.split,):  # the split folders generate_dataset clears
        folder = args.out / split
        if folder.is_dir() and any(folder.iterdir()) and not resuming:
            check_output(folder, args.force, what="split folder", folder=True)
    summary = generate_dataset(
        args.out, cfg, progress=not args.no_progress, workers=args.workers, ray_address=args.ray
    )
    splits = {
        split: {"clouds": len(paths), "folder": str(args.out / split),
                "class_points": dict(zip(CLASS_NAMES, summary.class_points[split]))}
        for split, paths in summary.files.items()
    }  # fmt: skip
    print_report({
        "out": str(args.out), "meta": str(args.out / "meta.json"), "splits": splits,
        "clouds": sum(len(v) for v in summary.files.values()), "seconds": round(summary.seconds, 3),
        "clouds_per_second": round(summary.clouds_per_second, 3),
    })  # fmt: skip
    return 0
