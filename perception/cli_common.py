"""What every `safflower` subcommand shares: its one JSON report on stdout, its JSON files, and the options
that mean the same in every command that has them (`--split`, `--device`).

A subcommand prints exactly one JSON object on stdout (`print_report`, one line; `python -m json.tool` or
`jq` read it); its messages, warnings, tables and progress bars go to stderr. Output paths are checked with
`perception.validate.check_output` before any work (no output replaces an input, nor an existing file
without `--force`).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np

SPLITS: tuple[str, ...] = ("train", "val", "test")
"""The split folders of a dataset (`safflower dataset` writes them; every command reading one takes them)."""


def jsonable(obj: Any) -> Any:
    """`obj` with numpy values as Python ones, tuples as lists, paths as strings and NaN / inf as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(data: Any, path: str | Path) -> Path:
    """Write `data` as indented JSON (`jsonable`: NaN as null), creating parent folders; returns the path.
    Check the path first with `perception.validate.check_output`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(data), indent=2) + "\n")
    return path


def print_report(report: dict[str, Any], stream: TextIO | None = None) -> None:
    """Print a command's one JSON object on stdout (or `stream`), one line, flushed."""
    print(json.dumps(jsonable(report)), file=stream or sys.stdout, flush=True)


def note(command: str, text: str) -> None:
    """A message of `safflower COMMAND` for the user, on stderr (stdout holds only the JSON report)."""
    print(f"safflower {command}: {text}", file=sys.stderr, flush=True)
