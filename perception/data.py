"""Labelled point-cloud dataset files, the input normalisation and channel choice shared by training and
inference (augmentation: `perception.augment`).

Dataset layout (written by ``safflower dataset``): ``DIR/{train,val,test}/NNNNN.npz`` with ``points (M, 6)
float32`` (world-frame xyz in metres, rgb in 0..1) and ``labels (M,) int64`` (class ids of
``perception.labels``); other keys are ignored here.

Normalisation (:func:`normalize_points`) is *metric*: xyz is centred on the centroid of the sampled points and
divided by the fixed ``NORM_SCALE_M`` (0.5 m), so one unit is always 0.5 m and the networks' ball radii are
physical sizes (0.1 unit = 5 cm) whatever the plant's height; rgb is kept in 0..1. Unit-sphere scaling was not
used because it would shrink the small organs (heads, stems) of tall plants relative to the radii.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

from perception.augment import AugmentConfig, augment, thin_cloud
from perception.cloud_io import read_cloud_file
from perception.frames import look_at, rotate_points, up_rotation
from perception.labels import CLASS_NAMES, NO_INSTANCE, STAGE_CODES, parse_classes
from perception.preprocess import PreprocessConfig, _sample, preprocess
from perception.validate import check_complete, check_labels, check_points

NORM_SCALE_M = 0.5
"""Metres per normalised coordinate unit."""

DATASET_HINT = "generate one with: safflower dataset --out DIR"


def normalize_points(points: np.ndarray) -> np.ndarray:
    """Centre xyz on its centroid and divide by ``NORM_SCALE_M``; rgb (and any further channels) unchanged.

    Args:
        points: (N, C>=3) or (B, N, C) float array, xyz in metres first.

    Returns:
        float32 array of the same shape (a new array).
    """
    points = np.asarray(points, dtype=np.float32)
    if points.ndim not in (2, 3) or points.shape[-1] < 3:
        raise ValueError(f"points must be (N, C>=3) or (B, N, C>=3), got shape {points.shape}")
    out = points.copy()
    xyz = out[..., :3]
    xyz -= xyz.mean(axis=-2, keepdims=True)
    xyz /= NORM_SCALE_M
    return out


def sample_indices(m: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` indices into ``m`` points drawn uniformly (without replacement when ``m >= n``).

    Returns:
        (n,) int64 indices.
    """
    if m < 1:
        raise ValueError("cannot sample from an empty cloud")
    if n < 1:
        raise ValueError(f"number of points to sample must be >= 1, got {n}")
    if m >= n:
        return rng.choice(m, size=n, replace=False).astype(np.int64)
    return np.concatenate([rng.permutation(m), rng.integers(0, m, size=n - m)]).astype(np.int64)


CHANNELS: dict[str, int] = {"xyzrgb": 6, "xyz": 3}
"""Input-channel options of the networks -> in_channels (xyz first, then rgb)."""


def model_channels(model: torch.nn.Module) -> int:
    """Input channels of a network: ``build_info["kwargs"]["in_channels"]``, else ``.in_channels``, else 6."""
    kwargs = (getattr(model, "build_info", None) or {}).get("kwargs", {})
    return int(kwargs.get("in_channels", getattr(model, "in_channels", 6)))


def select_channels(x: np.ndarray | torch.Tensor, model: torch.nn.Module) -> np.ndarray | torch.Tensor:
    """The leading channels of ``x`` (..., C) that ``model`` takes: (..., in_channels); xyz only for 3."""
    c = model_channels(model)
    if x.shape[-1] < c:
        raise ValueError(f"model takes {c} channels per point, input has {x.shape[-1]}")
    return x if x.shape[-1] == c else x[..., :c]


CLOUD_SUFFIXES = (".npz", ".ply", ".txt", ".pcd", ".xyz", ".csv", ".pts")
"""Labelled cloud files a dataset split may hold: the dataset's npz, or a user's labelled PLY / PCD (a
property `label`) or text (`x y z r g b label` rows, or columns named by a header line): every format of
`perception.cloud_io.read_cloud_file`, the reader of `safflower segment` too."""


