"""`safflower train`: train a segmentation network on a generated dataset (`perception.train.train`; the run
folder it writes). `--ddp N` relaunches the same command line in N processes under torchrun."""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import NoReturn

import torch
import torch.distributed as dist
from tqdm import tqdm

from perception.augment import AUGMENT_PRESETS
from perception.cli_common import print_report
from perception.data import CHANNELS, check_split
from perception.evaluate import resolve_device
from perception.labels import CLASS_NAMES, parse_classes
from perception.models import MODEL_NAMES, PROFILES, load_checkpoint_payload
from perception.train import RUN_FILES, TrainConfig, check_train_size, init_path, train
from perception.validate import check_out_dir
from safflower_cli.common import add_device_argument


def _layers(text: str) -> list[int]:
    return [int(t) for t in text.split(",") if t.strip()] if text else []


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``safflower train``."""
    parser.add_argument("--model", required=True, choices=MODEL_NAMES)
    parser.add_argument("--data", required=True, help="dataset folder with train/ and val/")
    parser.add_argument("--out", required=True, help="run folder (best.pt, last.pt, metrics.csv, curves.png)")
    # Settings default to None: on --resume the ones left out are the run's own (TrainConfig's defaults
    # otherwise); the defaults shown are TrainConfig's.
    d = TrainConfig(model="pointnet", data="", out="")
    parser.add_argument("--profile", default=None, choices=PROFILES, help=f"layer sizes ({d.profile})")
    parser.add_argument("--epochs", type=int, default=None, help=f"epochs in all (default {d.epochs})")
    parser.add_argument("--batch-size", type=int, default=None, help=f"clouds per step ({d.batch_size})")
    parser.add_argument(
        "--num-points", type=int, default=None, help=f"points per cloud (default {d.num_points})"
    )
    parser.add_argument("--lr", type=float, default=None, help=f"Adam learning rate (default {d.lr:g})")
    parser.add_argument("--weight-decay", type=float, default=None, help=f"default {d.weight_decay:g}")
    parser.add_argument("--seed", type=int, default=None, help=f"default {d.seed}")
    add_device_argument(parser)
    parser.add_argument(
        "--resume", action="store_true",
        help="continue from OUT/last.pt with the run's own settings (only --epochs, --max-minutes, --threads "
        "and --device may change; more --epochs decay the rate on from where the run stands)",
    )  # fmt: skip
    parser.add_argument(
        "--init",
        default=None,
        help="fine-tune: start from these weights (a checkpoint or a shipped name such as pointsafnet)",
    )
    parser.add_argument("--force", action="store_true", help="replace the run files of a non-empty --out")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop after this much wall time")
    parser.add_argument("--sampling", default=None, choices=("fps", "random"), help="N-point sampling (fps)")
    parser.add_argument("--class-weighting", default=None, choices=("none", "inv_sqrt"), help="default none")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    parser.add_argument(
        "--augment", default=None, choices=tuple(AUGMENT_PRESETS),
        help="augmentation: transfer (wide colour, thinning, crops, occluders) or basic (the original)",
    )  # fmt: skip
    parser.add_argument(
        "--channels", default=None, choices=tuple(CHANNELS), help="network input: xyzrgb (default) or xyz"
    )
    parser.add_argument(
        "--classes", default=None, metavar="NAMES",
        help=f"class map of the data's labels, ids 0..K-1 in order (default: {','.join(CLASS_NAMES)}); with "
        "--init the classifier rows of the classes the weights know are kept (matched by name)",
    )  # fmt: skip
    parser.add_argument("--dsc-layers", default=None, help="ablation: SA layers with DSC, e.g. 3 or 1,2")
    parser.add_argument("--star-layers", default=None, help="ablation: SA layers with Star Blocks")
    parser.add_argument("--caa-layers", default=None, help="ablation: SA layers with CAA")
    parser.add_argument(
        "--literal-blocks", action="store_true", help="literal image-style Star/CAA/DSC kernels"
    )
    parser.add_argument(
        "--ddp", type=int, default=1, metavar="N",
        help="data-parallel training in N processes (torchrun; gloo on CPU, nccl on GPU); --batch-size is "
        "per process",
    )  # fmt: skip


def _launch_ddp(nproc: int, argv: list[str] | None) -> int:
    """Run this `safflower train` command in `nproc` processes through torchrun (`torch.distributed.run`)."""
    if argv is None:
        raise ValueError("--ddp needs the command line (run it through the safflower command)")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={nproc}",
           "-m", "safflower_cli", *argv]  # fmt: skip
    return subprocess.run(cmd, check=False).returncode


def _ddp_worker(cfg: TrainConfig) -> NoReturn:
    """One torchrun worker: join the process group (nccl on CUDA, else gloo), train, leave the process."""
    device = resolve_device(cfg.device)
    if device.type == "cuda":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", 0)))
    dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    try:
        summary = train(cfg)
        if dist.get_rank() == 0:
            print_report({**_report(summary, cfg), "ddp_world_size": dist.get_world_size()})
        dist.barrier()  # every rank done before the group goes
    finally:
        dist.destroy_process_group()
    # The run's files are written and closed. Leave without the interpreter's teardown: a library thread
    # still joinable at exit made one worker in ~7 abort (std::terminate) after a complete run.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


SETTINGS: tuple[str, ...] = (
    "profile", "epochs", "batch_size", "num_points", "lr", "weight_decay", "seed", "sampling",
    "class_weighting", "augment", "channels",
)  # fmt: skip
"""The `safflower train` options that are the run's settings (on --resume: the run's own when left out)."""


def _recorded_config(out: Path) -> dict:
    """The settings an earlier run in `out` recorded in its last.pt ({} when there is none)."""
    last = out / "last.pt"
    if not last.is_file():
        return {}
    return dict(load_checkpoint_payload(last, "cpu").get("meta", {}).get("config") or {})


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The `TrainConfig` of a `safflower train` command line; with --resume the settings left out are the
    run's own (from OUT/last.pt), so that only those given are compared with the run's."""
    given: dict = {k: getattr(args, k) for k in SETTINGS if getattr(args, k) is not None}
    ablation: dict = {}
    for key in ("dsc_layers", "star_layers", "caa_layers"):
        if getattr(args, key) is not None:
            ablation[key] = _layers(getattr(args, key))
    if args.literal_blocks:
        ablation["literal_blocks"] = True
    if ablation and args.model == "pointnet":
        raise ValueError("ablation options apply to the PointNet++ family, not pointnet")
    if ablation:
        given["ablation"] = ablation
    if args.classes is not None:
        given["classes"] = parse_classes(args.classes)
    if args.resume:
        recorded = _recorded_config(Path(args.out))
        for key in (*SETTINGS, "ablation", "classes"):
            if key not in given and key in recorded:
                given[key] = tuple(recorded[key]) if key == "classes" else recorded[key]
    return TrainConfig(
        model=args.model, data=args.data, out=args.out, device=args.device, resume=args.resume,
        init=args.init, max_minutes=args.max_minutes, threads=args.threads, **given,
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Train with a tqdm progress bar (stderr); report the wall time and the best validation mIoU as JSON."""
    if args.resume and args.force:
        raise ValueError("--resume continues the run in --out; --force would replace it: give one of them")
    if args.ddp < 1:
        raise ValueError(f"--ddp must be >= 1 processes, got {args.ddp}")
    if args.ddp > 1 and args.resume:
        raise ValueError("--resume is not supported with --ddp; resume in one process")
    cfg = config_from_args(args)
    inputs = (cfg.data, *([] if cfg.init is None else [init_path(cfg.init)]))  # never replaced by --out
    if args.ddp > 1 and "RANK" not in os.environ:  # the launcher: torchrun starts the N workers
        if not args.resume:
            check_out_dir(cfg.out, args.force, RUN_FILES, inputs=inputs)
        return _launch_ddp(args.ddp, getattr(args, "argv", None))
    if "RANK" in os.environ:
        return _ddp_worker(cfg)
    if not args.resume:
        check_out_dir(cfg.out, args.force, RUN_FILES, inputs=inputs)
    n_train = check_split(Path(cfg.data) / "train")
    check_train_size(n_train, cfg.data)
    check_split(Path(cfg.data) / "val")
    steps = math.ceil(n_train / cfg.batch_size)
    bar = tqdm(
        total=cfg.epochs * steps,
        desc=f"{cfg.model} ({cfg.profile})",
        unit="step",
        mininterval=2.0,
        disable=args.no_progress,
    )

    def progress(epoch: int, step: int, info: dict) -> None:
        bar.set_postfix(epoch=epoch, loss=f"{info['loss']:.3f}", refresh=False)
        bar.update((epoch - 1) * steps + step - bar.n)

    try:
        summary = train(cfg, progress)
    finally:
        bar.close()  # before any error line
    print_report(_report(summary, cfg))
    return 0


def _report(summary: dict, cfg: TrainConfig) -> dict:
    """`safflower train`'s JSON report of a finished run (`summary`: its run.json)."""
    keys = ("model", "profile", "epochs_run", "best_epoch", "best_val_miou", "wall_time_s")
    report = {k: summary[k] for k in keys}
    out = Path(cfg.out)
    report.update(best=str(out / "best.pt"), last=str(out / "last.pt"), run_json=str(out / "run.json"))
    return report
