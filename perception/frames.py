"""Frames of the clouds: the z-up convention, turning a file of another up axis onto it, camera poses.

Every cloud, mesh and pose of this project is z-up (against gravity), metres; camera poses are
camera-to-world in the OpenCV convention (x right, y down, z forward). Pure numpy (+ scipy).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

__all__ = [
    "UP_AXES", "estimate_camera_centre", "lattice_sample", "lattice_score", "look_at", "rotate_points",
    "up_rotation",
]  # fmt: skip


UP_AXES: dict[str, tuple[float, float, float]] = {
    "z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0), "y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
    "x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
}  # fmt: skip
"""A cloud file's up direction (against gravity) -> that axis in the file's frame."""


def up_rotation(up: str) -> np.ndarray:
    """(3, 3) rotation (det +1) taking a cloud whose up direction is the axis `up` (`UP_AXES`) into the
    project's z-up frame: ``xyz_z_up = xyz @ R.T``."""
    if up not in UP_AXES:
        raise ValueError(f"up axis must be one of {', '.join(UP_AXES)} (--up also takes auto), got {up!r}")
    if up == "z":
        return np.eye(3)
    if up == "-z":
        return np.diag([1.0, -1.0, -1.0])  # a half turn about x

    rot, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [UP_AXES[up]])
    return np.round(rot.as_matrix())  # a signed permutation: exact, so a turned cloud keeps its bits


def rotate_points(points: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """`points` (M, 3+) with xyz turned by `rot` (3, 3); the other columns (rgb) unchanged."""
    out = np.array(points, copy=True)
    out[:, :3] = (np.asarray(points[:, :3], np.float64) @ rot.T).astype(out.dtype)
    return out


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world (4, 4) pose in the OpenCV convention (x right, y down, z forward) looking at target."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight up/down
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, position
    return pose


def lattice_score(xyz: np.ndarray, centre: np.ndarray) -> float:
    """How far `centre` is from being the centre of the depth camera that captured `xyz`, 0..1.

    A single-view depth cloud is one point per pixel, back-projected from the camera centre, with its depth
    noise along the rays: seen from that centre its points lie on the pixel lattice, so no two of them come
    closer in the image plane than a pixel pitch. The score is the share of points whose nearest image-plane
    neighbour is closer than half the median neighbour distance: 0 from the capturing centre, rising within
    centimetres of it (on our rendered and ray-cast views: about 0.01 at 1 cm, a few hundredths at 5 cm)
    to about 0.25 far from it. A centre behind any point scores 1.

    Args:
        xyz: (M, 3) points, metres (M >= 3).
        centre: (3,) candidate camera centre, same frame.
    """

    rel = np.asarray(xyz, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    fwd = rel.mean(axis=0)
    fwd /= max(np.linalg.norm(fwd), 1e-12)
    side = np.cross(fwd, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0])
    depth = rel @ fwd
    if len(rel) < 3 or np.any(depth <= 0.02):
        return 1.0
    image = np.column_stack([rel @ side, rel @ np.cross(fwd, side)]) / depth[:, None]
    gap = cKDTree(image).query(image, k=2)[0][:, 1]
    return float(np.mean(gap < 0.5 * np.median(gap)))


def _sphere_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1.0 - 2.0 * i / n), np.pi * (1.0 + 5.0**0.5) * i
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])


def lattice_sample(xyz: np.ndarray, max_points: int, region_points: int = 10000, seed: int = 0) -> np.ndarray:
    """The points `lattice_score` is computed on: `xyz` (M, 3) itself when M <= `max_points`; else a uniform
    random `max_points` of one region of it, the `region_points` points nearest (3-D) the point nearest
    the cloud's mean (the whole cloud when M <= `region_points`, or `region_points` <= 0).

    The score looks at each point's nearest neighbour in the image plane, and tells the capturing centre
    best while a sampled point's nearest sampled neighbour is a pixel or two away. A uniform sample of a
    dense view (a 1280 x 720 camera at 0.3-0.5 m sees 20 000-65 000 plant points; a field-row scan far
    more) leaves its points several pixels apart at random, and such gaps look alike from every centre; a
    region keeps the sample's density while its depths still vary. (Patches of a few hundred neighbours
    keep the density too, but each is one smooth surface, whose lattice stays regular from any centre.)"""
    n = len(xyz)
    if n <= max_points:
        return xyz
    rng = np.random.default_rng(seed)
    if 0 < region_points < n:
        mid = xyz[np.argmin(((xyz - xyz.mean(axis=0)) ** 2).sum(axis=1))]
        xyz = xyz[np.sort(cKDTree(xyz).query(mid, k=region_points)[1])]
    return xyz[rng.choice(len(xyz), max_points, replace=False)] if len(xyz) > max_points else xyz


