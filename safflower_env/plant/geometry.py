"""Vectorised mesh primitives for the plant generator: tubes along paths, frames, Bezier curves, quaternions.

Pure numpy. Positions are metres; faces are counter-clockwise seen from outside (outward normals).
"""

from __future__ import annotations

import numpy as np


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Unit vectors along `axis` (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def perpendicular(t: np.ndarray) -> np.ndarray:
    """(..., 3) unit vectors perpendicular to the unit vectors `t` (deterministic choice)."""
    ref = np.zeros_like(t)
    use_x = np.abs(t[..., 0]) < 0.9
    ref[..., 0] = use_x
    ref[..., 1] = ~use_x
    return normalize(np.cross(t, ref))


def frame_from_axis(axis: np.ndarray) -> np.ndarray:
    """3x3 rotation whose columns (e1, e2, axis) form a right-handed frame with the given unit z axis."""
    z = normalize(np.asarray(axis, dtype=np.float64))
    x = perpendicular(z)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a 3x3 rotation matrix."""
    m = np.asarray(r, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def shortest_quat_z_to(axis: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of the shortest rotation taking +z onto `axis` (any length > 0)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / max(np.linalg.norm(a), 1e-12)
    c = a[2]
    if c < -1.0 + 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, -a[1], a[0], 0.0])
    return q / np.linalg.norm(q)


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """(4,) quaternion (w, x, y, z) rotating the local +z axis onto unit `direction`."""
    return quat_from_matrix(frame_from_axis(direction))


def bezier(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) points of the quadratic Bezier curve p0 -> p2 with control point p1."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t**2 * p2


def path_frames(paths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangents, normals and binormals (each (B, P, 3)) along paths (B, P, 3), by parallel transport."""
    d = np.diff(paths, axis=1)
    t = np.empty_like(paths)
    t[:, 0] = d[:, 0]
    t[:, -1] = d[:, -1]
    t[:, 1:-1] = normalize(d[:, :-1]) + normalize(d[:, 1:])
    t = normalize(t)
    n = np.empty_like(paths)
    n[:, 0] = perpendicular(t[:, 0])
    for i in range(1, paths.shape[1]):
        prev = n[:, i - 1]
        cur = prev - np.sum(prev * t[:, i], axis=-1, keepdims=True) * t[:, i]
        bad = np.linalg.norm(cur, axis=-1) < 1e-6
        if np.any(bad):
            cur[bad] = perpendicular(t[bad, i])
        n[:, i] = normalize(cur)
    b = np.cross(t, n)
    return t, n, b


def tube_faces(n_tubes: int, rings: int, sides: int) -> np.ndarray:
    """(n_tubes * (rings-1) * sides * 2, 3) int faces of `n_tubes` open tubes laid out ring-major."""
    i = np.arange(rings - 1)[:, None]
    k = np.arange(sides)[None, :]
    a = i * sides + k
    b = i * sides + (k + 1) % sides
    c = a + sides
    d = b + sides
    one = np.stack([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], axis=2).reshape(-1, 3)
    offsets = (np.arange(n_tubes) * rings * sides)[:, None, None]
    return (one[None] + offsets).reshape(-1, 3)


def tubes(paths: np.ndarray, radii: np.ndarray, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """Open tubes swept along paths.

    Args:
        paths: (B, P, 3) centreline points, metres.
        radii: (B, P) tube radius at each point, metres.
        sides: polygon sides of the cross-section.

    Returns:
        vertices (B*P*sides, 3) float64 (tube b, ring p, side k at index (b*P + p)*sides + k) and
        faces (B*(P-1)*sides*2, 3) int64 with outward normals.
    """
    paths = np.asarray(paths, dtype=np.float64)
    if paths.ndim == 2:
        paths = paths[None]
        radii = np.asarray(radii)[None]
    n_tubes, rings = paths.shape[:2]
    _, n, b = path_frames(paths)
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(ang)[:, None] * n[:, :, None, :] + np.sin(ang)[:, None] * b[:, :, None, :]
    verts = paths[:, :, None, :] + radii[:, :, None, None] * ring
    return verts.reshape(-1, 3), tube_faces(n_tubes, rings, sides)


def grid_faces(rows: int, cols: int) -> np.ndarray:
    """(2*(rows-1)*(cols-1), 3) faces of a rows x cols vertex grid (row-major), normal = d_row x d_col."""
    r = np.arange(rows - 1)[:, None]
    c = np.arange(cols - 1)[None, :]
    a = r * cols + c
    b = a + 1
    d = a + cols
    e = d + 1
    return np.stack([np.stack([a, d, e], -1), np.stack([a, e, b], -1)], axis=2).reshape(-1, 3)
