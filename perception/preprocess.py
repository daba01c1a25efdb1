"""The paper's point-cloud preprocessing (PointSafNet, Agronomy 2025, section 2.2), numpy + Open3D.

Three steps, the same for rendered clouds and for a user's reconstructed cloud
(`safflower_env.plant.load_cloud(path).points`):

1. Random down-sampling: keep a random `downsample_fraction` of the points, at most `max_points`
   (the paper subsamples 1-2 million point photogrammetry clouds the same way).
2. Radius outlier removal (Open3D `remove_radius_outlier`): drop points with fewer than `min_neighbors`
   other points within `radius_m`. The survivors are the dense cleaned cloud (`kept_index`) that the picking
   rule works on.
3. Sampling to the network's `num_points` (1024 in the paper): farthest-point sampling (fpsample) or uniform
   random sampling. When fewer than `num_points` points survive, all of them are taken once and the rest
   is drawn uniformly with replacement (so some points repeat).

No MuJoCo import here: perception works without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

import fpsample
import numpy as np
from scipy.spatial import cKDTree

from perception.validate import check_flag, check_labels, check_number, check_points

__all__ = [
    "POINT_STATUS",
    "PreprocessConfig",
    "Preprocessed",
    "ground_plane_mask",
    "preprocess",
    "radius_outlier_mask",
]

POINT_STATUS: tuple[str, ...] = ("kept", "outlier", "ground", "not_sampled")
"""What preprocessing did with each input row (`Preprocessed.status` holds the index): kept (in the cleaned
cloud), dropped by the radius outlier filter, dropped as ground (`remove_ground`), or left out by the random
down-sampling (`downsample_fraction`, `max_points`)."""

Sampling = Literal["fps", "random"]


@dataclass(frozen=True)
class PreprocessConfig:
    """Parameters of the preprocessing; the defaults suit rendered clouds of one plant.

    Attributes:
        downsample_fraction: fraction of the input kept by random down-sampling, in (0, 1].
        max_points: cap on the points kept by down-sampling (None: no cap); bounds the outlier filter's cost.
        radius_m: radius of the outlier filter's neighbourhood, metres.
        min_neighbors: minimum number of other points within `radius_m` to keep a point (0 disables the
            filter). Defaults 0.015 m / 3, measured on single-camera rendered clouds (0.5-1 m, realistic
            noise): they remove 86 % of the points lying > 1.5 cm off the true surface (flying pixels) and
            2.8 % of the others (0.3 % without noise); 0.01 m / 4 removes 98 % / 12.5 % (thin stems,
            already fragmented by stereo dropout, suffer most).
        num_points: N, the number of points given to the network.
        sampling: "fps" (farthest-point sampling, fpsample) or "random".
        remove_ground: drop the ground of a scan (`ground_plane_mask`: the floor or table a reconstructed
            plant stands on) before the outlier filter; the env's clouds have none (off by default).
        ground_distance_m: points within this distance of the ground plane, or below it, are dropped,
            metres (0.001-0.1).
        ground_min_fraction: the plane must hold at least this share of the points to count as ground
            (0-1).
        ground_max_tilt_deg: and be within this angle of horizontal (the z-up frame), degrees (0-45).
    """

    downsample_fraction: float = 1.0
    max_points: int | None = 60_000
    radius_m: float = 0.015
    min_neighbors: int = 3
    num_points: int = 1024
    sampling: Sampling = "fps"
    remove_ground: bool = False
    ground_distance_m: float = 0.01
    ground_min_fraction: float = 0.1
    ground_max_tilt_deg: float = 20.0

    def __post_init__(self) -> None:
        f = self.downsample_fraction
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0.0 < f <= 1.0):
            raise ValueError(f"PreprocessConfig.downsample_fraction must be in (0, 1], got {f!r}")
        if self.max_points is not None and not _is_int(self.max_points, 1, 10**9):
            raise ValueError(
                f"PreprocessConfig.max_points must be None or an int >= 1, got {self.max_points!r}"
            )
        r = self.radius_m
        if not (isinstance(r, (int, float)) and math.isfinite(r) and 0.0 < r <= 1.0):
            raise ValueError(f"PreprocessConfig.radius_m must be in (0, 1] metres, got {r!r}")
        if not _is_int(self.min_neighbors, 0, 10_000):
            raise ValueError(
                f"PreprocessConfig.min_neighbors must be an int in [0, 10000], got {self.min_neighbors!r}"
            )
        if not _is_int(self.num_points, 1, 10**7):
            raise ValueError(
                f"PreprocessConfig.num_points must be an int in [1, 10^7], got {self.num_points!r}"
            )
        if self.sampling not in ("fps", "random"):
            raise ValueError(f"PreprocessConfig.sampling must be 'fps' or 'random', got {self.sampling!r}")
        check_flag("PreprocessConfig", "remove_ground", self.remove_ground)
        check_number("PreprocessConfig", "ground_distance_m", self.ground_distance_m, 0.001, 0.1)
        check_number("PreprocessConfig", "ground_min_fraction", self.ground_min_fraction, 0.0, 1.0)
        check_number("PreprocessConfig", "ground_max_tilt_deg", self.ground_max_tilt_deg, 0.0, 45.0)

    def to_dict(self) -> dict[str, object]:
        """Plain dict of the fields (for meta files)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _is_int(value: object, low: int, high: int) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool) and low <= value <= high