def load_labelled_cloud(
    path: str | Path, classes: tuple[str, ...] = CLASS_NAMES
) -> tuple[np.ndarray, np.ndarray]:
    """Read one labelled cloud file (`perception.cloud_io.read_cloud_file`, then checked by
    `perception.validate`: metric, finite, labels ids of the class map `classes`): a dataset `.npz`, a
    labelled `.ply`, `.pcd` or text file (see `CLOUD_SUFFIXES`).

    Returns:
        ``(points (M, 6) float32, labels (M,) int64)``.

    Raises:
        ValueError: unreadable file, missing keys or columns, wrong shapes, units or labels outside
            0..len(classes)-1.
    """
    cloud = read_cloud_file(path)
    if cloud.labels is None:
        if Path(path).suffix.lower() == ".npz":
            raise ValueError(f"{path}: dataset file needs 'points' and 'labels' arrays; {DATASET_HINT}")
        text = Path(path).suffix.lower() not in (".ply", ".pcd")
        what = "7 columns 'x y z r g b label'" if text else "a vertex property 'label'"
        raise ValueError(
            f"{path}: no labels; a labelled cloud needs {what} (or a header line naming a label column)"
        )
    for note in cloud.notes:
        warnings.warn(note, stacklevel=2)
    points = check_points(cloud.points(), f"{path}: points").astype(np.float32)
    return points, check_labels(cloud.labels, len(points), f"{path}: labels", classes=classes)


Sampling = Literal["fps", "random"]


def network_sample(
    points: np.ndarray, num_points: int, sampling: Sampling, rng: np.random.Generator
) -> np.ndarray:
    """Rows of the N points given to the network, chosen like ``perception.preprocess`` (step 3) does.

    Farthest-point sampling from a random start (``"fps"``, the env's default) or uniform random sampling;
    with fewer than N points all are taken once plus random repeats. No outlier removal here.

    Args:
        points: (M, 6) xyz (metres) + rgb.
        num_points: N.
        sampling: ``"fps"`` or ``"random"``.
        rng: source of randomness.

    Returns:
        (N,) int64 row indices into ``points``.
    """
    # `preprocess` with no outlier filter and no down-sampling is its step 3 alone, on the validated points
    cfg = PreprocessConfig(min_neighbors=0, max_points=None, num_points=int(num_points), sampling=sampling)
    xyz = check_points(points, "points")[:, :3]
    return _sample(xyz, cfg.num_points, cfg.sampling, rng)


SPACING_KEY = "sample_spacing_m"
"""Checkpoint metadata key of the training samples' median spacing (:func:`reference_spacing`), metres."""
MAX_DENSITY_FACTOR = 4.0
"""Most points a density-matched sample takes, as a multiple of N (the network's cost grows with it)."""


def sample_spacing(xyz: np.ndarray) -> float:
    """Median nearest-neighbour distance (metres) of (K, 3) points, K >= 2: how dense a network sample is."""

    return _tree_spacing(cKDTree(xyz))[0]


def _tree_spacing(tree: cKDTree) -> tuple[float, bool]:
    """(:func:`sample_spacing` of the points of `tree`, whether no two of them coincide)."""
    dist, _ = tree.query(tree.data, k=2)
    return float(np.median(dist[:, 1])), bool(dist[:, 1].min() > 0.0)


