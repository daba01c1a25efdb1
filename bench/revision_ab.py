"""What `bench/picking_same.py` and `bench/network_same.py` share: another git revision's `perception/`
imported beside the working tree's (one process, the two package copies swapped in `sys.modules`), the
`--json` overwrite refusal, the one-JSON-object output (both also used by `bench/rotation_votes.py`) and
their `check` / `env` subcommands' options."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def import_perception(root: Path, modules: tuple[str, ...]) -> dict[str, ModuleType]:
    """`perception.<name>` for each of `modules`, imported from `root`'s copy of the package (every
    `perception` module imported before is dropped from `sys.modules` first)."""
    for mod in [m for m in sys.modules if m == "perception" or m.startswith("perception.")]:
        del sys.modules[mod]
    sys.path.insert(0, str(root))
    try:
        return {name: importlib.import_module(f"perception.{name}") for name in modules}
    finally:
        sys.path.remove(str(root))


def extract_perception(rev: str, folder: str) -> Path:
    """Git revision `rev`'s `perception/` extracted (`git archive`) into `folder`; returns the folder."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "perception"], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    return Path(folder)


def refuse_overwrite(path: Path | None, force: bool) -> bool:
    """Whether `--json` names an existing file without `--force` (said on stderr)."""
    if path is not None and path.exists() and not force:
        print(f"--json {path} exists; pass --force to replace it", file=sys.stderr)
        return True
    return False


def emit(out: dict, path: Path | None) -> None:
    """`out` as one JSON object on stdout, and into `path` when given."""
    text = json.dumps(out, indent=1)
    print(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")


def add_check_and_env(
    sub: argparse._SubParsersAction,
    *,
    inputs: Path,
    base: str,
    tol: float,
    resets: int,
    check_help: str,
    tol_help: str | None = None,
) -> None:
    """The `check` (a revision's stage against the working tree's on recorded inputs, optionally timed) and
    `env` (the env's perception reset per stage, base revision against working tree) subcommands, with the
    script's defaults."""
    chk = sub.add_parser("check", help=check_help)
    chk.add_argument("--inputs", type=Path, default=inputs)
    chk.add_argument("--base", default=base, help="git revision to compare against")
    chk.add_argument("--tol", type=float, default=tol, help=tol_help)
    chk.add_argument("--repeats", type=int, default=0, help="timed passes over the inputs (0: no timing)")
    chk.add_argument("--json", type=Path, default=None)
    chk.add_argument("--force", action="store_true")
    env = sub.add_parser("env", help="the env's perception reset per stage, base revision vs working tree")
    env.add_argument("--base", default=base, help="git revision whose perception/ to compare against")
    env.add_argument("--resets", type=int, default=resets)
    env.add_argument("--json", type=Path, default=None)
    env.add_argument("--force", action="store_true")
