"""The one reader of point-cloud files: every command, `perception.data.load_labelled_cloud` and
`safflower_env.plant.load_cloud` read a file through `read_cloud_file`, so one file gives the same points or
the same one-line error everywhere.

Formats (by suffix):
    .ply    ascii or binary, read exactly with `plyfile`: a file that ends early, a short or long row is
            refused, never padded. Any scalar vertex properties; colours `red green blue` (or `r g b`,
            `diffuse_*`), labels `label` / `labels` / `class` / `scalar_label` / `semantic` / `scalar_class`,
            instances `instance` / `scalar_instance` / `instance_id`.
    .pcd    Open3D (its VIEWPOINT is the camera centre when not the origin); the header's point count is
            checked against the body first (an ascii row of the wrong width, a body shorter or longer than
            POINTS, a truncated binary body are refused: Open3D would pad them with zeros).
    .txt .xyz .csv .pts
            rows of numbers separated by spaces or commas; `#` and `//` lines are comments. Columns
            `x y z`, `x y z r g b` or `x y z r g b label`, or any columns named by a one-line header
            (`x y z r g b`, `X,Y,Z,Red,Green,Blue,label`, ...; unknown names are ignored). A `.pts` file may
            start with its point count. Rows of another width or with a non-number are refused, counted.
    .npz    a `safflower dataset` file: `points` (M, 6), `labels` and `camera_poses` optional.

Rows with NaN or inf are refused (the message counts them and names the first). Colours: the range is
decided per file from all its colour values (`colour_scale`): integer properties by their type (uchar 0..255,
ushort 0..65535 when a value is above 255); float values all <= 1 are 0..1, integer-valued floats above 1 are
0..255, and a few values above 1 in an otherwise 0..1 file are taken as 0..1 and clipped, with a note (the
notes of a read are `CloudFile.notes`; the commands print them as warnings).

Numpy, plyfile and Open3D only: no mujoco, no env.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyListProperty

from perception.validate import check_finite_rows, read_npz

__all__ = ["CLOUD_FILE_SUFFIXES", "TEXT_SUFFIXES", "CloudFile", "colour_scale", "read_cloud_file"]

TEXT_SUFFIXES: tuple[str, ...] = (".txt", ".xyz", ".csv", ".pts")
"""Suffixes read as text tables."""

CLOUD_FILE_SUFFIXES: tuple[str, ...] = (".ply", ".pcd", *TEXT_SUFFIXES, ".npz")
"""Every suffix `read_cloud_file` reads."""

COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))
LABEL_NAMES = ("label", "labels", "class", "scalar_label", "semantic", "scalar_class")
INSTANCE_NAMES = ("instance", "scalar_instance", "instance_id")

FEW_ABOVE_ONE = 0.01
"""A float colour file with at most this share of its values above 1 is taken as 0..1 (those clipped)."""


@dataclass(frozen=True)
class CloudFile:
    """The contents of one cloud file, as written (no unit conversion, no centring).

    Attributes:
        xyz: (M, 3) float64 coordinates in the file's frame and units.
        rgb: (M, 3) float64 colours in 0..1, or None for a file without colours.
        labels: (M,) int64 class ids, or None when the file has none.
        instance: (M,) int64 head ids, or None when the file has none.
        viewpoint: (C, 3) float64 camera centres (file units): a PCD's VIEWPOINT (when not the origin), a
            dataset npz's `camera_poses` translations; None without.
        notes: things a user should know about the read (an ambiguous colour range); the commands print
            them as warnings, `load_cloud` warns them.
        path: the file read.
    """

    xyz: np.ndarray
    rgb: np.ndarray | None
    labels: np.ndarray | None
    instance: np.ndarray | None
    viewpoint: np.ndarray | None
    notes: tuple[str, ...]
    path: Path

    def __len__(self) -> int:
        return len(self.xyz)

    def points(self, grey: float = 0.5) -> np.ndarray:
        """(M, 6) float64 xyz + rgb, colourless files `grey`."""
        rgb = self.rgb if self.rgb is not None else np.full((len(self.xyz), 3), grey)
        return np.concatenate([self.xyz, rgb], axis=1)


def colour_scale(
    values: np.ndarray, source: str, integer_type: bool = False
) -> tuple[np.ndarray, str | None]:
    """Colours in 0..1 from a file's colour values, the range decided from all of them.

    Args:
        values: (M, 3) colour values as stored.
        source: the file, for messages.
        integer_type: the values come from an integer property (uchar, ushort, ...).

    Returns:
        ((M, 3) float64 in 0..1, a note on an ambiguous range or None).

    Raises:
        ValueError: non-finite or negative values, or values above 65535 (integers) / 255 (floats).
    """
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return v.reshape(-1, 3), None
    bad = ~np.isfinite(v).all(axis=1) | (v < 0).any(axis=1)
    if bad.any():
        raise ValueError(
            f"{source}: {int(bad.sum())} rows with a negative, NaN or inf colour (first: row "
            f"{int(np.flatnonzero(bad)[0])}); colours must be 0..1 or 0..255"
        )
    mx = float(v.max())
    if integer_type:
        if mx > 65535:
            raise ValueError(f"{source}: colour value {mx:g} above 65535 (expected 0..255 or 0..65535)")
        return v / (65535.0 if mx > 255 else 255.0), None
    if mx <= 1.0:
        if np.isin(v, (0.0, 1.0)).all() and v.shape[0] > 1:
            return v, (
                f"{source}: every colour value is 0 or 1; taken as 0..1 (if it is 0..255 the cloud is "
                "nearly black: rescale it)"
            )
        return v, None
    if mx > 255:
        raise ValueError(f"{source}: colour value {mx:g} above 255 (expected 0..255 or 0..1)")
    above = v > 1.0
    if np.array_equal(v, np.round(v)):
        return v / 255.0, None  # integers above 1: 0..255
    share = float(above.mean())
    if share <= FEW_ABOVE_ONE:
        return np.minimum(v, 1.0), (
            f"{source}: {int(above.sum())} of {v.size} colour values are above 1 (max {mx:g}) in an "
            "otherwise 0..1 file; taken as 0..1 and clipped to 1"
        )
    note = None
    if share < 0.5:
        note = (
            f"{source}: colours are ambiguous ({100 * share:.1f} % of the values above 1, max {mx:g}); "
            "taken as 0..255"
        )
    return v / 255.0, note


def read_cloud_file(path: str | os.PathLike) -> CloudFile:
    """Read one cloud file exactly (see the module docstring for the formats), or refuse it.

    Raises:
        FileNotFoundError: no such file.
        ValueError: one line naming the file and the problem (unsupported suffix, corrupt or truncated
            file, rows of the wrong width, non-numbers, NaN / inf rows, bad colours or labels).
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(2, "no such cloud file", str(p))
    if not p.is_file():
        raise ValueError(f"{p}: not a regular file")
    if p.stat().st_size == 0:
        raise ValueError(f"{p}: file is empty")
    suffix = p.suffix.lower()
    if suffix == ".ply":
        cloud = _from_ply(p)
    elif suffix == ".pcd":
        cloud = _from_pcd(p)
    elif suffix in TEXT_SUFFIXES:
        cloud = _from_text(p)
    elif suffix == ".npz":
        cloud = _from_npz(p)
    else:
        raise ValueError(f"{p}: unsupported cloud format {suffix!r} (use {', '.join(CLOUD_FILE_SUFFIXES)})")
    if len(cloud.xyz) == 0:
        raise ValueError(f"{p}: holds no points")
    check_finite_rows(cloud.xyz, str(p), in_file=True)
    return cloud