def density_matched_sample(
    points: np.ndarray,
    num_points: int,
    sampling: Sampling,
    rng: np.random.Generator,
    reference_spacing_m: float | None,
    max_factor: float = MAX_DENSITY_FACTOR,
    min_factor: float = 1.0,
) -> tuple[np.ndarray, float]:
    """The network's points, as many as it takes to be as dense as the training clouds' samples were.

    N points of a large or sparsely seen plant lie further apart than N points of the plants the network was
    trained on (a 1.3 m plant at 1.2 m against a 0.6 m pot at 0.7 m): its layers then see organs at another
    density than they learned. When the spacing of the first N-point sample (:func:`sample_spacing`)
    exceeds the training samples' median (`reference_spacing_m`, kept in the checkpoint), the sample is
    drawn again with N * (spacing / reference)^2 points (a surface's spacing falls with the square root
    of the count), at most `max_factor` * N and the cloud's size; the network then takes the same
    multiple of its centroids (`centroid_scale`). Clouds as dense as training keep their N points.

    Args:
        points: (M, C >= 3) float, xyz metres first.
        num_points: N, the training sample size.
        sampling: ``"fps"`` or ``"random"`` (:func:`network_sample`).
        rng: source of randomness (consumed twice when the sample is redrawn).
        reference_spacing_m: the training samples' median spacing, metres; None: always N points.
        max_factor: most points as a multiple of N (>= 1).
        min_factor: fewest points as a multiple of N, in (0, 1]: below 1, a sample denser than the training
            samples is thinned the same way, to N * (spacing / reference)^2 points (at least `min_factor` *
            N) with that multiple of the centroids; with farthest-point sampling these are the first points
            of the N-point sample (a prefix of a farthest-point sample is one), so no second pass is drawn.
            1: never fewer than N (the default).

    Returns:
        ((K,) int64 rows, K >= N unless M < N or thinned; the centroid scale K / N, 1.0 when not redrawn).
    """
    if not 0.0 < min_factor <= 1.0:
        raise ValueError(f"min_factor must be in (0, 1], got {min_factor!r}")
    # `network_sample`'s checks, once; then the same draws on the validated points
    PreprocessConfig(min_neighbors=0, max_points=None, num_points=int(num_points), sampling=sampling)
    xyz = check_points(points, "points")[:, :3]
    idx, scale, _, _ = _density_matched(
        xyz, int(num_points), sampling, rng, reference_spacing_m, max_factor, min_factor
    )
    return idx, scale


def _density_matched(
    xyz: np.ndarray,
    num_points: int,
    sampling: Sampling,
    rng: np.random.Generator,
    reference_spacing_m: float | None,
    max_factor: float,
    min_factor: float,
) -> tuple[np.ndarray, float, cKDTree | None, bool]:
    """:func:`density_matched_sample` of validated (M, 3) `xyz` (the same draws); the k-d tree of the
    returned rows' xyz when one was built on exactly them (the first sample kept), else None; and whether
    that tree's points are known to be pairwise distinct (False without a tree)."""
    idx = _sample(xyz, num_points, sampling, rng)
    if reference_spacing_m is None or len(xyz) <= num_points:
        return idx, 1.0, None, False
    tree = cKDTree(xyz[idx])
    spacing, distinct = _tree_spacing(tree)
    factor = (spacing / reference_spacing_m) ** 2
    factor = min(max(factor, min_factor), max_factor)
    n = min(int(round(num_points * factor)), len(xyz))
    if n < num_points:
        if n > 0.95 * num_points:  # within 5 %: keep the N points
            return idx, 1.0, tree, distinct
        n = max(n, 1)
        thin = idx[:n] if sampling == "fps" else _sample(xyz, n, sampling, rng)
        return thin, n / num_points, None, False
    if n < 1.05 * num_points:  # within 5 %: not worth a second pass
        return idx, 1.0, tree, distinct
    return _sample(xyz, n, sampling, rng), n / num_points, None, False


def matching_spacing(model: torch.nn.Module, meta: dict, num_points: int | None = None) -> float | None:
    """The reference spacing density matching uses for `model` (its checkpoint `meta`'s
    ``sample_spacing_m``), or None: a checkpoint without it, a network without centroids (PointNet: on its
    validation split, more points lowered it), or `num_points` other than the training N (the recorded
    spacing is that of N-point samples)."""
    spacing = meta.get(SPACING_KEY)
    trained_n = num_points is None or int(num_points) == int(meta.get("num_points", num_points))
    usable = spacing is not None and trained_n and getattr(model, "scales_centroids", False)
    return float(spacing) if usable else None


