"""Bring a user's own reconstructed plant (a labelled mesh) into the same scenes as the procedural plants.

`plant_from_mesh(source)` reads
- one PLY with per-face `label` (and optional per-vertex `label` / `instance`, e.g. from a labelled scan),
- one OBJ whose objects/groups are named after the classes (`o stem`, `g fruit_ball_3` = head 3), or
- one file per organ: a mapping {"stem": "stem.ply", ...} or a directory holding `filament.*`, `fruit_ball.*`,
  `leaf.*`, `stem.*` (OBJ/PLY/STL),
and returns a `Plant`: flower heads are found by clustering filament + fruit-ball faces when no instance ids
are given, each head's ground truth (ball centre, axis, picking point at the top of the ball, sizes) is
measured from its faces, and primitive colliders are fitted (ellipsoids for balls, tufts and leaves, capsules
along the stem). `plant_from_arrays` does the same for in-memory arrays.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception.frames import UP_AXES, up_rotation
from perception.validate import check_labels, check_mesh
from safflower_env.labels import (
    CLASS_NAMES,
    FILAMENT,
    FRUIT_BALL,
    LEAF,
    NO_INSTANCE,
    NUM_CLASSES,
    STAGES,
    STEM,
)
from safflower_env.plant.geometry import shortest_quat_z_to
from safflower_env.plant.io import load_cloud, load_mesh
from safflower_env.plant.types import Collider, Head, Plant

PathLike = str | os.PathLike

DEFAULT_COLORS = np.array([[240, 140, 30], [70, 110, 40], [40, 100, 35], [110, 140, 60]], dtype=np.uint8)
"""RGB per class for meshes without colours: bloom filaments, bracts, leaf, stem (safflower-morphology)."""
STEM_SEGMENT_M = 0.04
"""Length of the stem pieces that each get one capsule collider, metres."""
_MESH_SUFFIXES = (".ply", ".obj", ".stl")


def _quat_from_frame(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a right-handed rotation matrix whose columns are the local axes."""
    import mujoco  # heavy: the simulator only on this path

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=np.float64).reshape(-1))
    return q


