"""Plant files in and out: per-organ PLY meshes, plant.json, labelled surface samples, user clouds and meshes.

Export layout of `export_plant(plant, dir)`:
    filament.ply, fruit_ball.ply, leaf.ply, stem.ply
                        binary PLY; vertex x y z (float32) red green blue (uchar); face vertex_indices,
                        label (uchar), instance (int32), part (uchar, code into PART_NAMES)
    plant.json          seed, height_m, classes, heads (the issue's schema) + ball_center, colliders, config
    plant_labelled.ply  area-weighted surface sample: vertex x y z red green blue label instance
    plant.txt           the paper's rows "x y z r g b" (rgb 0..255 integers)

`load_plant(dir)` reads the four organ PLYs and plant.json back into an identical `Plant` (generated plants
keep their vertices and faces grouped by organ, so concatenating the organ files restores the arrays exactly).

`load_cloud(path)` reads user clouds (PLY, PCD, text rows `x y z [r g b [label]]` or named by a header
line, dataset npz) with `perception.cloud_io.read_cloud_file`, the one reader of every command: a truncated
or ragged file, a NaN / inf row is refused, never padded; the colour range (0..1 or 0..255) is decided per
file from all its values. Points come back as (M, 6) float32 metres (millimetres refused) with rgb in 0..1.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from perception.cloud_io import LABEL_NAMES, colour_scale, int_column, read_cloud_file, read_ply
from perception.validate import check_points
from safflower_env.labels import CLASS_NAMES, NUM_CLASSES
from safflower_env.plant.config import PlantConfig
from safflower_env.plant.types import Collider, Head, Plant

PathLike = str | os.PathLike

EXPORT_FILES: tuple[str, ...] = (
    *(f"{n}.ply" for n in CLASS_NAMES),
    "plant.json",
    "plant_labelled.ply",
    "plant.txt",
)
"""Names of the files `export_plant` writes."""


@dataclass(frozen=True)
class LoadedCloud:
    """A point cloud read from a file.

    Attributes:
        points: (M, 6) float32, xyz metres (clouds spanning more than 20 m, i.e. millimetres, are refused)
            + rgb in 0..1.
        labels: (M,) int64 class ids, or None when the file has none.
        instance: (M,) int64 head ids, or None when the file has none.
        path: the file read.
    """

    points: np.ndarray
    labels: np.ndarray | None
    instance: np.ndarray | None
    path: Path


@dataclass(frozen=True)
class LoadedMesh:
    """A triangle mesh read from OBJ/PLY/STL.

    Attributes:
        vertices: (V, 3) float32.
        faces: (F, 3) int32.
        face_label: (F,) int64 class ids when present (PLY face `label`, or OBJ parts named after the
            classes), else None.
        vertex_colors: (V, 3) uint8 when present, else None.
        path: the file read.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_label: np.ndarray | None
    vertex_colors: np.ndarray | None
    path: Path


# ------------------------------------------------------------------------------------------- PLY (plyfile)


def _write_ply(path: Path, vertex: dict[str, np.ndarray], faces: np.ndarray | None = None,
               face_props: dict[str, np.ndarray] | None = None) -> None:  # fmt: skip
    """Binary little-endian PLY (`plyfile`) with the given vertex properties (name -> (N,) array) and
    triangle faces (`vertex_indices`, uchar count and int indices) with per-face properties."""

    def table(n: int, columns: dict[str, np.ndarray], first: list[tuple] = ()) -> np.ndarray:
        arr = np.empty(n, [*first, *((k, v.dtype.newbyteorder("<")) for k, v in columns.items())])
        for k, v in columns.items():
            arr[k] = v
        return arr

    elements = [PlyElement.describe(table(len(next(iter(vertex.values()))), vertex), "vertex")]
    if faces is not None:
        farr = table(len(faces), face_props or {}, [("vertex_indices", "<i4", (3,))])
        farr["vertex_indices"] = faces
        lists = {"len_types": {"vertex_indices": "u1"}, "val_types": {"vertex_indices": "i4"}}
        elements.append(PlyElement.describe(farr, "face", **lists))
    PlyData(elements, byte_order="<", comments=["SafflowerPick plant export"]).write(str(path))