def reference_spacing(dataset: CloudDataset, seed: int = 0, max_clouds: int = 400) -> float:
    """Median :func:`sample_spacing` of the N-point samples of (up to `max_clouds` evenly spread) clouds of
    `dataset` (cleaned, not augmented; cloud i sampled with ``rng([seed, i])``), metres: the density a
    network trained on it expects (:func:`density_matched_sample`)."""
    n = len(dataset)
    if n == 0:
        raise ValueError("reference_spacing needs at least one cloud")
    spacings = []
    for i in np.unique(np.linspace(0, n - 1, min(n, max_clouds)).round().astype(int)):
        points, _ = dataset.cloud(int(i))
        rng = np.random.default_rng([seed, int(i)])
        idx = np.unique(network_sample(points, dataset.num_points, dataset.sampling, rng))
        if len(idx) >= 2:
            spacings.append(sample_spacing(points[idx, :3]))
    if not spacings:
        raise ValueError("reference_spacing: no cloud has two distinct points")
    return float(np.median(spacings))


def clean_index(points: np.ndarray) -> np.ndarray:
    """Rows that survive ``perception.preprocess``'s default radius outlier removal (sorted int64)."""
    cfg = PreprocessConfig(max_points=None, num_points=1)
    return preprocess(points, cfg, np.random.default_rng(0)).kept_index