# ------------------------------------------------------------------------------------------------ PLY


def read_ply(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Parse a PLY file (`plyfile`: ascii or binary, exact) into {element: {property: array}}; list
    properties come back as (N, k) arrays when every row holds k values, else as object arrays of rows.

    Raises:
        ValueError: naming the file, for anything malformed (bad magic, header, truncated body, short row).
    """

    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if not head.startswith(b"ply"):
        raise ValueError(f"{path}: not a PLY file (it does not start with 'ply')")
    if b"end_header" not in head:
        raise ValueError(f"{path}: corrupt PLY header (no 'end_header' line)")
    try:
        # faces are nearly always triangles: read them at numpy speed, and row by row when they are not
        try:
            ply = PlyData.read(str(path), known_list_len={"face": {"vertex_indices": 3}})
        except Exception:
            ply = PlyData.read(str(path))
    except Exception as exc:  # plyfile raises its parse errors, ValueError and struct/EOF errors
        text = " ".join(str(exc).split())
        what = "PLY ends early" if "end-of-file" in text else "corrupt or unsupported PLY file"
        declared = _ply_counts(head)
        if declared:
            what += f" (header: {', '.join(f'{n} {k}' for k, n in declared.items())})"
        raise ValueError(f"{path}: {what}: {_ascii_ply_rows(path, head) or text}") from None
    out: dict[str, dict[str, np.ndarray]] = {}
    for el in ply.elements:
        cols = {}
        for prop in el.properties:
            col = el.data[prop.name]
            if isinstance(prop, PlyListProperty) and col.dtype == object:
                lens = {len(v) for v in col}
                if len(lens) <= 1:
                    col = np.asarray(list(col), dtype=prop.val_dtype).reshape(len(col), -1)
            if col.dtype != object and not col.dtype.isnative:
                col = col.astype(col.dtype.newbyteorder("="))  # native byte order, as numpy computes in
            cols[prop.name] = np.asarray(col)
        out[el.name] = cols
    return out


def _ascii_ply_rows(path: Path, head: bytes) -> str | None:
    """For an ascii PLY of one element of scalar properties (a point cloud): how many rows are short or long
    and how many there are, or None for other files."""
    header = head.split(b"end_header")[0].decode("ascii", errors="replace").splitlines()
    if not any(ln.startswith("format ascii") for ln in header):
        return None
    elements = [ln for ln in header if ln.startswith("element ")]
    props = [ln for ln in header if ln.startswith("property ")]
    if len(elements) != 1 or any(ln.split()[1] == "list" for ln in props):
        return None
    with open(path, "rb") as fh:
        body = fh.read().split(b"end_header", 1)[1].decode("ascii", errors="replace").splitlines()[1:]
    widths = np.array([len(ln.split()) for ln in body if ln.strip()], dtype=np.int64)
    n = _ply_counts(head).get(elements[0].split()[1], 0)
    bad = np.flatnonzero(widths[:n] != len(props))
    parts = []
    if len(bad):
        parts.append(f"{len(bad)} rows do not hold {len(props)} values (first: data row {bad[0] + 1})")
    if len(widths) != n:
        parts.append(f"the body holds {len(widths)} rows")
    return "; ".join(parts) or None


def _ply_counts(head: bytes) -> dict[str, int]:
    """element name -> declared count, from a PLY header."""
    counts = {}
    for line in head.split(b"end_header")[0].decode("ascii", errors="replace").splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "element" and parts[2].isdigit():
            counts[parts[1]] = int(parts[2])
    return counts


def int_column(values: np.ndarray, path: Path, what: str) -> np.ndarray:
    """(N,) int64 of a label / instance column, refusing non-integer or non-finite values (counted)."""
    v = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(v) | (v != np.round(v))
    if bad.any():
        raise ValueError(
            f"{path}: {what} column must hold integers ({int(bad.sum())} rows do not; first: row "
            f"{int(np.flatnonzero(bad)[0])})"
        )
    return v.astype(np.int64)


def _from_ply(p: Path) -> CloudFile:
    vx = read_ply(p).get("vertex")
    if vx is None:
        raise ValueError(f"{p}: PLY has no 'vertex' element")
    if not all(k in vx for k in ("x", "y", "z")):
        raise ValueError(f"{p}: PLY vertices need x, y, z properties, found {sorted(vx)}")
    xyz = np.stack([vx["x"], vx["y"], vx["z"]], 1).astype(np.float64)
    cnames = next((c for c in COLOUR_NAMES if all(k in vx for k in c)), None)
    rgb, notes = None, ()
    if cnames is not None:
        raw = np.stack([vx[c] for c in cnames], 1)
        rgb, note = colour_scale(raw, str(p), integer_type=np.issubdtype(raw.dtype, np.integer))
        notes = (note,) if note else ()
    lname = next((k for k in LABEL_NAMES if k in vx), None)
    iname = next((k for k in INSTANCE_NAMES if k in vx), None)
    labels = int_column(vx[lname], p, lname) if lname else None
    inst = int_column(vx[iname], p, iname) if iname else None
    return CloudFile(xyz, rgb, labels, inst, None, notes, p)


# ------------------------------------------------------------------------------------------------ PCD


_PCD_SIZES = {"F": {4: np.float32, 8: np.float64}, "I": {1: np.int8, 2: np.int16, 4: np.int32, 8: np.int64},
              "U": {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}}  # fmt: skip


def _pcd_header(p: Path) -> tuple[dict[str, list[str]], int]:
    """A PCD header's fields (KEY -> values) and the byte offset of its body."""
    header: dict[str, list[str]] = {}
    with open(p, "rb") as f:
        offset = 0
        for raw in f:
            offset += len(raw)
            line = raw.decode("ascii", errors="replace").strip()
            if not line or line.startswith("#"):
                continue
            key, *vals = line.split()
            header[key.upper()] = vals
            if key.upper() == "DATA":
                return header, offset
            if offset > 1 << 16:
                break
    raise ValueError(f"{p}: corrupt PCD header (no DATA line)")


def _check_pcd_body(p: Path, header: dict[str, list[str]], body_at: int) -> int:
    """The number of points the header declares, after checking the body holds exactly that many."""
    try:
        n = (
            int(header["POINTS"][0])
            if "POINTS" in header
            else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
        )
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(header["FIELDS"]))]
        sizes = [int(s) for s in header["SIZE"]]
        kind = header["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        raise ValueError(f"{p}: corrupt PCD header (FIELDS, SIZE, COUNT, POINTS or DATA missing)") from None
    if kind == "ascii":
        width = sum(counts)
        with open(p, "rb") as f:
            f.seek(body_at)
            text = f.read().decode("ascii", errors="replace")
        rows = [r.split() for r in text.splitlines() if r.strip()]
        bad = [i for i, r in enumerate(rows) if len(r) != width]
        if bad:
            raise ValueError(
                f"{p}: {len(bad)} PCD rows do not hold {width} values (first: data row {bad[0] + 1})"
            )
        if len(rows) != n:
            raise ValueError(f"{p}: PCD header says {n} points, the body holds {len(rows)} rows")
    elif kind == "binary":
        need = n * sum(c * s for c, s in zip(counts, sizes))
        have = p.stat().st_size - body_at
        if have < need:
            raise ValueError(f"{p}: PCD ends early (header: {n} points, {need} bytes; the body has {have})")
    return n


def _from_pcd(p: Path) -> CloudFile:
    import open3d as o3d  # heavy: Open3D only on this path

    header, body_at = _pcd_header(p)
    n = _check_pcd_body(p, header, body_at)
    cloud = o3d.t.io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    if "positions" not in cloud.point or len(cloud.point.positions) == 0:
        raise ValueError(f"{p}: PCD holds no points (or Open3D cannot read it)")
    xyz = cloud.point.positions.numpy().astype(np.float64)
    if len(xyz) != n:
        raise ValueError(f"{p}: PCD header says {n} points, {len(xyz)} were read")
    rgb, notes = None, ()
    if "colors" in cloud.point:
        raw = cloud.point.colors.numpy()
        rgb, note = colour_scale(raw, str(p), integer_type=np.issubdtype(raw.dtype, np.integer))
        notes = (note,) if note else ()
    view = None
    if "VIEWPOINT" in header:
        try:
            vals = np.array([float(v) for v in header["VIEWPOINT"][:3]])
        except ValueError:
            raise ValueError(f"{p}: corrupt PCD VIEWPOINT {' '.join(header['VIEWPOINT'])!r}") from None
        view = vals[None] if len(vals) == 3 and np.isfinite(vals).all() and np.abs(vals).max() > 0 else None
    labels = None
    for key in LABEL_NAMES:
        if key in cloud.point:
            labels = int_column(cloud.point[key].numpy().reshape(-1), p, key)
            break
    return CloudFile(xyz, rgb, labels, None, view, notes, p)


# ------------------------------------------------------------------------------------------------ text


_TEXT_HINT = (
    "expected 'x y z', 'x y z r g b' or 'x y z r g b label' rows, or a header line naming the columns"
)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _text_columns(names: list[str], p: Path) -> dict[str, int]:
    """Column roles (x y z r g b label) from a header line's names."""
    low = [n.strip().strip('"').strip("'").lower().lstrip("/").strip() for n in names]
    where: dict[str, int] = {}
    for role, options in (("x", ("x",)), ("y", ("y",)), ("z", ("z",))):
        idx = next((i for i, n in enumerate(low) if n in options), None)
        if idx is None:
            raise ValueError(f"{p}: the header line names no {role!r} column (found {' '.join(names)})")
        where[role] = idx
    for group in COLOUR_NAMES:
        if all(c in low for c in group):
            where.update({role: low.index(c) for role, c in zip("rgb", group)})
            break
    label = next((n for n in LABEL_NAMES if n in low), None)
    if label is not None:
        where["label"] = low.index(label)
    return where


def _from_text(p: Path) -> CloudFile:
    text = p.read_text(errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith(("#", "//"))]
    if not lines:
        raise ValueError(f"{p}: no data rows")
    first = lines[0].replace(",", " ").split()
    where = None
    declared = None
    if not any(_is_number(t) for t in first):  # a header line naming the columns
        where = _text_columns(first, p)
        lines = lines[1:]
    elif len(first) == 1 and p.suffix.lower() == ".pts" and first[0].isdigit():
        declared = int(first[0])  # a .pts file's point count
        lines = lines[1:]
    if not lines:
        raise ValueError(f"{p}: no data rows")
    body = "\n".join(lines).replace(",", " ")
    try:
        arr = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2)
    except ValueError:
        arr = None
    if arr is None:
        _explain_bad_rows(p, lines)
    k = arr.shape[1]
    if declared is not None and declared != len(arr):
        raise ValueError(f"{p}: the .pts header says {declared} points, the file holds {len(arr)} rows")
    if where is None:
        if k not in (3, 6, 7):
            raise ValueError(f"{p}: {k} columns per row; {_TEXT_HINT}")
        where = {"x": 0, "y": 1, "z": 2}
        if k >= 6:
            where.update(r=3, g=4, b=5)
        if k == 7:
            where["label"] = 6
    elif max(where.values()) >= k:
        raise ValueError(f"{p}: the header names {max(where.values()) + 1} or more columns, rows hold {k}")
    xyz = arr[:, [where["x"], where["y"], where["z"]]]
    rgb, notes = None, ()
    if "r" in where:
        raw = arr[:, [where["r"], where["g"], where["b"]]]
        check_finite_rows(np.concatenate([xyz, raw], axis=1), str(p), in_file=True)
        rgb, note = colour_scale(raw, str(p))
        notes = (note,) if note else ()
    labels = int_column(arr[:, where["label"]], p, "label") if "label" in where else None
    return CloudFile(xyz, rgb, labels, None, None, notes, p)