def _triangulate(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate (F, k) or ragged object faces; returns (T, 3) and the source face of each triangle."""
    if faces.dtype != object:
        k = faces.shape[1]
        if k < 3:
            raise ValueError("faces with fewer than 3 vertices")
        tris = [faces[:, [0, i, i + 1]] for i in range(1, k - 1)]
        src = np.tile(np.arange(len(faces)), k - 2)
        return np.concatenate(tris).astype(np.int64), src
    out, src = [], []
    for f_i, f in enumerate(faces):
        for i in range(1, len(f) - 1):
            out.append([f[0], f[i], f[i + 1]])
            src.append(f_i)
    return np.asarray(out, dtype=np.int64).reshape(-1, 3), np.asarray(src, dtype=np.int64)


# ------------------------------------------------------------------------------------------- sampling


def sample_surface(
    plant: Plant, n: int, rng: None | int | np.random.Generator = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-weighted uniform sample of the plant surface.

    Args:
        plant: the plant.
        n: number of points (>= 1).
        rng: seed or generator for the sample.

    Returns:
        points (n, 6) float32 (xyz metres, rgb 0..1 interpolated from the vertex colours), labels (n,) int64,
        instance (n,) int64.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    rng = np.random.default_rng(rng)
    v = plant.vertices.astype(np.float64)
    tri = v[plant.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise ValueError("plant has no surface area to sample")
    cdf = np.cumsum(area)
    face = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(area) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], -1)
    fv = plant.faces[face]
    xyz = np.einsum("nk,nkd->nd", w, v[fv])
    rgb = np.einsum("nk,nkd->nd", w, plant.vertex_colors[fv].astype(np.float64)) / 255.0
    points = np.concatenate([xyz, rgb], 1).astype(np.float32)
    return points, plant.face_label[face].astype(np.int64), plant.face_instance[face].astype(np.int64)


# ------------------------------------------------------------------------------------------- export / load


def _head_to_json(h: Head) -> dict:
    return {
        "id": int(h.id),
        "stage": h.stage,
        "harvestable": bool(h.harvestable),
        "picking_point": [float(x) for x in h.picking_point],
        "axis": [float(x) for x in h.axis],
        "fruit_ball_diameter_m": float(h.fruit_ball_diameter_m),
        "fruit_ball_height_m": float(h.fruit_ball_height_m),
        "neck_diameter_m": float(h.neck_diameter_m),
        "tuft_spread_m": float(h.tuft_spread_m),
        "floret_length_m": float(h.floret_length_m),
        "ball_center": [float(x) for x in h.ball_center],
    }


def export_plant(plant: Plant, directory: PathLike, n_points: int = 20000) -> dict[str, Path]:
    """Write the plant's files (see the module docstring) into `directory` (created if needed).

    Args:
        plant: the plant.
        directory: output folder.
        n_points: points in the labelled surface sample (`plant_labelled.ply`, `plant.txt`).

    Returns:
        {file kind: path} of everything written.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    part = plant.face_part if plant.face_part is not None else np.full(len(plant.faces), 255, np.uint8)
    for label, name in enumerate(CLASS_NAMES):
        fmask = plant.face_label == label
        faces = plant.faces[fmask]
        if len(faces):
            lo, hi = int(faces.min()), int(faces.max()) + 1
        else:
            lo = hi = 0
        verts = plant.vertices[lo:hi]
        cols = plant.vertex_colors[lo:hi]
        p = out / f"{name}.ply"
        _write_ply(
            p,
            {"x": verts[:, 0].astype(np.float32), "y": verts[:, 1].astype(np.float32),
             "z": verts[:, 2].astype(np.float32), "red": cols[:, 0].astype(np.uint8),
             "green": cols[:, 1].astype(np.uint8), "blue": cols[:, 2].astype(np.uint8)},
            (faces - lo).astype(np.int32),
            {"label": np.full(len(faces), label, np.uint8),
             "instance": plant.face_instance[fmask].astype(np.int32),
             "part": part[fmask].astype(np.uint8)},
        )  # fmt: skip
        written[name] = p
    meta = {
        "seed": int(plant.seed),
        "height_m": float(plant.height_m),
        "classes": list(CLASS_NAMES),
        "heads": [_head_to_json(h) for h in plant.heads],
        "colliders": [
            {"kind": c.kind, "organ": int(c.organ), "head": int(c.head), "pos": [float(x) for x in c.pos],
             "quat": [float(x) for x in c.quat], "size": [float(x) for x in c.size]}
            for c in plant.colliders
        ],  # fmt: skip
        "config": plant.config.to_dict() if hasattr(plant.config, "to_dict") else None,
        "files": {"meshes": [f"{n}.ply" for n in CLASS_NAMES], "labelled_sample": "plant_labelled.ply",
                  "txt_sample": "plant.txt"},
        "counts": {"vertices": int(len(plant.vertices)), "faces": int(len(plant.faces))},
    }  # fmt: skip
    p = out / "plant.json"
    p.write_text(json.dumps(meta, indent=1))
    written["json"] = p
    pts, lab, inst = sample_surface(plant, n_points, rng=max(plant.seed, 0))
    rgb8 = np.clip(np.rint(pts[:, 3:] * 255), 0, 255).astype(np.uint8)
    p = out / "plant_labelled.ply"
    _write_ply(
        p,
        {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "red": rgb8[:, 0], "green": rgb8[:, 1],
         "blue": rgb8[:, 2], "label": lab.astype(np.int32), "instance": inst.astype(np.int32)},
    )  # fmt: skip
    written["labelled_ply"] = p
    p = out / "plant.txt"
    rows = np.concatenate([pts[:, :3].astype(np.float64), rgb8.astype(np.float64)], 1)
    np.savetxt(p, rows, fmt=["%.6f", "%.6f", "%.6f", "%d", "%d", "%d"])
    written["txt"] = p
    return written


def load_plant(directory: PathLike) -> Plant:
    """Read a folder written by `export_plant` back into a `Plant` (arrays and heads identical).

    Raises:
        FileNotFoundError: the folder, plant.json or an organ PLY is missing.
        ValueError: a file is corrupt or inconsistent.
    """
    d = Path(directory)
    jp, meta = _read_plant_json(d)
    vs, fs, labels, insts, parts, cols = [], [], [], [], [], []
    offset = 0
    for label, name in enumerate(CLASS_NAMES):
        verts, colors, faces, inst, part = _read_organ_ply(d / f"{name}.ply")
        vs.append(verts)
        cols.append(colors)
        fs.append(faces + offset)
        labels.append(np.full(len(faces), label, np.int8))
        insts.append(inst)
        parts.append(part)
        offset += len(verts)
    part = np.concatenate(parts)
    heads = []
    for i, h in enumerate(meta["heads"]):
        try:
            heads.append(_head_from_json(h))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{jp}: head {i} is malformed ({exc})") from None
    colliders = [
        Collider(c["kind"], int(c["organ"]), int(c["head"]), np.asarray(c["pos"], float),
                 np.asarray(c["quat"], float), np.asarray(c["size"], float))
        for c in meta.get("colliders", [])
    ]  # fmt: skip
    config = None
    if meta.get("config"):
        try:
            config = PlantConfig.from_dict(meta["config"])
        except (TypeError, ValueError) as exc:
            warnings.warn(f"{jp}: config not restored ({exc})", stacklevel=2)
    return Plant(
        seed=int(meta["seed"]),
        height_m=float(meta["height_m"]),
        vertices=np.concatenate(vs),
        faces=np.concatenate(fs).astype(np.int32),
        face_label=np.concatenate(labels),
        face_instance=np.concatenate(insts),
        vertex_colors=np.concatenate(cols),
        heads=heads,
        colliders=colliders,
        config=config,
        face_part=None if np.any(part == 255) else part.astype(np.int8),
    )


# ------------------------------------------------------------------------------------------- user files


def _read_plant_json(d: Path) -> tuple[Path, dict]:
    """The path and content of `d`/plant.json (FileNotFoundError, or ValueError when corrupt or a key of
    seed, height_m, heads is missing)."""
    if not d.is_dir():
        raise FileNotFoundError(f"plant folder not found: {d}")
    jp = d / "plant.json"
    if not jp.is_file():
        raise FileNotFoundError(f"plant.json not found in {d} (write it with export_plant)")
    try:
        meta = json.loads(jp.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{jp}: corrupt JSON ({exc})") from None
    for key in ("seed", "height_m", "heads"):
        if key not in meta:
            raise ValueError(f"{jp}: missing key {key!r}")
    return jp, meta


def _read_organ_ply(p: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One organ mesh of `export_plant`: vertices (V, 3) float32, colours (V, 3) uint8, faces (F, 3) int32,
    face instances (F,) int32 (-1: none) and face parts (F,) int16 (255: not recorded)."""
    if not p.is_file():
        raise FileNotFoundError(f"organ mesh not found: {p}")
    ply = read_ply(p)
    if "vertex" not in ply or "face" not in ply:
        raise ValueError(f"{p}: needs 'vertex' and 'face' elements")
    vx = ply["vertex"]
    fx = ply["face"]
    try:
        verts = np.stack([vx["x"], vx["y"], vx["z"]], 1).astype(np.float32)
        colors = np.stack([vx["red"], vx["green"], vx["blue"]], 1).astype(np.uint8)
        faces = np.asarray(fx["vertex_indices"]).astype(np.int32).reshape(-1, 3)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{p}: missing or malformed property ({exc})") from None
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise ValueError(f"{p}: face index out of range (0..{len(verts) - 1})")
    inst = fx.get("instance", np.full(len(faces), -1)).astype(np.int32)
    part = fx.get("part", np.full(len(faces), 255)).astype(np.int16)
    return verts, colors, faces, inst, part


def _head_from_json(h: dict) -> Head:
    """A `Head` from its plant.json record (KeyError, TypeError or ValueError when malformed)."""
    pick = np.asarray(h["picking_point"], dtype=np.float64)
    axis = np.asarray(h["axis"], dtype=np.float64)
    centre = h.get("ball_center")
    if centre is None:
        centre = pick - axis * float(h["fruit_ball_height_m"]) / 2
    return Head(
        id=int(h["id"]), stage=str(h["stage"]), harvestable=bool(h["harvestable"]),
        picking_point=pick, axis=axis, ball_center=np.asarray(centre, dtype=np.float64),
        fruit_ball_diameter_m=float(h["fruit_ball_diameter_m"]),
        fruit_ball_height_m=float(h["fruit_ball_height_m"]),
        neck_diameter_m=float(h["neck_diameter_m"]), tuft_spread_m=float(h["tuft_spread_m"]),
        floret_length_m=float(h["floret_length_m"]),
    )  # fmt: skip


def _check_file(path: PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"file not found: {p}")
    if not p.is_file():
        raise ValueError(f"{p}: not a regular file")
    if p.stat().st_size == 0:
        raise ValueError(f"{p}: file is empty")
    return p


def load_cloud(path: PathLike) -> LoadedCloud:
    """Read a point cloud (PLY, PCD, text `.txt` / `.xyz` / `.csv` / `.pts`, dataset `.npz`) with the one
    reader every command uses (`perception.cloud_io.read_cloud_file`); see the module docstring.

    A colourless file gets grey (a warning says so); the read's notes (an ambiguous colour range) are warned
    too.

    Raises:
        FileNotFoundError: no such file.
        ValueError: empty, corrupt, truncated, wrongly shaped, non-finite or millimetre file (the message
            names the file and the problem; see `perception.validate`).
    """
    cloud = read_cloud_file(path)
    p = cloud.path
    for note in cloud.notes:
        warnings.warn(note, stacklevel=2)
    if cloud.rgb is None:
        warnings.warn(f"{p}: no colour properties; using grey", stacklevel=2)
    points = check_points(cloud.points(), str(p)).astype(np.float32)
    labels = cloud.labels
    if labels is not None and (labels.min() < -1 or labels.max() >= 255):
        raise ValueError(f"{p}: label values {labels.min()}..{labels.max()} out of range")
    if labels is not None and labels.max() >= NUM_CLASSES:
        warnings.warn(
            f"{p}: labels above {NUM_CLASSES - 1} (not this project's classes {CLASS_NAMES})", stacklevel=2
        )
    return LoadedCloud(points=points, labels=labels, instance=cloud.instance, path=p)


def load_mesh(path: PathLike) -> LoadedMesh:
    """Read a triangle mesh (OBJ, PLY, STL); polygons are fan-triangulated.

    Per-face labels come from a PLY face property `label`/`class`, or, for OBJ files with several objects or
    groups, from part names equal to a class name ("filament", "fruit_ball", "leaf", "stem").

    Raises:
        FileNotFoundError: no such file.
        ValueError: unsupported, empty or corrupt file.
    """
    p = _check_file(path)
    suffix = p.suffix.lower()
    if suffix == ".ply":
        ply = read_ply(p)
        vx, fx = ply.get("vertex"), ply.get("face")
        if vx is None or not all(k in vx for k in ("x", "y", "z")):
            raise ValueError(f"{p}: PLY needs a vertex element with x, y, z")
        if fx is None:
            raise ValueError(f"{p}: PLY has no 'face' element (is it a point cloud? use load_cloud)")
        iname = next((k for k in ("vertex_indices", "vertex_index") if k in fx), None)
        if iname is None:
            raise ValueError(f"{p}: PLY faces need a 'vertex_indices' list")
        verts = np.stack([vx["x"], vx["y"], vx["z"]], 1).astype(np.float32)
        try:
            faces, src = _triangulate(fx[iname])
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
        lname = next((k for k in LABEL_NAMES if k in fx), None)
        labels = int_column(fx[lname], p, lname)[src] if lname else None
        colors = None
        if all(k in vx for k in ("red", "green", "blue")):
            rgb = np.stack([vx["red"], vx["green"], vx["blue"]], 1)
            colors = (
                rgb.astype(np.uint8)
                if rgb.dtype == np.uint8
                else np.rint(colour_scale(rgb, str(p))[0] * 255).astype(np.uint8)
            )
    elif suffix in (".obj", ".stl"):
        import trimesh  # heavy: only for OBJ / STL meshes

        try:
            loaded = trimesh.load(p, process=False, force=None)
        except Exception as exc:  # trimesh raises many types for bad files
            raise ValueError(f"{p}: could not parse {suffix} file ({type(exc).__name__}: {exc})") from None
        geoms = list(loaded.geometry.items()) if isinstance(loaded, trimesh.Scene) else [("", loaded)]
        geoms = [(n, g) for n, g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if not geoms:
            raise ValueError(f"{p}: no triangles found")
        vlist, flist, llist, clist = [], [], [], []
        offset = 0
        named = all(n in CLASS_NAMES for n, _ in geoms) and len(geoms) > 1
        for n, g in geoms:
            vlist.append(np.asarray(g.vertices, np.float32))
            flist.append(np.asarray(g.faces, np.int64) + offset)
            if named:
                llist.append(np.full(len(g.faces), CLASS_NAMES.index(n), np.int64))
            vc = getattr(g.visual, "vertex_colors", None) if g.visual.kind == "vertex" else None
            clist.append(None if vc is None else np.asarray(vc)[:, :3].astype(np.uint8))
            offset += len(g.vertices)
        verts, faces = np.concatenate(vlist), np.concatenate(flist)
        labels = np.concatenate(llist) if named else None
        colors = np.concatenate(clist) if all(c is not None for c in clist) else None
    else:
        raise ValueError(f"{p}: unsupported mesh format {suffix!r} (use .obj, .ply or .stl)")
    if len(faces) == 0 or len(verts) == 0:
        raise ValueError(f"{p}: mesh has no faces")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise ValueError(f"{p}: face index out of range (0..{len(verts) - 1})")
    if not np.all(np.isfinite(verts)):
        raise ValueError(f"{p}: vertices contain NaN or infinity")
    return LoadedMesh(
        vertices=verts, faces=faces.astype(np.int32), face_label=labels, vertex_colors=colors, path=p
    )