class CloudDataset:
    """The ``.npz`` clouds of one split, cleaned, sampled to ``num_points`` and normalised on access.

    Each cloud first goes through ``perception.preprocess``'s radius outlier removal (computed once per file
    and cached), then N points are sampled with :func:`network_sample`: the env's perception pipeline.

    Args:
        root: dataset folder holding ``train/``, ``val/``, ``test/``.
        split: split name.
        num_points: points N sampled per cloud.
        augment: augmentation for training (None: none).
        sampling: ``"fps"`` (as ``perception.preprocess`` by default) or ``"random"`` (as the paper).
        clean: apply the outlier removal first.
        classes: the class map of the files' labels (names of ids 0..K-1; default this project's four).
        up: the files' up axis (`perception.frames.UP_AXES`); each cloud is turned z-up as it is read.
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        num_points: int = 1024,
        augment: AugmentConfig | None = None,
        sampling: Sampling = "fps",
        clean: bool = True,
        classes: tuple[str, ...] = CLASS_NAMES,
        up: str = "z",
    ) -> None:
        if num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {num_points}")
        self._rot = None if up == "z" else up_rotation(up)  # raises for an unknown axis
        if sampling not in ("fps", "random"):
            raise ValueError(f"sampling must be 'fps' or 'random', got {sampling!r}")
        self.root = Path(root)
        self.split = split
        self.num_points = int(num_points)
        self.augment = augment
        self.sampling: Sampling = sampling
        self.clean = clean
        self.classes = parse_classes(classes)
        folder = self.root / split
        check_complete(self.root)
        self.files = sorted(f for f in folder.glob("*") if f.suffix.lower() in CLOUD_SUFFIXES)
        if not self.files:
            raise FileNotFoundError(
                f"no labelled clouds ({', '.join(CLOUD_SUFFIXES)}) in {folder}; {DATASET_HINT}, or put a "
                "user's labelled PLY / 'x y z r g b label' TXT files there"
            )
        self._kept: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.files)

    def cloud(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Cloud ``i`` after outlier removal, z-up: ``(points (K, 6) float32 metres, labels (K,) int64)``."""
        points, labels = load_labelled_cloud(self.files[i], self.classes)
        if self._rot is not None:
            points = rotate_points(points, self._rot)
        if not self.clean:
            return points, labels
        if i not in self._kept:
            self._kept[i] = clean_index(points)
        kept = self._kept[i]
        return points[kept], labels[kept]

    def sample(self, i: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Cloud ``i`` sampled to N points, normalised (and augmented if configured).

        With augmentation the metric cloud is first thinned (:func:`thin_cloud`: density drop, falloff, crop,
        occluders), the N points are sampled from what is left, then :func:`augment` changes them.

        Returns:
            ``(points (N, 6) float32, labels (N,) int64)``.
        """
        points, labels = self.cloud(i)
        if self.augment is not None and self.augment.thins:
            keep = thin_cloud(points, rng, self.augment)
            points, labels = points[keep], labels[keep]
        idx = network_sample(points, self.num_points, self.sampling, rng)
        x = normalize_points(points[idx])
        if self.augment is not None:
            x = augment(x, rng, self.augment, labels[idx])
        return x, labels[idx]

    def eval_sample(self, i: int, seed: int = 0, normalize: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Deterministic sample of cloud ``i`` (rng seeded by ``(seed, i)``), never augmented.

        Returns:
            ``(points (N, 6) float32, labels (N,) int64)``; points normalised, or in metres with
            ``normalize=False``.
        """
        points, labels, _ = self.eval_sample_matched(i, seed, None)
        return (normalize_points(points) if normalize else points), labels

    def eval_sample_matched(
        self, i: int, seed: int, reference_spacing_m: float | None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`eval_sample` with the density-matched point count (:func:`density_matched_sample`).

        Returns:
            ``(points (K, 6) float32 metres, labels (K,) int64, centroid scale)``.
        """
        points, labels = self.cloud(i)
        rng = np.random.default_rng([seed, i])
        idx, scale = density_matched_sample(points, self.num_points, self.sampling, rng, reference_spacing_m)
        return points[idx], labels[idx], scale

    def batches(
        self, batch_size: int, rng: np.random.Generator, shuffle: bool = True, order: np.ndarray | None = None
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """One epoch of ``(x (B, N, 6) float32, y (B, N) int64)`` CPU batches (the last may be smaller), in
        `order` (cloud indices: a DDP rank's share) when given, else shuffled with `rng` (or file order)."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if order is None:
            order = rng.permutation(len(self)) if shuffle else np.arange(len(self))
        for start in range(0, len(order), batch_size):
            xs, ys = zip(*(self.sample(int(i), rng) for i in order[start : start + batch_size]))
            yield torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))

    def label_counts(self) -> np.ndarray:
        """(K,) int64 point counts per class of the class map over all clouds of the split."""
        k = len(self.classes)
        counts = np.zeros(k, dtype=np.int64)
        for f in self.files:
            counts += np.bincount(load_labelled_cloud(f, self.classes)[1], minlength=k)
        return counts


@dataclass(frozen=True)
class SyntheticPlant:
    """A labelled primitives plant (:func:`synthetic_plant`) with its heads' ground truth.

    Attributes:
        points: (M, 6) float32 xyz metres + rgb 0..1.
        labels: (M,) int64 class ids (`perception.labels`).
        instance: (M,) int64 head id of every fruit-ball and filament point, ``NO_INSTANCE`` (-1) elsewhere.
        picking_points: (H, 3) float64 metres, each head's filament / fruit-ball junction on its axis (the top
            of the ball sphere, where the tuft starts).
        axes: (H, 3) float64 unit head axes (ball towards tuft).
    """

    points: np.ndarray
    labels: np.ndarray
    instance: np.ndarray
    picking_points: np.ndarray
    axes: np.ndarray


SYNTHETIC_BALL_RADIUS_M = 0.012
"""Fruit-ball sphere radius of :func:`synthetic_plant`, metres."""


def synthetic_plant(rng: np.random.Generator, num_points: int = 4000) -> SyntheticPlant:
    """A labelled stand-in plant made of primitives, for tests and the "primitives" shifted source.

    A vertical stem cylinder (0.5-0.7 m), 3-5 elliptic leaves, 2-3 heads on side branches, each a fruit-ball
    sphere (radius ``SYNTHETIC_BALL_RADIUS_M``) under a filament tuft that starts at the ball's top (the
    picking point; head axes +z); colours per organ with noise. Other modelling than
    `safflower_env.plant` (no meshes, no renderer): a second generator for the cross-domain protocol.

    Returns:
        A `SyntheticPlant` with M == ``num_points`` points (`sample_indices` of the primitives' points).
    """
    if num_points < 100:
        raise ValueError(f"num_points must be >= 100, got {num_points}")
    height = rng.uniform(0.5, 0.7)
    parts: list[tuple[np.ndarray, int, tuple[float, float, float], int]] = []

    def segment(p0: np.ndarray, p1: np.ndarray, r: float, n: int) -> np.ndarray:
        t = rng.random(n)[:, None]
        axis = p1 - p0
        a = axis / np.linalg.norm(axis)
        u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(a, u)
        phi = rng.uniform(0, 2 * np.pi, n)[:, None]
        return p0 + t * axis + r * (np.cos(phi) * u + np.sin(phi) * v)

    top = np.array([0.0, 0.0, height])
    parts.append((segment(np.zeros(3), top, 0.006, 600), 3, (0.35, 0.5, 0.2), NO_INSTANCE))
    for _ in range(int(rng.integers(3, 6))):
        z, ang = rng.uniform(0.1, height * 0.8), rng.uniform(0, 2 * np.pi)
        length, width = rng.uniform(0.08, 0.14), rng.uniform(0.02, 0.035)
        s, w = rng.random(900), rng.uniform(-1, 1, 900)
        w *= np.sin(np.pi * s)
        d = np.array([np.cos(ang), np.sin(ang), 0.0])
        side = np.array([-d[1], d[0], 0.0])
        pts = s[:, None] * length * d + (w * width)[:, None] * side
        pts[:, 2] += z + 0.3 * s * length
        parts.append((pts, 2, (0.2, 0.55, 0.2), NO_INSTANCE))
    r_ball = SYNTHETIC_BALL_RADIUS_M
    picks = []
    for h in range(int(rng.integers(2, 4))):
        ang = rng.uniform(0, 2 * np.pi)
        base = top * rng.uniform(0.6, 0.9)
        head = base + np.array([0.12 * np.cos(ang), 0.12 * np.sin(ang), rng.uniform(0.08, 0.15)])
        parts.append((segment(base, head, 0.003, 200), 3, (0.35, 0.5, 0.2), NO_INSTANCE))
        d = rng.normal(size=(400, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        parts.append((head + r_ball * d + [0, 0, r_ball], 1, (0.45, 0.6, 0.25), h))
        f = rng.normal(size=(400, 3))
        f[:, 2] = np.abs(f[:, 2]) + 0.5
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        junction = head + [0, 0, 2 * r_ball]
        parts.append((junction + f * rng.uniform(0.005, 0.02, (400, 1)), 0, (0.9, 0.4, 0.1), h))
        picks.append(junction)
    xyz = np.concatenate([p for p, _, _, _ in parts])
    labels = np.concatenate([np.full(len(p), c, dtype=np.int64) for p, c, _, _ in parts])
    instance = np.concatenate([np.full(len(p), i, dtype=np.int64) for p, _, _, i in parts])
    rgb = np.concatenate([np.tile(col, (len(p), 1)) for p, _, col, _ in parts]) + rng.normal(
        0, 0.04, (len(xyz), 3)
    )
    pts = np.concatenate([xyz, np.clip(rgb, 0, 1)], axis=1).astype(np.float32)
    pts[:, :3] += rng.normal(0, 0.001, (len(pts), 3))
    idx = sample_indices(len(pts), num_points, rng)
    picking = np.asarray(picks, dtype=np.float64).reshape(-1, 3)
    axes = np.tile([0.0, 0.0, 1.0], (len(picking), 1))
    return SyntheticPlant(pts[idx], labels[idx], instance[idx], picking, axes)


def synthetic_cloud(rng: np.random.Generator, num_points: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """:func:`synthetic_plant`'s ``(points (M, 6) float32, labels (M,) int64)`` only."""
    plant = synthetic_plant(rng, num_points)
    return plant.points, plant.labels


def single_view(
    points: np.ndarray,
    labels: np.ndarray,
    rng: np.random.Generator,
    stereo_coeff: float = 0.004,
    return_view: bool = False,
) -> tuple[np.ndarray, ...]:
    """What one depth camera sees of a whole-surface cloud: Open3D hidden-point removal from a random
    viewpoint 0.5-1 m away (5-50 degrees elevation), then depth noise along each ray with std
    ``stereo_coeff * Z**2`` (metres; 0.004 gives 1 mm at 0.5 m and 4 mm at 1 m, a D435-class camera).

    Returns:
        ``(points (K, 6) float32, labels (K,) int64)`` of the visible points; with ``return_view`` also
        their rows in the input (K,) int64 and the camera pose (4, 4) float64 (camera to world, looking at
        the cloud's bounding-box centre).
    """
    import open3d as o3d  # heavy: Open3D only on this path

    xyz = points[:, :3].astype(np.float64)
    centre = 0.5 * (xyz.min(axis=0) + xyz.max(axis=0))
    az, el, dist = (
        rng.uniform(0, 2 * np.pi),
        rng.uniform(np.radians(5), np.radians(50)),
        rng.uniform(0.5, 1.0),
    )
    cam = centre + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    _, seen = cloud.hidden_point_removal(cam, dist * 100.0)
    seen = np.sort(np.asarray(seen, dtype=np.int64))
    out = points[seen].copy()
    ray = out[:, :3] - cam
    z = np.linalg.norm(ray, axis=1, keepdims=True)
    out[:, :3] += ray / z * rng.normal(0.0, 1.0, z.shape) * stereo_coeff * z**2
    if return_view:
        return out.astype(np.float32), labels[seen], seen, look_at(cam, centre)
    return out.astype(np.float32), labels[seen]


def write_synthetic_dataset(
    root: str | Path, counts: dict[str, int], seed: int = 0, num_points: int = 4000, view: bool = False
) -> Path:
    """Write :func:`synthetic_plant` files as ``root/<split>/NNNNN.npz``; ``counts`` maps split -> clouds.

    Every file holds the labelled-cloud keys (``points``, ``labels``, ``instance``) and the heads' truth
    (``picking_points``, ``axes``, ``head_ids``; every head a harvestable ``bloom`` head), so that both
    ``safflower eval-seg`` and ``safflower eval-picking`` score it. With ``view`` each cloud is what one
    noisy depth camera sees of it (:func:`single_view`; its pose in ``camera_poses`` (1, 4, 4)): the
    "primitives" shifted source of the cross-domain protocol (other modelling: cylinder stems, flat elliptic
    leaves, sphere fruit balls, a point tuft; never used for training).
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    k = 0
    for split, n in counts.items():
        (root / split).mkdir(parents=True, exist_ok=True)
        for _ in range(n):
            plant = synthetic_plant(rng, num_points)
            points, labels, instance = plant.points, plant.labels, plant.instance
            extra = {}
            if view:
                points, labels, rows, pose = single_view(points, labels, rng, return_view=True)
                instance = instance[rows]
                extra["camera_poses"] = pose[None]
            heads = len(plant.picking_points)
            np.savez(
                root / split / f"{k:05d}.npz",
                points=points,
                labels=labels,
                instance=instance,
                picking_points=plant.picking_points,
                axes=plant.axes,
                head_ids=np.arange(heads, dtype=np.int64),
                stages=np.full(heads, STAGE_CODES["bloom"], dtype=np.int64),
                harvestable=np.ones(heads, dtype=bool),
                **extra,
            )
            k += 1
    meta = {
        "format": "SafflowerPick labelled clouds v1 (docs/ARCHITECTURE.md, 'Labelled cloud')",
        "generator": "perception.data.synthetic_plant",
        "class_names": list(CLASS_NAMES),
        "config": {"counts": dict(counts), "seed": seed, "num_points": num_points, "view": view},
    }
    (root / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return root


def check_split(folder: str | Path) -> int:
    """Validate every labelled cloud of a dataset split folder (``.npz``, or a user's labelled ``.ply`` /
    ``.txt``: readable, metric points, class-id labels; `perception.data.load_labelled_cloud`).

    Returns:
        the number of clouds.
    """
    check_complete(Path(folder).parent)
    files = sorted(f for f in Path(folder).glob("*") if f.suffix.lower() in CLOUD_SUFFIXES)
    for f in files:
        load_labelled_cloud(f)
    return len(files)
