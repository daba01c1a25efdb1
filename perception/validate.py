"""One validation layer for the clouds, meshes and config fields every entry point accepts (numpy only, no
mujoco).

Checks: shape, numeric dtype, size, finiteness, rgb range, label range and units; and the config dataclasses'
fields (`check_number`, `check_choice`, `check_flag`, `check_pair`, `check_vec3`: one message format,
``Owner.field=value is invalid / out of range; ...``). Units: SafflowerPick works
in metres; a plant spans about 0.05-3 m (a bed row a few metres), so a cloud or mesh whose largest extent is
above ``MAX_EXTENT_M`` is almost surely in millimetres and is refused with a one-line hint, instead of giving
silently wrong segmentations and picking points. Every function raises ``ValueError`` naming ``source``.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from perception.geometry import bounds
from perception.labels import CLASS_NAMES

MAX_EXTENT_M = 20.0
"""Largest accepted extent of a cloud or mesh, metres (a plant spans ~0.05-3 m)."""

MAX_POINTS = 5_000_000
"""Largest point count a command writes (``safflower plant --points``)."""


def _field(owner: str, name: str, value: Any) -> str:
    return f"{owner}.{name}={value!r}" if owner else f"{name}={value!r}"


def check_number(
    owner: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False, lo_open: bool = False
) -> None:
    """A config field that must be a finite number (an integer with `integer`; numpy scalars count, bools
    do not) in [lo, hi], or (lo, hi] with `lo_open`. `owner`: the dataclass name ("" for a bare name)."""
    span = f"{'(' if lo_open else '['}{lo}, {hi}]"
    ints = (int, np.integer)
    ok_type = isinstance(value, ints) if integer else isinstance(value, (*ints, float, np.floating))
    if isinstance(value, (bool, np.bool_)) or not ok_type or not math.isfinite(value):
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{_field(owner, name, value)} is invalid; it must be {kind} in {span}")
    if (value <= lo if lo_open else value < lo) or value > hi:
        raise ValueError(f"{_field(owner, name, value)} is out of range; valid range: {span}")


def check_choice(owner: str, name: str, value: Any, allowed: Sequence[str]) -> None:
    """A config field that must be one of the strings `allowed`."""
    if not isinstance(value, str) or value not in allowed:
        valid = ", ".join(repr(a) for a in allowed)
        raise ValueError(f"{_field(owner, name, value)} is invalid; valid values: {valid}")


def check_flag(owner: str, name: str, value: Any, allow_none: bool = False) -> None:
    """A config field that must be True or False (or None with `allow_none`)."""
    if not (isinstance(value, (bool, np.bool_)) or (allow_none and value is None)):
        valid = "True, False, None" if allow_none else "True, False"
        raise ValueError(f"{_field(owner, name, value)} is invalid; valid values: {valid}")


def check_pair(
    owner: str, name: str, value: Any, lo: float, hi: float, *, integer: bool = False
) -> tuple[float, float] | tuple[int, int]:
    """A config field that must be a (min, max) pair of finite numbers (integers with `integer`) with
    lo <= min <= max <= hi; returns it as a tuple of floats (ints)."""
    kind = "integers" if integer else "numbers"
    try:
        a, b = value
        ok = all(
            not isinstance(v, (bool, np.bool_))
            and isinstance(v, (int, float, np.integer, np.floating))
            and math.isfinite(v)
            and (not integer or float(v).is_integer())
            for v in (a, b)
        )
    except (TypeError, ValueError):
        ok = False
    if not ok or not lo <= a <= b <= hi:
        raise ValueError(
            f"{_field(owner, name, value)} is invalid; it must be a (min, max) pair of {kind} with "
            f"{lo} <= min <= max <= {hi}"
        )
    return (int(a), int(b)) if integer else (float(a), float(b))


def check_vec3(owner: str, name: str, value: Any) -> None:
    """A config field that must be 3 finite numbers (a point or direction, metres)."""
    try:
        ok = len(value) == 3 and all(math.isfinite(float(v)) for v in value)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{_field(owner, name, value)} is invalid; it must be 3 finite numbers (metres)")


def check_extent(xyz: np.ndarray, source: str = "points", fix: str = "divide xyz by 1000") -> None:
    """Refuse coordinates spanning more than ``MAX_EXTENT_M`` (almost surely millimetres, not metres).

    Args:
        xyz: (M, 3) finite coordinates.
        source: what to name in the message (a file path, "points", ...).
        fix: the unit fix the message suggests.
    """
    if len(xyz) == 0:
        return
    lo, hi = bounds(np.asarray(xyz, dtype=np.float64))  # np.ptp(xyz, axis=0), bit for bit, faster
    extent = float(np.max(hi - lo))
    if extent > MAX_EXTENT_M:
        raise ValueError(
            f"{source}: coordinates span {extent:g} units, but SafflowerPick works in metres (a plant spans "
            f"~0.05-3 m, at most {MAX_EXTENT_M:g} m accepted); is it in millimetres? {fix}"
        )


def check_finite_rows(arr: np.ndarray, source: str = "points", in_file: bool = False) -> None:
    """Refuse an (M, C) array with NaN or inf rows; the message counts them and names the first (row i of
    an array; data row i + 1 of a file with `in_file`)."""
    finite = np.isfinite(np.asarray(arr))
    if finite.all():  # the usual case, without the per-row reduction
        return
    bad = ~finite.all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        where, fix = (
            (f"data row {first + 1}", "fix or drop those rows in the file")
            if in_file
            else (f"row {first}", "drop them first, e.g. points[np.isfinite(points).all(axis=1)]")
        )
        raise ValueError(f"{source} has {int(bad.sum())} rows with NaN or inf (first: {where}); {fix}")


def check_points(points: np.ndarray, source: str = "points", widths: tuple[int, ...] = (6,)) -> np.ndarray:
    """Validate a non-empty, finite, metric (M, C) cloud; C in ``widths``, columns 3..5 rgb in 0..1.

    Returns:
        the input as an array (not copied).
    """
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] not in widths:
        cols = " or ".join(map(str, widths))
        raise ValueError(
            f"{source} must be an (M, {cols}) array of xyz (metres) [+ rgb (0..1)], got shape {arr.shape}; "
            "for xyz-only clouds append colours, e.g. np.hstack([xyz, np.full((len(xyz), 3), 0.5)])"
        )
    if arr.shape[0] == 0:
        raise ValueError(f"{source} is empty (0 rows); check the crop box or the capture")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{source} must be numeric, got dtype {arr.dtype}")
    check_finite_rows(arr, source)
    if arr.shape[1] >= 6:
        rgb = arr[:, 3:6]
        if rgb.min() < -1e-6 or rgb.max() > 1.0 + 1e-6:
            raise ValueError(
                f"{source} colours must be rgb in 0..1, got range [{rgb.min():g}, {rgb.max():g}]; "
                "divide 8-bit colours by 255"
            )
    check_extent(arr[:, :3], source)
    return arr


def check_labels(
    labels: np.ndarray,
    n: int,
    source: str = "labels",
    class_ids: bool = True,
    classes: tuple[str, ...] = CLASS_NAMES,
) -> np.ndarray:
    """Validate (n,) integer labels; with ``class_ids`` they must be ids 0..K-1 of the class map `classes`.

    Returns:
        the labels as int64.
    """
    lab = np.asarray(labels)
    if lab.shape != (n,):
        raise ValueError(f"{source} must have shape ({n},) to match the points, got {lab.shape}")
    if lab.dtype == np.bool_ or not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"{source} must be integer class ids, got dtype {lab.dtype}")
    k = len(classes)
    if class_ids and n and (lab.min() < 0 or lab.max() >= k):
        hint = "" if classes != CLASS_NAMES else "; other classes: give them with --classes"
        raise ValueError(
            f"{source} must be class ids 0..{k - 1} {tuple(classes)}, got {lab.min()}..{lab.max()}{hint}"
        )
    return lab.astype(np.int64, copy=False)


def check_mesh(
    vertices: np.ndarray, faces: np.ndarray, source: str = "mesh", fix: str = "pass scale=0.001"
) -> None:
    """Validate a non-empty, finite, metric triangle mesh: (V, 3) vertices, (F, 3) in-range faces."""
    v, f = np.asarray(vertices), np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"{source}: vertices must be a non-empty (V, 3) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(
            f"{source}: faces must be a non-empty (F, 3) array of triangles, got shape {f.shape}"
        )
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"{source}: faces must index vertices 0..{len(v) - 1}")
    if not np.isfinite(v).all():
        raise ValueError(f"{source}: vertices contain NaN or infinity")
    check_extent(v, source, fix)


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file (never unpickling); a truncated or non-npz file is a ``ValueError``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("a single .npy array, not an .npz archive")
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        why = "not a NumPy .npz file" if "pickle" in str(exc) else f"{type(exc).__name__}: {exc}"
        raise ValueError(f"{path}: unreadable .npz ({why}); regenerate it with `safflower dataset`") from None


class OutputExistsError(FileExistsError, ValueError):
    """An output that exists already (or a non-empty output folder) and no ``--force``: both a
    ``FileExistsError`` and a ``ValueError`` (the one-line user error of every command)."""


def _inside(path: Path, folder: Path) -> bool:
    """`path` is `folder` or lies somewhere under it (both resolved; links followed)."""
    p, f = path.resolve(), folder.resolve()
    return p == f or f in p.parents


def check_output(
    path: str | Path,
    force: bool,
    *,
    what: str,
    folder: bool = False,
    outputs: tuple[str, ...] = (),
    inputs: tuple[str | Path, ...] = (),
) -> Path:
    """The one "refuse to overwrite" check of every command's outputs (files and folders).

    A command's output never replaces an input (refused even with ``force``: no flag destroys what the
    command reads) nor an existing file (refused unless ``force``).

    Args:
        path: the output file, or with ``folder`` the output folder (it need not exist).
        force: replace an earlier run's outputs (the user's ``--force``).
        what: the option to name in the message (``"--json"``, ``"--out"``, ...).
        folder: `path` is a folder: refused when it is a file, or non-empty without ``force``; with
            ``force`` the files named ``outputs`` are removed from it (so none goes stale).
        outputs: with ``folder``, the names of the files the command writes there.
        inputs: files and folders the command reads; `path` may be none of them nor lie inside a folder of
            them, and with ``folder`` none of its ``outputs`` may be an input file.

    Returns:
        `path` as a ``Path``.

    Raises:
        OutputExistsError: the output exists (a non-empty folder) and not ``force``.
        ValueError: it would replace an input, or it is a file where a folder is asked (or the reverse);
            every message is one line naming `what`, the path and the fix.
    """
    p = Path(path)
    for src in map(Path, inputs):
        if src.exists() and (_inside(p, src) if src.is_dir() else p.resolve() == src.resolve()):
            kind = "the input folder" if src.is_dir() else "the input"
            raise ValueError(f"{what} {p} would write into {kind} {src}; choose a path outside it")
        if folder and src.is_file() and any((p / name).resolve() == src.resolve() for name in outputs):
            raise ValueError(f"{what} {p} would replace its input {src}; choose another folder")
    if folder:
        if p.exists() and not p.is_dir():
            raise ValueError(f"{what} {p} is a file, not a folder; choose a folder path")
        if p.is_dir() and any(p.iterdir()):
            if not force:
                raise OutputExistsError(
                    f"{what} {p} is not empty; pass --force to replace its outputs, or choose a new folder"
                )
            for name in outputs:
                (p / name).unlink(missing_ok=True)
        return p
    if p.is_dir():
        raise ValueError(f"{what} {p} is a folder, not a file; give a file path")
    if p.exists() and not force:
        raise OutputExistsError(f"{what} {p} exists; pass --force to replace it, or choose a new path")
    return p


def check_out_dir(
    path: str | Path,
    force: bool,
    outputs: tuple[str, ...] = (),
    what: str = "--out",
    inputs: tuple[str | Path, ...] = (),
) -> Path:
    """`check_output` for an output folder: refuse one that is a file, or non-empty without ``force``; with
    it, remove ``outputs`` (the names of the files the command writes there); never an input's place."""
    return check_output(path, force, what=what, folder=True, outputs=outputs, inputs=inputs)


INCOMPLETE_MARKER = "INCOMPLETE"
"""File `safflower dataset` keeps in a dataset folder while it writes it (removed once `meta.json` is
written): a dataset holding it was interrupted, and every reader refuses it (`check_complete`)."""


def check_complete(root: str | Path) -> None:
    """Refuse a dataset folder that an interrupted `safflower dataset` left half written (it holds
    ``INCOMPLETE_MARKER``): its splits are partial and its ``meta.json`` missing or stale."""
    if (Path(root) / INCOMPLETE_MARKER).is_file():
        raise ValueError(
            f"{root} is an incomplete dataset: `safflower dataset` was interrupted while writing it (its "
            f"{INCOMPLETE_MARKER} file is there); rerun that command with --force (a --ray run resumes)"
        )
