"""Locate packaged assets (MJCF files) through `importlib.resources`.

Works from an editable install (files are read in place) and from a plain wheel install: `assets/` and its
sub-folders are packages whose `*.xml` files ship as package data.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def asset_path(package: str, name: str) -> Path:
    """Filesystem path of packaged asset `name` inside `package` (e.g. `"assets.arms.ur5e_cutter"`).

    Raises:
        FileNotFoundError: if the package or the file does not exist (the message names both).
    """
    try:
        root = resources.files(package)
    except ModuleNotFoundError as err:
        raise FileNotFoundError(
            f"asset package {package!r} not found; is safflower-pick installed (pip install -e .)?"
        ) from err
    path = Path(str(root / name))
    if not path.is_file():
        raise FileNotFoundError(f"asset {name!r} not found in package {package!r} (looked at {path})")
    return path
