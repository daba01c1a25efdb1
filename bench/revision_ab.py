"""What `bench/picking_same.py` and `bench/network_same.py` share: another git revision's `perception/`
imported beside the working tree's (one process, the two package copies swapped in `sys.modules`), the
`--json` overwrite refusal and the one-JSON-object output."""

from __future__ import annotations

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