def _pca_frame(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (3,) and right-handed principal axes (3, 3) (columns, largest variance first)."""
    c = pts.mean(axis=0)
    if len(pts) < 3:
        return c, np.eye(3)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    r = vt.T
    if r.shape[1] < 3:
        return c, np.eye(3)
    if np.linalg.det(r) < 0:
        r[:, 2] = -r[:, 2]
    return c, r


def _components(points: np.ndarray, radius: float) -> np.ndarray:
    """Connected-component id per point, linking points closer than `radius` metres."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def _face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component id per face; faces sharing a vertex are connected."""
    f = len(faces)
    if f == 0:
        return np.zeros(0, dtype=np.int64)
    rows = np.repeat(np.arange(f), 3)
    graph = coo_matrix((np.ones(3 * f), (rows, faces.ravel())), shape=(f, n_vertices)).tocsr()
    adj = graph @ graph.T
    return connected_components(adj, directed=False)[1].astype(np.int64)


def _segment_heads(centroids: np.ndarray, labels: np.ndarray, link_m: float) -> np.ndarray:
    """Head id per head face (filament/fruit-ball) from spatial clustering of face centroids.

    Fruit-ball faces closer than `link_m` form one ball; each ball is a head. Filament faces join the head
    of the nearest ball face; if there are no balls, filament clusters become heads on their own.
    """
    inst = np.full(len(labels), NO_INSTANCE, dtype=np.int64)
    ball = np.flatnonzero(labels == FRUIT_BALL)
    fil = np.flatnonzero(labels == FILAMENT)
    if len(ball):
        comp = _components(centroids[ball], link_m)
        # Order heads by height (lowest first) for reproducible ids.
        order = np.argsort(
            [centroids[ball[comp == c], 2].mean() for c in range(comp.max() + 1)], kind="stable"
        )
        remap = np.empty_like(order)
        remap[order] = np.arange(len(order))
        inst[ball] = remap[comp]
        if len(fil):
            _, nearest = cKDTree(centroids[ball]).query(centroids[fil])
            inst[fil] = inst[ball][nearest]
    elif len(fil):
        comp = _components(centroids[fil], link_m)
        inst[fil] = comp
    return inst


def _vote(vertex_values: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-face majority of its three vertices' integer values (ties: the smallest value)."""
    v = vertex_values[faces]  # (F, 3)
    a, b, c = v[:, 0], v[:, 1], v[:, 2]
    out = np.minimum(np.minimum(a, b), c)
    out = np.where(a == b, a, out)
    out = np.where(a == c, a, out)
    out = np.where(b == c, b, out)
    return out


def _head_truth(
    hid: int,
    verts: np.ndarray,
    faces: np.ndarray,
    face_label: np.ndarray,
    face_inst: np.ndarray,
    stage: str,
    harvestable: bool,
) -> tuple[Head, list[Collider]]:
    """Measure one head's ground truth and fit its colliders."""
    ball_pts = verts[np.unique(faces[(face_inst == hid) & (face_label == FRUIT_BALL)])]
    fil_pts = verts[np.unique(faces[(face_inst == hid) & (face_label == FILAMENT)])]
    if len(ball_pts):
        bc = ball_pts.mean(axis=0)
    else:  # filament-only head: the tuft's lowest point stands in for the ball
        bc = fil_pts[np.argmin(fil_pts[:, 2])]
    if len(fil_pts):
        axis = fil_pts.mean(axis=0) - bc
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-6 else np.array([0.0, 0.0, 1.0])
    else:
        axis = np.array([0.0, 0.0, 1.0])
    cols = []
    if len(ball_pts):
        along = (ball_pts - bc) @ axis
        radial = np.linalg.norm((ball_pts - bc) - np.outer(along, axis), axis=1)
        top = float(along.max())
        height = max(float(along.max() - along.min()), 1e-3)
        diameter = max(2.0 * float(np.percentile(radial, 95)), 1e-3)
        near_top = along > top - 0.15 * height
        neck = float(np.clip(2.0 * np.median(radial[near_top]), 0.002, 0.012))
        cols.append(
            Collider(
                "ellipsoid",
                FRUIT_BALL,
                hid,
                bc.copy(),
                shortest_quat_z_to(axis),
                np.array([diameter / 2, diameter / 2, height / 2]),
            )
        )
    else:
        top, height, diameter, neck = 0.0, 1e-3, 1e-3, 0.0047
    pick = bc + top * axis
    spread, length = 0.0, 0.0
    if len(fil_pts):
        f_along = (fil_pts - pick) @ axis
        f_radial = np.linalg.norm((fil_pts - pick) - np.outer(f_along, axis), axis=1)
        spread = 2.0 * float(f_radial.max())
        length = max(float(f_along.max()), 1e-3)
        cols.append(
            Collider(
                "ellipsoid",
                FILAMENT,
                hid,
                pick + axis * length / 2,
                shortest_quat_z_to(axis),
                np.array([max(spread / 2, 1e-3), max(spread / 2, 1e-3), length / 2]),
            )
        )
    head = Head(
        id=hid,
        stage=stage,
        harvestable=harvestable,
        picking_point=pick,
        axis=axis,
        ball_center=bc,
        fruit_ball_diameter_m=diameter,
        fruit_ball_height_m=height,
        neck_diameter_m=neck,
        tuft_spread_m=spread,
        floret_length_m=length,
    )
    return head, cols


def _stem_colliders(pts: np.ndarray) -> list[Collider]:
    """Capsules along the stem: one per `STEM_SEGMENT_M` cell of stem vertices, fitted by PCA."""
    cols = []
    if len(pts) == 0:
        return cols
    cells = np.floor(pts / STEM_SEGMENT_M).astype(np.int64)
    _, cell_id = np.unique(cells, axis=0, return_inverse=True)
    for c in range(int(cell_id.max()) + 1):
        p = pts[cell_id.ravel() == c]
        if len(p) < 3:
            continue
        center, r = _pca_frame(p)
        local = (p - center) @ r
        half = float(np.abs(local[:, 0]).max())
        radius = max(float(np.percentile(np.linalg.norm(local[:, 1:], axis=1), 90)), 0.001)
        frame = np.stack([r[:, 1], r[:, 2], r[:, 0]], axis=1)  # capsule axis = local z = first PC
        cols.append(
            Collider(
                "capsule",
                STEM,
                -1,
                center,
                _quat_from_frame(frame),
                np.array([radius, max(half - radius, 1e-4), 0.0]),
            )
        )
    return cols


def _leaf_colliders(verts: np.ndarray, faces: np.ndarray) -> list[Collider]:
    """One PCA-fitted ellipsoid per connected leaf."""
    cols = []
    comp = _face_components(faces, len(verts))
    for c in range(int(comp.max()) + 1 if len(comp) else 0):
        p = verts[np.unique(faces[comp == c])]
        if len(p) < 3:
            continue
        center, r = _pca_frame(p)
        half = np.maximum(np.abs((p - center) @ r).max(axis=0), 0.001)
        cols.append(Collider("ellipsoid", LEAF, -1, center, _quat_from_frame(r), half))
    return cols


def plant_from_arrays(
    vertices: np.ndarray,
    faces: np.ndarray,
    face_label: np.ndarray,
    face_instance: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
    *,
    scale: float = 1.0,
    up_axis: str = "z",
    recenter: bool = True,
    stage: str = "bloom",
    harvestable: bool = True,
    head_link_m: float = 0.01,
) -> Plant:
    """Make a `Plant` from a labelled triangle mesh in memory.

    Args:
        vertices: (V, 3) vertex positions, in units of `1 / scale` metres.
        faces: (F, 3) vertex indices.
        face_label: (F,) class per face (0 filament, 1 fruit_ball, 2 leaf, 3 stem).
        face_instance: optional (F,) head id per face (>= 0 for filament/fruit-ball faces); when None, heads
            are found by clustering (fruit-ball faces within `head_link_m`, filaments join the nearest ball).
        vertex_colors: optional (V, 3) uint8 RGB; default per-class colours.
        scale: multiply coordinates by this to get metres (0.001 for millimetres).
        up_axis: the mesh's up axis, a key of `perception.frames.UP_AXES` (z, -z, y, -y, x, -x); "y"
            meshes (common in scanning tools) are turned to +z up (`up_rotation`: (x, y, z) -> (x, -z, y)).
        recenter: move the stem base to the origin (lowest stem point at z = 0, x/y at the stem's foot).
        stage: growth stage given to every head (one of `STAGES`; unknown from a mesh).
        harvestable: harvestable flag given to every head.
        head_link_m: clustering link distance for heads, metres.

    Returns:
        A `Plant` with heads (ground truth measured from the mesh) and fitted colliders; `seed` is -1.

    Raises:
        ValueError: on malformed arrays or labels outside 0..3.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    lab = np.asarray(face_label).astype(np.int64).ravel()
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    check_mesh(v * scale, f, "plant mesh", fix=f"pass scale=0.001 (scale={scale:g} given)")
    lab = check_labels(lab, len(f), "face_label")
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
    if up_axis not in UP_AXES:
        raise ValueError(f"up_axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    v = v * scale
    if up_axis != "z":  # an exact signed permutation of the axes
        v = v @ up_rotation(up_axis).T
    if recenter:
        v = _recentred(v, f, lab)
    f = f.astype(np.int32)
    inst = _head_instances(v, f, lab, face_instance, head_link_m)
    colors = _vertex_colours(v, f, lab, vertex_colors)

    heads, colliders = [], []
    n_heads = int(inst.max()) + 1 if np.any(inst >= 0) else 0
    for hid in range(n_heads):
        head, cols = _head_truth(hid, v, f, lab, inst, stage, harvestable)
        heads.append(head)
        colliders.extend(cols)
    colliders.extend(
        _stem_colliders(v[np.unique(f[lab == STEM])] if np.any(lab == STEM) else np.zeros((0, 3)))
    )
    if np.any(lab == LEAF):
        leaf_f = f[lab == LEAF]
        colliders.extend(_leaf_colliders(v, leaf_f))
    stem_z = v[np.unique(f[lab == STEM]), 2] if np.any(lab == STEM) else v[:, 2]
    return Plant(
        seed=-1,
        height_m=float(stem_z.max()),
        vertices=v.astype(np.float32),
        faces=f,
        face_label=lab.astype(np.int8),
        face_instance=inst.astype(np.int32),
        vertex_colors=colors,
        heads=heads,
        colliders=colliders,
        config=None,
    )


def _recentred(v: np.ndarray, f: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """(V, 3) vertices moved so that the stem's foot is at x = y = 0 and the lowest vertex at z = 0."""
    stem_v = v[np.unique(f[lab == STEM])] if np.any(lab == STEM) else v
    z0 = stem_v[:, 2].min()
    foot = stem_v[stem_v[:, 2] < z0 + 0.02]
    return v - np.array([foot[:, 0].mean(), foot[:, 1].mean(), v[:, 2].min()])


def _head_instances(
    v: np.ndarray, f: np.ndarray, lab: np.ndarray, face_instance: np.ndarray | None, head_link_m: float
) -> np.ndarray:
    """(F,) head id 0..K-1 per filament / fruit-ball face (NO_INSTANCE elsewhere): the given ids renumbered
    in increasing order, or heads found by clustering (`_segment_heads`) when `face_instance` is None."""
    head_faces = np.isin(lab, [FILAMENT, FRUIT_BALL])
    if face_instance is None:
        inst = np.full(len(f), NO_INSTANCE, dtype=np.int64)
        inst[head_faces] = _segment_heads(v[f].mean(axis=1)[head_faces], lab[head_faces], head_link_m)
        return inst
    inst = np.asarray(face_instance).astype(np.int64).ravel()
    if inst.shape != (len(f),):
        raise ValueError(f"face_instance must have one entry per face ({len(f)}), got shape {inst.shape}")
    if np.any(inst[head_faces] < 0):
        raise ValueError("face_instance must be >= 0 on every filament / fruit_ball face")
    inst = np.where(head_faces, inst, NO_INSTANCE)
    ids = np.unique(inst[head_faces])
    return np.where(head_faces, np.searchsorted(ids, inst), NO_INSTANCE).astype(np.int64)


def _vertex_colours(
    v: np.ndarray, f: np.ndarray, lab: np.ndarray, vertex_colors: np.ndarray | None
) -> np.ndarray:
    """(V, 3) uint8 vertex colours: the given ones (checked) or each face's class colour."""
    if vertex_colors is None:
        colors = np.zeros((len(v), 3), dtype=np.uint8)
        colors[f[:, 0]] = DEFAULT_COLORS[lab]
        colors[f[:, 1]] = DEFAULT_COLORS[lab]
        colors[f[:, 2]] = DEFAULT_COLORS[lab]
        return colors
    colors = np.asarray(vertex_colors)
    if colors.shape != (len(v), 3):
        raise ValueError(f"vertex_colors must be ({len(v)}, 3) uint8, got shape {colors.shape}")
    return colors.astype(np.uint8)


# ----------------------------------------------------------------------------------------------- files


def _read_obj_groups(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Vertices (V, 3), triangles (F, 3) and the object/group name of each face of an OBJ file."""
    verts, faces, groups = [], [], []
    current = ""
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v" and len(parts) >= 4:
                verts.append([float(x) for x in parts[1:4]])
            elif parts[0] in ("o", "g") and len(parts) > 1:
                current = parts[1]
            elif parts[0] == "f" and len(parts) >= 4:
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                for k in range(1, len(idx) - 1):  # fan triangulation
                    faces.append([idx[0], idx[k], idx[k + 1]])
                    groups.append(current)
    if not verts or not faces:
        raise ValueError(f"{path}: OBJ has no vertices or faces")
    return np.array(verts), np.array(faces, dtype=np.int64), groups


_GROUP_RE = re.compile(r"^(filament|fruit_ball|leaf|stem)(?:[_.\-](\d+))?$")


def _load_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    verts, faces, groups = _read_obj_groups(path)
    names = sorted(set(groups))
    matches = {g: _GROUP_RE.match(g) for g in names}
    bad = [g for g, m in matches.items() if m is None]
    if bad:
        raise ValueError(
            f"{path}: OBJ objects/groups {bad} are not class names; name them {CLASS_NAMES} "
            "(optionally with a head id, e.g. fruit_ball_3), or use a PLY with a face 'label'"
        )
    label = np.array([CLASS_NAMES.index(matches[g].group(1)) for g in groups], dtype=np.int64)
    has_inst = any(matches[g].group(2) is not None for g in names)
    inst = None
    if has_inst:
        inst = np.array([int(matches[g].group(2) or -1) for g in groups], dtype=np.int64)
    return verts, faces, label, inst


def _load_one(
    path: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """vertices, faces, face labels (or None), face instances (or None), vertex colours (or None)."""

    if path.suffix.lower() == ".obj":
        v, f, lab, inst = _load_obj(path)
        return v, f, lab, inst, None
    mesh = load_mesh(path)
    lab, inst = mesh.face_label, None
    if path.suffix.lower() == ".ply":
        with warnings.catch_warnings():  # only the scalar properties are used, not the colours
            warnings.simplefilter("ignore", UserWarning)
            cloud = load_cloud(path)  # the vertex element with its scalar properties
        if len(cloud.points) == len(mesh.vertices):
            if lab is None and cloud.labels is not None:
                lab = _vote(np.asarray(cloud.labels, dtype=np.int64), mesh.faces)
            if cloud.instance is not None:
                inst = _vote(np.asarray(cloud.instance, dtype=np.int64), mesh.faces)
    return mesh.vertices, mesh.faces, lab, inst, mesh.vertex_colors


def _organ_files(source: Mapping[str | int, PathLike] | Path) -> dict[int, Path]:
    if isinstance(source, Path):
        found = {}
        for i, name in enumerate(CLASS_NAMES):
            for suffix in _MESH_SUFFIXES:
                if (source / f"{name}{suffix}").is_file():
                    found[i] = source / f"{name}{suffix}"
                    break
        if not found:
            raise ValueError(f"{source}: no organ files named {', '.join(n + '.ply' for n in CLASS_NAMES)}")
        return found
    out = {}
    for key, p in source.items():
        cls = CLASS_NAMES.index(key) if isinstance(key, str) and key in CLASS_NAMES else key
        if not isinstance(cls, int) or not 0 <= cls < NUM_CLASSES:
            raise ValueError(
                f"organ key {key!r} is not a class name {CLASS_NAMES} or id 0..{NUM_CLASSES - 1}"
            )
        out[cls] = Path(p)
    return out


def plant_from_mesh(
    source: PathLike | Mapping[str | int, PathLike] | Sequence[PathLike],
    *,
    scale: float = 1.0,
    up_axis: str = "z",
    recenter: bool = True,
    stage: str = "bloom",
    harvestable: bool = True,
    head_link_m: float = 0.01,
) -> Plant:
    """Load a user's labelled plant mesh as a `Plant` for `build_scene`.

    Args:
        source: a labelled PLY/OBJ file; a directory with one file per organ (`stem.ply`, `leaf.obj`, ...);
            a mapping {class name or id: file}; or a sequence of files named after the classes.
        scale, up_axis, recenter, stage, harvestable, head_link_m: see `plant_from_arrays`.

    Returns:
        The `Plant` (labels from the file(s), heads found by instance ids or clustering, fitted colliders).

    Raises:
        FileNotFoundError: a file does not exist.
        ValueError: the file carries no organ labels, or labels are not this project's classes.
    """
    kwargs = dict(
        scale=scale,
        up_axis=up_axis,
        recenter=recenter,
        stage=stage,
        harvestable=harvestable,
        head_link_m=head_link_m,
    )
    if isinstance(source, (str, os.PathLike)) and not Path(source).is_dir():
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"plant mesh {path} does not exist")
        v, f, lab, inst, col = _load_one(path)
        if lab is None:
            raise ValueError(
                f"{path}: no organ labels found; give the PLY a face or vertex 'label' property (0 filament, "
                "1 fruit_ball, 2 leaf, 3 stem), name OBJ groups after the classes, or pass one file per organ"
            )
        return plant_from_arrays(v, f, lab, inst, col, **kwargs)  # type: ignore[arg-type]
    if isinstance(source, (str, os.PathLike)):
        files = _organ_files(Path(source))
    elif isinstance(source, Mapping):
        files = _organ_files(source)
    else:
        files = _organ_files({Path(p).stem: p for p in source})
    verts, faces, labels, insts, cols = [], [], [], [], []
    offset = 0
    any_inst = False
    for cls, path in sorted(files.items()):
        if not path.is_file():
            raise FileNotFoundError(f"organ file {path} ({CLASS_NAMES[cls]}) does not exist")
        v, f, _, inst, col = _load_one(path)
        verts.append(v)
        faces.append(f + offset)
        labels.append(np.full(len(f), cls, dtype=np.int64))
        insts.append(inst)
        any_inst |= inst is not None
        cols.append(col)
        offset += len(v)
    inst_all = None
    if any_inst:
        inst_all = np.concatenate(
            [i if i is not None else np.full(len(f), NO_INSTANCE) for i, f in zip(insts, faces)]
        )
        head = np.isin(np.concatenate(labels), [FILAMENT, FRUIT_BALL])
        if np.any(inst_all[head] < 0):
            inst_all = None  # partial instance info: cluster instead
    colors = np.concatenate(cols) if all(c is not None for c in cols) else None
    return plant_from_arrays(
        np.concatenate(verts), np.concatenate(faces), np.concatenate(labels), inst_all, colors, **kwargs
    )  # type: ignore[arg-type]
