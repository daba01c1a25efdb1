"""`safflower` console script: one subcommand per user task.

Each subcommand lives in its own module of this package (`safflower_cli.<name>`) that defines
`add_arguments(parser)` and `run(args) -> int`; a module is imported only when its subcommand runs
(`command_module`), so `safflower --help` stays fast.
"""

from __future__ import annotations

import argparse
import sys
import zipfile
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType

import safflower_env  # noqa: F401  (headless EGL before any subcommand imports mujoco; registers the envs)

# subcommand -> one-line help (its module: `command_module`)
COMMANDS: dict[str, str] = {
    "plant": "generate one procedural safflower plant, export it and a preview",
    "dataset": "render labelled point clouds of generated plants (train/val/test)",
    "train": "train a segmentation network (PointSafNet or a baseline)",
    "eval-seg": "evaluate segmentation weights on a dataset split",
    "eval-picking": "evaluate picking points on a dataset split",
    "calibrate": "record a checkpoint's training-sample density (density matching)",
    "segment": "segment a point cloud file and find its picking points (PLY, PCD, TXT)",
    "view": "3-D web view of a cloud: organs, picking points, axes, boxes (viser)",
    "demo": "headless scripted reach-to-pick demo (video, perception image, summary)",
    "train-agent": "train an SB3 agent on SafflowerPick-v0",
    "eval-agent": "evaluate a trained SB3 agent",
    "record": "record scripted episodes as a Minari dataset (imitation learning)",
}


def command_module(name: str) -> ModuleType:
    """The module of subcommand `name` (`add_arguments`, `run`), imported now: each import is lazy so that
    `safflower --help` and every other subcommand load none of its libraries (torch, MuJoCo, SB3)."""
    if name == "plant":
        from safflower_cli import plant as module  # lazy: only when this subcommand runs
    elif name == "dataset":
        from safflower_cli import dataset as module  # lazy: only when this subcommand runs
    elif name == "train":
        from safflower_cli import train as module  # lazy: only when this subcommand runs
    elif name == "eval-seg":
        from safflower_cli import eval_seg as module  # lazy: only when this subcommand runs
    elif name == "eval-picking":
        from safflower_cli import eval_picking as module  # lazy: only when this subcommand runs
    elif name == "calibrate":
        from safflower_cli import calibrate as module  # lazy: only when this subcommand runs
    elif name == "segment":
        from safflower_cli import segment as module  # lazy: only when this subcommand runs
    elif name == "view":
        from safflower_cli import view as module  # lazy: only when this subcommand runs
    elif name == "demo":
        from safflower_cli import demo as module  # lazy: only when this subcommand runs
    elif name == "train-agent":
        from safflower_cli import train_agent as module  # lazy: only when this subcommand runs
    elif name == "eval-agent":
        from safflower_cli import eval_agent as module  # lazy: only when this subcommand runs
    elif name == "record":
        from safflower_cli import record as module  # lazy: only when this subcommand runs
    else:
        raise KeyError(f"no subcommand {name!r}; one of {', '.join(COMMANDS)}")
    return module


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every subcommand takes (`--no-progress`)."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser; only `command`'s module is imported (all are listed in the help)."""
    parser = argparse.ArgumentParser(prog="safflower", description=__doc__.splitlines()[0])
    try:
        ver = version("safflower-pick")
    except PackageNotFoundError:  # running from a source tree that is not installed
        ver = "unknown"
    parser.add_argument("--version", action="version", version=f"safflower {ver}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_common_arguments(p)
        if name == command:
            module = command_module(name)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `safflower` console script; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(command if command in COMMANDS else None)
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 0 if args.command is None else 2
    args.argv = argv  # the command line as given (`safflower train --ddp` relaunches it under torchrun)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"safflower {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, zipfile.BadZipFile) as exc:  # user errors: one clear line, no traceback
        print(f"safflower {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 2


def error_line(exc: BaseException) -> str:
    """One line for a user error: the message, or for an OS error the path and the reason."""
    if isinstance(exc, OSError) and exc.filename is not None:
        text = f"{exc.filename}: {exc.strerror or type(exc).__name__}"
    elif isinstance(exc, zipfile.BadZipFile):
        text = f"{exc} (a truncated or corrupt .npz or .zip file; regenerate it)"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())