@dataclass(frozen=True)
class Preprocessed:
    """Result of `preprocess`.

    Attributes:
        points: (N, 6) float32 xyz (metres) + rgb (0..1), the network input (not normalised).
        labels: (N,) int64 labels of those points, or None when no labels were given.
        index: (N,) int64 row of each output point in the input cloud (may repeat, see `preprocess`).
        kept_index: (K,) int64 sorted rows of the input that survived down-sampling and outlier removal
            (the dense cleaned cloud).
        status: (M,) uint8 per input row, an index into `POINT_STATUS` (0: kept); None when not recorded.
    """

    points: np.ndarray
    labels: np.ndarray | None
    index: np.ndarray
    kept_index: np.ndarray
    status: np.ndarray | None = None


def _validate(points: np.ndarray, labels: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    arr = check_points(points, "points")
    return arr, None if labels is None else check_labels(labels, len(arr), "labels", class_ids=False)


def radius_outlier_mask(xyz: np.ndarray, radius_m: float, min_neighbors: int) -> np.ndarray:
    """Radius outlier removal as a mask: the semantics of Open3D's `remove_radius_outlier`.

    A point is kept when at least `min_neighbors` other points lie within `radius_m`, i.e. when its
    (`min_neighbors` + 1)-th nearest neighbour (itself first) is that close. A k-nearest query with a distance
    bound costs O(M k log M) whatever the density, where a radius search (Open3D) visits every neighbour:
    13 s against ~0.1 s on a 93k-point dense cloud.

    Args:
        xyz: (M, 3) point coordinates, metres.
        radius_m: neighbourhood radius, metres.
        min_neighbors: minimum number of other points within the radius to keep a point.

    Returns:
        (M,) bool, True for points that are kept.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if min_neighbors <= 0:
        return np.ones(len(xyz), dtype=bool)
    if len(xyz) <= min_neighbors:
        return np.zeros(len(xyz), dtype=bool)
    # an unbalanced tree builds faster; the k nearest distances (all the mask reads) do not depend on it;
    # k=[n] returns the n-th nearest alone
    tree = cKDTree(xyz, balanced_tree=False)
    dist, _ = tree.query(xyz, k=[int(min_neighbors) + 1], distance_upper_bound=float(radius_m))
    return np.isfinite(dist[:, -1])


def ground_plane_mask(
    xyz: np.ndarray,
    distance_m: float = 0.01,
    min_fraction: float = 0.1,
    max_tilt_deg: float = 20.0,
    seed: int = 0,
    attempts: int = 3,
    max_below: float = 0.05,
) -> tuple[np.ndarray, bool]:
    """Which points are not the ground of a scan (the floor or table the plant stands on).

    The largest plane (Open3D RANSAC, `segment_plane`) counts as ground when it holds at least
    `min_fraction` of the points, lies within `max_tilt_deg` of horizontal (z up) and has at most
    `max_below` of the points more than `distance_m` under it (a level leaf halfway up a plant has its stem
    below); then the points within `distance_m` of it or below it go. A plane that fails (a single view of a
    plant is itself nearly planar, seen edge-on by the floor) is set aside and the next largest one tried,
    `attempts` planes in all. A plant's leaves hold far fewer points, so a cloud without ground keeps all.

    Args:
        xyz: (M, 3) metres, z up.
        seed: Open3D's RANSAC seed (the same cloud and seed give the same plane).

    Returns:
        ((M,) bool keep mask, whether a ground plane was found).
    """
    import open3d as o3d  # heavy: Open3D only on this path

    pts = np.asarray(xyz, dtype=np.float64)
    keep = np.ones(len(pts), dtype=bool)
    rest = np.arange(len(pts))
    o3d.utility.random.seed(int(seed))
    for _ in range(attempts):
        if len(rest) < max(3, min_fraction * len(pts)):
            break
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[rest]))
        plane, inliers = cloud.segment_plane(distance_threshold=distance_m, ransac_n=3, num_iterations=1000)
        normal, offset = np.asarray(plane[:3], dtype=np.float64), float(plane[3])
        scale = float(np.linalg.norm(normal))
        if scale == 0.0 or len(inliers) < min_fraction * len(pts):
            break  # the largest plane left is too small: no ground
        normal, offset = normal / scale, offset / scale
        if normal[2] < 0:
            normal, offset = -normal, -offset
        height = pts @ normal + offset
        level = math.degrees(math.acos(min(1.0, normal[2]))) <= max_tilt_deg
        if level and np.mean(height < -distance_m) <= max_below:  # under everything: a floor, not a leaf
            return height > distance_m, True
        rest = np.delete(rest, np.asarray(inliers, dtype=np.int64))
    return keep, False


def _sample(xyz: np.ndarray, n: int, method: Sampling, rng: np.random.Generator) -> np.ndarray:
    """Indices (n,) int64 into `xyz` (K, 3); all K taken once plus random repeats when K < n."""
    k = len(xyz)
    if k < n:
        extra = rng.integers(0, k, n - k)
        return rng.permutation(np.concatenate([np.arange(k), extra])).astype(np.int64)
    if method == "random":
        return rng.choice(k, size=n, replace=False).astype(np.int64)
    if n == k:
        return rng.permutation(k).astype(np.int64)

    start = int(rng.integers(0, k))
    height = 3 if k < 4096 else 5 if k < 65536 else 7  # KD-tree height; fpsample recommends 3 / 5-7 / 9
    idx = fpsample.bucket_fps_kdline_sampling(
        np.ascontiguousarray(xyz, dtype=np.float32), n, h=height, start_idx=start
    )
    return np.asarray(idx, dtype=np.int64)


def preprocess(
    points: np.ndarray,
    cfg: PreprocessConfig | None = None,
    rng: np.random.Generator | None = None,
    labels: np.ndarray | None = None,
) -> Preprocessed:
    """Random down-sample, drop the ground (`cfg.remove_ground` only), remove radius outliers, and sample
    `cfg.num_points` points.

    Args:
        points: (M, 6) xyz (metres) + rgb (0..1), any float dtype; world or camera frame.
        cfg: parameters (default `PreprocessConfig()`).
        rng: source of all randomness (default `np.random.default_rng(0)`, so repeated calls agree).
        labels: optional (M,) integer labels carried along with the points.

    Returns:
        `Preprocessed` with (N, 6) float32 points, their labels, their input rows and the cleaned rows.

    Raises:
        ValueError: for a wrong shape, an empty cloud, non-finite rows, colours outside 0..1, mismatched
            labels, or when the outlier filter removes every point.
    """
    cfg = PreprocessConfig() if cfg is None else cfg
    rng = np.random.default_rng(0) if rng is None else rng
    arr, labels = _validate(points, labels)
    m = arr.shape[0]

    keep = min(m, max(1, math.ceil(m * cfg.downsample_fraction)))
    if cfg.max_points is not None:
        keep = min(keep, cfg.max_points)
    down = np.arange(m, dtype=np.int64) if keep == m else np.sort(rng.choice(m, size=keep, replace=False))

    status = np.full(m, POINT_STATUS.index("not_sampled"), dtype=np.uint8)
    if cfg.remove_ground:
        # RANSAC seeded by the cloud alone (seed 0), not from `rng`: a cloud without ground then keeps
        # every point and the same network sample as with the option off.
        ground_keep, _ = ground_plane_mask(
            arr[down, :3], cfg.ground_distance_m, cfg.ground_min_fraction, cfg.ground_max_tilt_deg
        )
        status[down[~ground_keep]] = POINT_STATUS.index("ground")
        down = down[ground_keep]
    xyz = arr[down, :3]
    mask = radius_outlier_mask(xyz, cfg.radius_m, cfg.min_neighbors)
    kept_index = down[mask]
    status[down[~mask]] = POINT_STATUS.index("outlier")
    status[kept_index] = POINT_STATUS.index("kept")
    if kept_index.size == 0:
        raise ValueError(
            f"radius outlier removal kept none of {down.size} points (radius_m={cfg.radius_m}, "
            f"min_neighbors={cfg.min_neighbors}); is the cloud in metres? "
            "raise radius_m or lower min_neighbors"
        )
    chosen = _sample(arr[kept_index, :3], cfg.num_points, cfg.sampling, rng)
    index = kept_index[chosen]
    return Preprocessed(
        points=arr[index].astype(np.float32),
        labels=None if labels is None else labels[index],
        index=index,
        kept_index=kept_index,
        status=status,
    )
