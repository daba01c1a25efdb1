"""Labelled point-cloud dataset files, the input normalisation shared by training and inference, augmentation.

Dataset layout (written by ``safflower dataset``): ``DIR/{train,val,test}/NNNNN.npz`` with ``points (M, 6)
float32`` (world-frame xyz in metres, rgb in 0..1) and ``labels (M,) int64`` (class ids of
``safflower_env.labels``); other keys are ignored here.

Normalisation (:func:`normalize_points`) is *metric*: xyz is centred on the centroid of the sampled points and
divided by the fixed ``NORM_SCALE_M`` (0.5 m), so one unit is always 0.5 m and the networks' ball radii are
physical sizes (0.1 unit = 5 cm) whatever the plant's height; rgb is kept in 0..1. Unit-sphere scaling was not
used because it would shrink the small organs (heads, stems) of tall plants relative to the radii.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from safflower_env.labels import NUM_CLASSES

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


@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation applied to normalised clouds.

    Attributes:
        rotate_z: random rotation about the vertical (z) axis, uniform in [0, 2 pi) radians.
        scale_range: uniform isotropic scale factor range (low, high), 0 < low <= high.
        jitter_sigma: std of Gaussian xyz jitter, normalised units (0.005 = 2.5 mm), >= 0.
        jitter_clip: jitter clipped to +-this, normalised units, >= 0.
        brightness: rgb multiplied by a factor uniform in [1 - b, 1 + b] then clipped to 0..1, 0 <= b < 1.
    """

    rotate_z: bool = True
    scale_range: tuple[float, float] = (0.85, 1.15)
    jitter_sigma: float = 0.005
    jitter_clip: float = 0.02
    brightness: float = 0.1

    def __post_init__(self) -> None:
        lo, hi = self.scale_range
        if not 0 < lo <= hi:
            raise ValueError(
                f"AugmentConfig.scale_range must satisfy 0 < low <= high, got {self.scale_range}"
            )
        if self.jitter_sigma < 0 or self.jitter_clip < 0:
            raise ValueError("AugmentConfig.jitter_sigma and jitter_clip must be >= 0")
        if not 0 <= self.brightness < 1:
            raise ValueError(f"AugmentConfig.brightness must be in [0, 1), got {self.brightness}")


def augment(points: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig | None = None) -> np.ndarray:
    """Randomly rotate about z, scale, jitter xyz and change brightness of one normalised cloud.

    Args:
        points: (N, 6) float32 normalised xyz + rgb.
        rng: source of randomness.
        cfg: augmentation settings (defaults when None).

    Returns:
        (N, 6) float32 augmented copy.
    """
    cfg = cfg or AugmentConfig()
    out = np.array(points, dtype=np.float32, copy=True)
    xyz = out[:, :3]
    if cfg.rotate_z:
        a = rng.uniform(0.0, 2.0 * np.pi)
        c, s = np.cos(a), np.sin(a)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
        xyz[:] = xyz @ rot.T
    xyz *= np.float32(rng.uniform(*cfg.scale_range))
    if cfg.jitter_sigma > 0:
        noise = rng.normal(0.0, cfg.jitter_sigma, size=xyz.shape)
        xyz += np.clip(noise, -cfg.jitter_clip, cfg.jitter_clip).astype(np.float32)
    if cfg.brightness > 0 and out.shape[1] >= 6:
        out[:, 3:6] = np.clip(out[:, 3:6] * rng.uniform(1 - cfg.brightness, 1 + cfg.brightness), 0.0, 1.0)
    return out


def load_labelled_cloud(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read one dataset file.

    Returns:
        ``(points (M, 6) float32, labels (M,) int64)``.

    Raises:
        ValueError: missing keys, wrong shapes or labels outside 0..NUM_CLASSES-1.
    """
    with np.load(path) as data:
        if "points" not in data or "labels" not in data:
            raise ValueError(f"{path}: dataset file needs 'points' and 'labels' arrays; {DATASET_HINT}")
        points = np.asarray(data["points"], dtype=np.float32)
        labels = np.asarray(data["labels"], dtype=np.int64)
    if points.ndim != 2 or points.shape[1] != 6 or labels.shape != (points.shape[0],) or len(points) == 0:
        raise ValueError(
            f"{path}: expected points (M, 6) and labels (M,), got {points.shape} and {labels.shape}"
        )
    if labels.min() < 0 or labels.max() >= NUM_CLASSES:
        raise ValueError(
            f"{path}: labels must be class ids 0..{NUM_CLASSES - 1}, got {labels.min()}..{labels.max()}"
        )
    return points, labels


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
    from perception.preprocess import PreprocessConfig, preprocess

    cfg = PreprocessConfig(min_neighbors=0, max_points=None, num_points=int(num_points), sampling=sampling)
    return preprocess(points, cfg, rng).index


def clean_index(points: np.ndarray) -> np.ndarray:
    """Rows that survive ``perception.preprocess``'s default radius outlier removal (sorted int64)."""
    from perception.preprocess import PreprocessConfig, preprocess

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
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        num_points: int = 1024,
        augment: AugmentConfig | None = None,
        sampling: Sampling = "fps",
        clean: bool = True,
    ) -> None:
        if num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {num_points}")
        if sampling not in ("fps", "random"):
            raise ValueError(f"sampling must be 'fps' or 'random', got {sampling!r}")
        self.root = Path(root)
        self.split = split
        self.num_points = int(num_points)
        self.augment = augment
        self.sampling: Sampling = sampling
        self.clean = clean
        folder = self.root / split
        self.files = sorted(folder.glob("*.npz"))
        if not self.files:
            raise FileNotFoundError(f"no .npz clouds in {folder}; {DATASET_HINT}")
        self._kept: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.files)

    def cloud(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Cloud ``i`` after outlier removal: ``(points (K, 6) float32 metres, labels (K,) int64)``."""
        points, labels = load_labelled_cloud(self.files[i])
        if not self.clean:
            return points, labels
        if i not in self._kept:
            self._kept[i] = clean_index(points)
        kept = self._kept[i]
        return points[kept], labels[kept]

    def sample(self, i: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Cloud ``i`` sampled to N points, normalised (and augmented if configured).

        Returns:
            ``(points (N, 6) float32, labels (N,) int64)``.
        """
        points, labels = self.cloud(i)
        idx = network_sample(points, self.num_points, self.sampling, rng)
        x = normalize_points(points[idx])
        if self.augment is not None:
            x = augment(x, rng, self.augment)
        return x, labels[idx]

    def eval_sample(self, i: int, seed: int = 0, normalize: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Deterministic sample of cloud ``i`` (rng seeded by ``(seed, i)``), never augmented.

        Returns:
            ``(points (N, 6) float32, labels (N,) int64)``; points normalised, or in metres with
            ``normalize=False``.
        """
        points, labels = self.cloud(i)
        idx = network_sample(points, self.num_points, self.sampling, np.random.default_rng([seed, i]))
        return (normalize_points(points[idx]) if normalize else points[idx]), labels[idx]

    def batches(
        self, batch_size: int, rng: np.random.Generator, shuffle: bool = True
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """One epoch of ``(x (B, N, 6) float32, y (B, N) int64)`` CPU batches (the last may be smaller)."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        order = rng.permutation(len(self)) if shuffle else np.arange(len(self))
        for start in range(0, len(order), batch_size):
            xs, ys = zip(*(self.sample(int(i), rng) for i in order[start : start + batch_size]))
            yield torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))

    def label_counts(self) -> np.ndarray:
        """(NUM_CLASSES,) int64 point counts per class over all clouds of the split."""
        counts = np.zeros(NUM_CLASSES, dtype=np.int64)
        for f in self.files:
            counts += np.bincount(load_labelled_cloud(f)[1], minlength=NUM_CLASSES)
        return counts


