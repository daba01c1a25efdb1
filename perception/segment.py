"""Per-point organ segmentation of a whole cloud with trained weights (the env's and the demo's entry point).

``Segmenter.from_weights("pointsafnet")`` loads the shipped ``assets/weights/pointsafnet.pt``; ``predict``
samples N points the way ``perception.preprocess`` does (farthest-point sampling unless the checkpoint says
otherwise; more than N for a cloud sparser than the training samples, see
``perception.data.density_matched_sample``), normalises them (``perception.data.normalize_points``), keeps
the channels the network takes (``perception.data.select_channels``: xyz only for an xyz model), runs it
and gives each of the M input points the label of its nearest sampled point (``scipy.spatial.cKDTree``).
With ``votes`` > 1 it does this for that many independent samples of the cloud and gives each point the class
of the highest summed probability (test-time voting: points no sample holds are labelled from several
neighbourhoods). It runs the network's inference form (``perception.models.blocks.fuse_batchnorm``: BatchNorms
folded into the layers before them, first layers computed per point before the gathers, linear layers on
torch's oneDNN kernel): the same labels, logits within float rounding (``bench/network_same.py``).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from perception.data import (
    MAX_DENSITY_FACTOR,
    _density_matched,
    matching_spacing,
    normalize_points,
    select_channels,
)
from perception.labels import CLASS_NAMES, to_project_labels
from perception.models import MODEL_NAMES, TRAIN_HINT, load_checkpoint
from perception.models.blocks import fuse_batchnorm
from perception.validate import check_points


def shipped_weights_path(name: str) -> Path:
    """Path of the shipped weights ``assets/weights/<name>.pt`` (it may not exist)."""
    return Path(str(importlib.resources.files("assets").joinpath("weights", f"{name}.pt")))


def shipped_weight_names() -> tuple[str, ...]:
    """Names of the shipped weights (``assets/weights/<name>.pt``)."""
    folder = Path(str(importlib.resources.files("assets").joinpath("weights")))
    return tuple(sorted(p.stem for p in folder.glob("*.pt")))


AUTO_WEIGHTS = "auto"
"""`--weights auto`: the shipped ``pointsafnet`` for a cloud with colours, ``pointsafnet_xyz`` without."""

XYZ_WEIGHTS = "pointsafnet_xyz"
"""The shipped model that takes xyz only (`--weights auto` on a colourless cloud)."""


def auto_weights(weights: str | Path, colourless: bool) -> str | Path:
    """`weights`, or for ``"auto"`` the shipped model that fits the cloud (`AUTO_WEIGHTS`)."""
    if str(weights) != AUTO_WEIGHTS:
        return weights
    return XYZ_WEIGHTS if colourless else "pointsafnet"


def resolve_weights(path_or_name: str | Path) -> Path:
    """A checkpoint path, or the name of shipped weights (``"pointsafnet"``, ``"pointsafnet_xyz"``, ...:
    `shipped_weight_names`; a model name of ``MODEL_NAMES`` whose weights are not shipped says how to train
    them).

    Raises:
        FileNotFoundError: neither an existing file nor shipped weights (the message says how to train one).
    """
    p = Path(path_or_name)
    if p.is_file():
        return p
    name = str(path_or_name)
    if name in shipped_weight_names():
        return shipped_weights_path(name)
    if name in MODEL_NAMES:
        shipped = shipped_weights_path(name)
        raise FileNotFoundError(
            f"shipped weights {shipped} are missing; " + TRAIN_HINT.format(model=name)
            + f" and copy RUN/best.pt to {shipped}"
        )  # fmt: skip
    raise FileNotFoundError(
        f"no weights file {p} (and not shipped weights: {', '.join(shipped_weight_names())}); "
        + TRAIN_HINT.format(model="pointsafnet")
    )


class Segmenter:
    """A trained segmentation network wrapped for whole clouds.

    Args:
        model: network from ``perception.models.load_checkpoint`` (or ``build_model``).
        meta: checkpoint metadata (``num_points`` is used when ``num_points`` is None; ``sample_spacing_m``,
            the training samples' density, turns on density matching).
        num_points: points N fed to the network per cloud.
        device: torch device for inference.
        density_matching: feed a sparse cloud more than N points, as many as bring it to the training
            samples' density (``perception.data.density_matched_sample``; at most 4 N); needs the
            checkpoint's ``sample_spacing_m`` (``safflower train`` records it; ``safflower calibrate`` adds
            it to an older checkpoint), a network with centroids (not PointNet) and the training N (no
            `num_points` override). False: always N.
        votes: independent samples per cloud whose class probabilities are summed (>= 1; 1: one pass, the
            labels of that sample's argmax).
        min_density_factor: with density matching, a cloud denser than the training samples is thinned to
            their density, to at least this multiple of N points (in (0, 1]; 1: never fewer than N;
            ``perception.data.density_matched_sample``'s `min_factor`).
    """

    def __init__(
        self,
        model: nn.Module,
        meta: dict | None = None,
        num_points: int | None = None,
        device: str | torch.device = "cpu",
        density_matching: bool = True,
        votes: int = 1,
        min_density_factor: float = 1.0,
    ) -> None:
        if isinstance(votes, bool) or not isinstance(votes, int) or votes < 1:
            raise ValueError(f"votes must be an integer >= 1, got {votes!r}")
        if not 0.0 < float(min_density_factor) <= 1.0:
            raise ValueError(f"min_density_factor must be in (0, 1], got {min_density_factor!r}")
        self.votes = votes
        self.min_density_factor = float(min_density_factor)
        self.meta = dict(meta or {})
        self.num_points = int(self.meta.get("num_points", 1024) if num_points is None else num_points)
        spacing = matching_spacing(model, self.meta, self.num_points)
        self.reference_spacing_m = spacing if density_matching else None
        if self.num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {self.num_points}")
        self.sampling = str(self.meta.get("sampling", "fps"))
        if self.sampling not in ("fps", "random"):
            raise ValueError(f"checkpoint sampling must be 'fps' or 'random', got {self.sampling!r}")
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        # what predict runs: the same network with its norms and depthwise steps folded (the same labels)
        self.inference_model = fuse_batchnorm(self.model)

    @classmethod
    def from_weights(
        cls,
        path_or_name: str | Path = "pointsafnet",
        num_points: int | None = None,
        device: str = "cpu",
        density_matching: bool = True,
        votes: int = 1,
        min_density_factor: float = 1.0,
    ) -> Segmenter:
        """Load a checkpoint file or a shipped model by name (see :func:`resolve_weights`)."""
        model, meta = load_checkpoint(resolve_weights(path_or_name), map_location=device)
        return cls(model, meta, num_points, device, density_matching, votes, min_density_factor)

    @property
    def name(self) -> str:
        return str(self.meta.get("name", type(self.model).__name__))

    @property
    def classes(self) -> tuple[str, ...]:
        """The model's class map: the name of each output id (this project's four organs unless it was
        trained with `safflower train --classes`)."""
        return tuple(self.meta.get("classes", CLASS_NAMES))

    def organ_labels(self, labels: np.ndarray) -> np.ndarray:
        """(M,) output ids of `predict` -> this project's organ ids (`perception.labels`), matched by class
        name; a class that is none of the four organs becomes -1 (the picking rule ignores it)."""
        labels = np.asarray(labels, dtype=np.int64)
        return labels if self.classes == CLASS_NAMES else to_project_labels(labels, self.classes)

    def predict(self, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Label every point of a cloud.

        Args:
            points: (M, 6) float xyz (metres) + rgb (0..1).
            rng: generator for the choice of the network points (drawn from once per vote); None uses a
                fixed seed (deterministic).

        Returns:
            (M,) int64 class ids (``perception.labels``).
        """
        return self.predict_sampled(points, rng)[0]

    @torch.inference_mode()
    def confidence(self, points: np.ndarray, rng: np.random.Generator | None = None) -> float:
        """Mean top class probability over one sample of network points (0..1): how sure the network is
        of a cloud's labels; `perception.pipeline.choose_up` compares orientations of one cloud with it.

        Args:
            points: (M, 6) float xyz (metres) + rgb (0..1).
            rng: generator of the network points (one draw, as the first vote of `predict`); None: seed 0.
        """
        points = np.asarray(check_points(points, "points"), dtype=np.float32)
        _, logits = self._one_pass(points, np.random.default_rng(0) if rng is None else rng)
        return float(logits.softmax(-1).max(-1).values.mean())

    def _one_pass(self, points: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, torch.Tensor]:
        """One network pass: the sampled rows (K,) of the validated (M, 6) float32 `points` (density
        matched) and their (K, C) logits."""
        idx, logits, _ = self._pass(points, rng)
        return idx, logits

    def _pass(
        self, points: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, torch.Tensor, tuple[cKDTree, bool] | None]:
        """`_one_pass`, and (the k-d tree of the sampled points' xyz, whether they are pairwise distinct)
        when the density matching built one on exactly them (else None): `predict_sampled` labels the
        cloud's points with it."""
        idx, scale, tree, distinct = _density_matched(
            points[:, :3], self.num_points, self.sampling, rng, self.reference_spacing_m,
            MAX_DENSITY_FACTOR, self.min_density_factor,
        )  # fmt: skip
        x = torch.from_numpy(select_channels(normalize_points(points[idx]), self.model))  # xyz only for 3
        logits = self.inference_model(x.unsqueeze(0).to(self.device), centroid_scale=scale)[0]
        return idx, logits, None if tree is None else (tree, distinct)

    @staticmethod
    def _nearest(points: np.ndarray, idx: np.ndarray, tree: tuple[cKDTree, bool] | None) -> np.ndarray:
        """(M,) the sampled point (a position in `idx`) nearest to each of `points`. With pairwise distinct
        sampled points each sampled row is its own nearest (at distance 0, every other one further), so
        only the other rows are queried: the same answer."""
        if tree is None:
            return cKDTree(points[idx, :3]).query(points[:, :3], k=1)[1]
        kd, distinct = tree
        if not distinct:
            return kd.query(points[:, :3], k=1)[1]
        nearest = np.empty(len(points), dtype=np.int64)
        nearest[idx] = np.arange(len(idx))
        rest = np.ones(len(points), dtype=bool)
        rest[idx] = False
        if rest.any():
            nearest[rest] = kd.query(points[rest, :3], k=1)[1]
        return nearest

    @torch.inference_mode()
    def predict_sampled(
        self, points: np.ndarray, rng: np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict`, and the rows of the first vote's network points ((K,) int64: the points
        ``perception.evaluate`` scores, the sample ``CloudDataset.eval_sample_matched`` draws for the same
        generator)."""
        points = np.asarray(check_points(points, "points"), dtype=np.float32)
        rng = np.random.default_rng(0) if rng is None else rng
        first, total = None, None
        for _ in range(self.votes):
            idx, logits, tree = self._pass(points, rng)
            if self.votes == 1:  # one pass: its labels, each point that of its nearest sampled point
                pred = logits.argmax(-1).cpu().numpy().astype(np.int64)
                if len(points) <= len(idx):  # every point was sampled at least once
                    out = np.empty(len(points), dtype=np.int64)
                    out[idx] = pred
                    return out, idx
                return pred[self._nearest(points, idx, tree)], idx
            prob = logits.softmax(-1).cpu().numpy().astype(np.float64)
            nearest = self._nearest(points, idx, tree)
            total = prob[nearest] if total is None else total + prob[nearest]
            first = idx if first is None else first
        return total.argmax(1).astype(np.int64), first
