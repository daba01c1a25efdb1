"""`python -m safflower_cli.merge_data`: one training dataset from several, by links (no cloud is copied).

The train clouds of every `--train` dataset and the val clouds of `--val` are linked (relative symbolic
links) into `--out`/train and `--out`/val, each named `<dataset folder>_<file>` so that no two collide; a
`meta.json` records the sources and their counts. `make data/seg_train_plus/meta.json` builds PointSafNet's
fine-tuning set this way (`make weights-pointsafnet`, its fourth stage).

The sources are only read: with `--force` only the links and the `meta.json` of an earlier merge are
replaced, and a real file found in `--out` is refused.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from perception.data import CLOUD_SUFFIXES
from perception.validate import check_complete, check_output


def _clouds(dataset: Path, split: str) -> list[Path]:
    """The labelled cloud files of `dataset`/`split`, sorted; a missing or empty split raises ValueError."""
    check_complete(dataset)
    folder = dataset / split
    found = folder.glob("*") if folder.is_dir() else ()
    files = sorted(f for f in found if f.suffix.lower() in CLOUD_SUFFIXES)
    if not files:
        raise ValueError(
            f"{folder} holds no labelled clouds ({', '.join(CLOUD_SUFFIXES)}); build that dataset first"
        )
    return files


def _only_links(folder: Path) -> None:
    """Refuse a split folder of `--out` that holds anything but links (an earlier merge's): ValueError."""
    real = [p for p in folder.iterdir() if not p.is_symlink()] if folder.is_dir() else []
    if real:
        raise ValueError(f"{folder} holds {len(real)} files that are not links (e.g. {real[0].name}); "
                         "--out must be a folder this command wrote, choose another one")  # fmt: skip


def merge(out: Path, train: list[Path], val: Path, force: bool) -> dict[str, object]:
    """Link the train splits of `train` and the val split of `val` into `out`; returns the meta written.

    Raises:
        ValueError: a source without clouds, `out` inside a source, or real files in `out`.
        OutputExistsError: `out` not empty and not `force`.
    """
    sources = {Path(p) for p in [*train, val]}
    plan = {"train": [(d, _clouds(d, "train")) for d in train], "val": [(val, _clouds(val, "val"))]}
    names = [d.resolve().name for d in train]
    if len(set(names)) != len(names):
        raise ValueError(f"--train names two datasets of one folder name ({names}): their links collide")
    check_output(out, force, what="--out", folder=True, inputs=tuple(sources))
    for split in plan:  # everything refused before anything changes
        _only_links(out / split)
    (out / "meta.json").unlink(missing_ok=True)
    meta: dict[str, object] = {"merged_from": {}, "splits": {}}
    for split, parts in plan.items():
        folder = out / split
        if folder.is_dir():
            for p in folder.iterdir():  # an earlier merge's links
                p.unlink()
        folder.mkdir(parents=True, exist_ok=True)
        listed = []
        for dataset, files in parts:
            prefix = dataset.resolve().name
            for f in files:
                os.symlink(os.path.relpath(f.resolve(), folder.resolve()), folder / f"{prefix}_{f.name}")
            listed.append({"dataset": str(dataset), "clouds": len(files)})
        meta["merged_from"][split] = listed  # type: ignore[index]
        meta["splits"][split] = {"clouds": sum(len(f) for _, f in parts)}  # type: ignore[index]
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Link the train splits of several datasets into one.")
    parser.add_argument("--train", nargs="+", required=True, help="datasets whose train/ clouds are linked")
    parser.add_argument(
        "--val", default=None, help="the dataset whose val/ clouds are linked (default: the first --train)"
    )
    parser.add_argument("--out", required=True, help="the merged dataset folder")
    parser.add_argument("--force", action="store_true", help="replace an earlier merge in --out")
    args = parser.parse_args(argv)
    train = [Path(p) for p in args.train]
    try:
        meta = merge(Path(args.out), train, Path(args.val) if args.val else train[0], args.force)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"out": args.out, **meta["splits"]}))  # type: ignore[dict-item]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