def estimate_camera_centre(
    xyz: np.ndarray,
    max_points: int = 3000,
    distances_m: tuple[float, ...] = (0.4, 0.6, 0.85, 1.2, 1.7),
    directions: int = 300,
    starts: int = 6,
    max_score: float = 0.03,
    seed: int = 0,
    max_evals: int = 150,
    progress: Callable[[int, int], None] | None = None,
    region_points: int = 10000,
    fine_points: int = 12000,
    fine_fraction: float = 0.3,
    fine_starts: int = 2,
) -> tuple[np.ndarray | None, float]:
    """The camera centre of a single-view depth cloud from its pixel lattice (`lattice_score`), or None.

    The origin is tried first (a cloud in its camera's own frame, as depth-camera SDKs export them, is
    done at once); otherwise candidates on spheres of `distances_m` around the cloud (`directions` each)
    are scored on a random subset of `max_points` points, and the `starts` best refined by Nelder-Mead
    (scipy, at most `max_evals` scores each). A cloud that is no
    single depth view (fused, photogrammetry, resampled) has no lattice: then no centre scores at most
    `max_score` and None is returned. `max_score` was set on development clouds
    (`bench/camera_estimate.py`, seeds 42000-43200, never a test set): 40 single views of training-like
    plants scored 0-0.024 at their estimates (median 1.8 cm from the true centre, the worst 29 cm), 30
    fused three-camera, dense 12-view and primitives clouds 0.08-0.15. The picking rule needs little more:
    it uses the direction from a head to the camera. The search takes seconds (6.4 s of CPU per dev cloud
    with two running at once); coarser ones lost estimates there (`bench/camera_estimate.py --directions 75
    --starts 3 --max-evals 100`: 34 of 40 found, 2.0 s; 100 / 4 / 120: 37 of 40, 2.8 s), so it keeps its
    size.

    A dense view (more than `region_points` points: a 1280 x 720 camera at 0.3-0.5 m, a field-row scan) is
    searched on `lattice_sample`'s region of it and then judged on a fine sample: a uniform `fine_fraction`
    of the cloud (at most `fine_points`, from a region of `fine_points / fine_fraction` points past that),
    on which the `fine_starts` best centres are refined again and the best one's score decides. A uniform
    3000 of such a view had lost the lattice (`bench/camera_estimate.py --region-points 0`); the region
    alone finds a centre but can settle far off with a score of 0 (a compact region has little parallax),
    which the fine sample refuses. On the dense development sets (20 clouds each; seeds 53100, 43500,
    43000; never a test set) this finds 19, 20 and 20 centres, median 2.1, 3.0 and 2.0 cm off (at most
    12 cm), where the uniform sample found 9, 14 and 20 (`docs/results/camera_estimate_dev.json` and
    `camera_estimate_dev_uniform.json`); fused three-camera and dense 12-view dev clouds are still refused
    (scores 0.088-0.180). Clouds of at most `region_points` points are searched as before, to the bit.

    `progress(done, total)` is called as the search goes (the candidates, then each refinement), for a
    progress bar.

    Returns:
        (centre (3,) or None, its score).
    """
    from scipy.optimize import minimize  # heavy (0.6 s to import): only the camera-centre search

    xyz = np.asarray(xyz, dtype=np.float64)
    pts = lattice_sample(xyz, max_points, region_points, seed)
    dense = 0 < region_points < len(xyz)
    fine = pts
    if dense:  # the final score on a uniform `fine_fraction` of the cloud (of a region, past `fine_points`)
        n_fine = min(fine_points, max(max_points, round(fine_fraction * len(xyz))))
        fine = lattice_sample(xyz, n_fine, round(fine_points / fine_fraction), seed + 1)
    origin = lattice_score(fine, np.zeros(3))
    if origin <= min(max_score, 0.01):  # a camera-frame export (depth-camera SDKs write them): camera at 0
        return np.zeros(3), origin
    mid = pts.mean(axis=0)
    steps = len(distances_m) + starts + (fine_starts if dense else 0)
    cands: list[np.ndarray] = []
    found: list[float] = []
    for k, r in enumerate(distances_m):
        sphere = [mid + r * v for v in _sphere_directions(directions)]
        cands += sphere
        found += [lattice_score(pts, c) for c in sphere]
        if progress is not None:
            progress(k + 1, steps)
    scores = np.array(found)

    def refine(sample: np.ndarray, start: np.ndarray) -> tuple[float, np.ndarray]:
        simplex = start + np.vstack([np.zeros(3), 0.08 * np.eye(3)])
        options = {"xatol": 1e-3, "fatol": 1e-4, "maxfev": max_evals, "initial_simplex": simplex}
        res = minimize(lambda c: lattice_score(sample, c), start, method="Nelder-Mead", options=options)
        return float(res.fun), np.asarray(res.x, dtype=np.float64)

    refined: list[tuple[float, np.ndarray]] = []
    for k, i in enumerate(np.argsort(scores, kind="stable")[:starts]):
        refined.append(refine(pts, cands[i]))
        if progress is not None:
            progress(len(distances_m) + k + 1, steps)
    best = min(refined, key=lambda r: r[0], default=(float("inf"), mid))
    if dense:  # the region's best centres refined, and judged, on the fine sample
        best = (float("inf"), mid)
        for k, (_, start) in enumerate(sorted(refined, key=lambda r: r[0])[:fine_starts]):
            res = refine(fine, start)
            if res[0] < best[0]:
                best = res
            if progress is not None:
                progress(len(distances_m) + starts + k + 1, steps)
    score, centre = best
    return (centre if score <= max_score else None), score