def synthetic_cloud(rng: np.random.Generator, num_points: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """A labelled stand-in plant made of primitives, for tests and benchmarks (not for shipped weights).

    A vertical stem cylinder (0.5-0.7 m), 3-5 elliptic leaves, 2-3 heads on side branches, each a fruit-ball
    sphere (r ~ 1.2 cm) under a filament tuft; colours per organ with noise.

    Returns:
        ``(points (M, 6) float32 xyz metres + rgb 0..1, labels (M,) int64)`` with M == ``num_points``.
    """
    if num_points < 100:
        raise ValueError(f"num_points must be >= 100, got {num_points}")
    height = rng.uniform(0.5, 0.7)
    parts: list[tuple[np.ndarray, int, tuple[float, float, float]]] = []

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
    parts.append((segment(np.zeros(3), top, 0.006, 600), 3, (0.35, 0.5, 0.2)))
    for _ in range(int(rng.integers(3, 6))):
        z, ang = rng.uniform(0.1, height * 0.8), rng.uniform(0, 2 * np.pi)
        length, width = rng.uniform(0.08, 0.14), rng.uniform(0.02, 0.035)
        s, w = rng.random(900), rng.uniform(-1, 1, 900)
        w *= np.sin(np.pi * s)
        d = np.array([np.cos(ang), np.sin(ang), 0.0])
        side = np.array([-d[1], d[0], 0.0])
        pts = s[:, None] * length * d + (w * width)[:, None] * side
        pts[:, 2] += z + 0.3 * s * length
        parts.append((pts, 2, (0.2, 0.55, 0.2)))
    for _ in range(int(rng.integers(2, 4))):
        ang = rng.uniform(0, 2 * np.pi)
        base = top * rng.uniform(0.6, 0.9)
        head = base + np.array([0.12 * np.cos(ang), 0.12 * np.sin(ang), rng.uniform(0.08, 0.15)])
        parts.append((segment(base, head, 0.003, 200), 3, (0.35, 0.5, 0.2)))
        d = rng.normal(size=(400, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        parts.append((head + 0.012 * d + [0, 0, 0.012], 1, (0.45, 0.6, 0.25)))
        f = rng.normal(size=(400, 3))
        f[:, 2] = np.abs(f[:, 2]) + 0.5
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        parts.append((head + [0, 0, 0.024] + f * rng.uniform(0.005, 0.02, (400, 1)), 0, (0.9, 0.4, 0.1)))
    xyz = np.concatenate([p for p, _, _ in parts])
    labels = np.concatenate([np.full(len(p), c, dtype=np.int64) for p, c, _ in parts])
    rgb = np.concatenate([np.tile(col, (len(p), 1)) for p, _, col in parts]) + rng.normal(
        0, 0.04, (len(xyz), 3)
    )
    pts = np.concatenate([xyz, np.clip(rgb, 0, 1)], axis=1).astype(np.float32)
    pts[:, :3] += rng.normal(0, 0.001, (len(pts), 3))
    idx = sample_indices(len(pts), num_points, rng)
    return pts[idx], labels[idx]


def write_synthetic_dataset(
    root: str | Path, counts: dict[str, int], seed: int = 0, num_points: int = 4000
) -> Path:
    """Write :func:`synthetic_cloud` files as ``root/<split>/NNNNN.npz``; ``counts`` maps split -> clouds."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    k = 0
    for split, n in counts.items():
        (root / split).mkdir(parents=True, exist_ok=True)
        for _ in range(n):
            points, labels = synthetic_cloud(rng, num_points)
            np.savez(root / split / f"{k:05d}.npz", points=points, labels=labels)
            k += 1
    return root