def _explain_bad_rows(p: Path, lines: list[str]) -> None:
    """Raise the one-line error for a table numpy could not read: rows of other widths, or non-numbers."""
    rows = [ln.replace(",", " ").split() for ln in lines]
    widths = np.array([len(r) for r in rows])
    common = int(np.bincount(widths).argmax())
    odd = np.flatnonzero(widths != common)
    if len(odd):
        raise ValueError(
            f"{p}: rows have different column counts ({sorted(set(widths.tolist()))}): {len(odd)} of "
            f"{len(rows)} rows do not hold {common} (first: data row {odd[0] + 1}); {_TEXT_HINT}"
        )
    bad = [i for i, r in enumerate(rows) if not all(_is_number(t) for t in r)]
    raise ValueError(
        f"{p}: non-numeric values in {len(bad)} rows (first: data row {bad[0] + 1 if bad else '?'}); "
        f"{_TEXT_HINT}"
    )


# ------------------------------------------------------------------------------------------------ npz


def _from_npz(p: Path) -> CloudFile:
    data = read_npz(p)
    if "points" not in data:
        raise ValueError(f"{p}: an .npz cloud needs a 'points' array (safflower dataset writes one)")
    pts = np.asarray(data["points"])
    if pts.ndim != 2 or pts.shape[1] != 6 or not np.issubdtype(pts.dtype, np.number):
        raise ValueError(
            f"{p}: points must be an (M, 6) array of xyz (metres) + rgb (0..1), as `safflower dataset` "
            f"writes, got shape {pts.shape}"
        )
    pts = pts.astype(np.float64)
    check_finite_rows(pts, str(p), in_file=True)
    rgb, note = colour_scale(pts[:, 3:6], str(p))
    notes = (note,) if note else ()
    labels = None
    if "labels" in data:
        lab = np.asarray(data["labels"])
        if lab.shape != (len(pts),):
            raise ValueError(f"{p}: 'labels' must have shape ({len(pts)},), got {lab.shape}")
        labels = int_column(lab, p, "labels")
    inst = int_column(data["instance"], p, "instance") if "instance" in data else None
    view = None
    if "camera_poses" in data:
        poses = np.asarray(data["camera_poses"], dtype=np.float64)
        if poses.ndim < 2 or poses.shape[-2:] != (4, 4) or not np.isfinite(poses).all():
            raise ValueError(f"{p}: 'camera_poses' must be finite (C, 4, 4) matrices, got {poses.shape}")
        view = poses.reshape(-1, 4, 4)[:, :3, 3]
    return CloudFile(pts[:, :3], rgb, labels, inst, view, notes, p)
