"""A learned per-head correction of the corrected picking rule: the neck point, the head axis and the pick's
expected error from the head's own points, in a frame of the head (numpy only).

The corrected rule (`perception.picking`) misses on heads it was not shaped on: tilted heads seen from the
side or from below their equator, big heads with long bracts, heads whose tuft hides one side of the ball
(random-cultivar development set, seed 41000, true labels: 90.97 % within 5 mm, heads tilted 30-60 degrees
81.25 %). Its misses are lopsided ball centres more than wrong axes: with the TRUE axis put into the rule
only 77 % of the same heads (true instances) are within 5 mm, because the rule's axis partly makes up for
the centre error.

So a model corrects the rule's output from what the head's points look like around it. Every
quantity is expressed in the head frame `head_frame` (z: the rule's axis ê, x: the direction to the camera
across ê, y = z × x; millimetres, origin the rule's point), so the model never sees the head's pose in the
world (tilt, azimuth, the camera's height) and cannot learn one pose: only the shape of the visible points
relative to the rule's estimate and the view. Two models, both fitted by `perception.fit_pick_model`:

- `MlpPickModel` (shipped): a seed ensemble of 5 point MLPs (two tanh layers of 256 units each; the mean of
  their outputs) and one error MLP on `mlp_features` (`N_MLP_FEATURES`: the base statistics below, each
  organ's covariances, each organ's coarse (y, z) occupancy histogram and the ball cap's lean), trained with
  y -> -y mirrored copies of every head; numpy inference (the 5 point nets as one stacked product per
  layer; `bench/pick_model_dev.py --timing`). A file of the one-net MLP (before the ensemble) loads as K = 1.
- `PickModel` (the earlier one): ridge regression on `head_features` (`N_FEATURES`: per organ mean, spread,
  quantiles and count, the rule's centre and c = d·ê, and each of them times c).

Each predicts

- the offset of the true picking point from the rule's point (3, mm, head frame),
- the true head axis's x and y components in the head frame (2),
- log(residual error + 0.5 mm) of the corrected point (1): the pick's expected error, which the rule's
  confidence then carries (misses concentrate in the least confident picks).

Development sets, true labels, heads within 5 mm, the rule -> ridge -> MLP (`bench/pick_model_dev.py`,
when the MLP was one net fitted on the rule before its separation steps): random cultivars seed 41000
90.97 -> 94.05 -> 96.71 % (tilted 30-60 degrees 81.25 -> 86.11 -> 93.75 %), seed 42000 89.89 -> 92.69 ->
96.13 %, potted seed 30000 97.30 -> 99.32 -> 99.32 %, shifted-like 79.69 -> 85.94 -> 92.19 %,
overcast-like 85.71 -> 82.86 -> 85.71 %. Now (`docs/results/pick_model_dev.json`), the rule -> the one-net
MLP of three training sets (`runs/pick_model_mlp_s12.json`, main's file before the ensemble) -> the
shipped 5-net ensemble of five training sets: seed 41000 91.38 -> 96.30 -> 97.13 % (tilted 82.64 -> 93.06
-> 95.14 %), seed 42000 90.32 -> 96.34 -> 96.99 % (tilted 83.24 -> 93.64 -> 94.80 %), potted 97.30 ->
99.32 -> 100.00 %, shifted-like 84.38 -> 93.75 -> 93.75 %, overcast-like 94.29 -> 94.29 -> 91.43 % (one
head of 35 at 5.76 mm: the one net had it within 5 mm); misses in the least confident 10 % of the picks
(false picks included) 15 of 18 -> 11 of 14 on seed 41000, 13 of 17 -> 12 of 14 on seed 42000, 3 of 4 ->
3 of 4 shifted-like, 2 of 3 -> 3 of 4 overcast-like. End to end with
PointSafNet (`docs/results/pick_model_dev_pointsafnet.json`), the rule -> one net -> ensemble: seed 41000
87.27 -> 94.46 -> 95.89 %, 42000 86.02 -> 94.84 -> 95.48 %, potted 95.95 -> 99.32 -> 100.00 %,
shifted-like 65.62 -> 76.56 -> 79.69 %, overcast-like 82.86 -> 88.57 -> 88.57 %. Tried and not shipped:
the members' spread added to the expected error (`spread_weight` 2: the same points, but 0 of 4
shifted-like and 1 of 4 overcast-like misses in the least confident 10 %); for the rest see
`perception.fit_pick_model`. `predict` costs 98 µs per head against the one net's 46 µs
(`docs/results/pick_model_dev_timing.json`).

The model applies to single-view clouds with a camera centre only (the frame needs the view direction; a
fused cloud's mean view is not one camera's); `perception.picking` skips it on clean clouds (its own clean
refinements hold 99 % there) and clips its shift to `PickingConfig.pick_model_max_shift_m`.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from perception.geometry import median

__all__ = [
    "BASE_FEATURES",
    "N_FEATURES",
    "N_MLP_FEATURES",
    "N_OUTPUTS",
    "MlpPickModel",
    "PickModel",
    "head_features",
    "head_frame",
    "head_local",
    "load_pick_model",
    "mlp_features",
    "ridge_features",
    "shipped_pick_model_path",
]

QUANTILES: tuple[float, ...] = (0.1, 0.5, 0.9)
"""Quantiles of the organ points per frame axis in the features."""
ORGAN_STATS = 3 + 3 + 3 * len(QUANTILES) + 1
"""Per organ: mean (3), standard deviation (3), quantiles per axis (9), log point count (1)."""
BASE_FEATURES = 1 + 3 + 2 * ORGAN_STATS
"""c = d·ê, the rule's ball centre (3), filament stats, fruit-ball stats (all mm, head frame)."""
N_FEATURES = BASE_FEATURES + (BASE_FEATURES - 1)
"""The base features and each of them but c times c (the view's effect on every one)."""
N_OUTPUTS = 6
"""Point offset (3, mm), true axis x and y in the head frame (2, times `AXIS_SCALE`), log error (1)."""
AXIS_SCALE = 10.0
"""The axis components are regressed times this (to weigh like millimetres)."""
ERROR_FLOOR_MM = 0.5
"""The error output is log(error mm + this)."""
MAX_AXIS_TILT = 0.9
"""The corrected axis's component across the rule's axis is clipped to this (sin 64 degrees)."""


def head_frame(axis: np.ndarray, view_dir: np.ndarray) -> np.ndarray:
    """(3, 3) rows x, y, z of a head's frame: z the unit `axis` (3,), x the unit `view_dir` (3, towards the
    camera) with its component along z removed (any perpendicular when the two are parallel), y = z × x."""
    z = np.asarray(axis, dtype=np.float64)
    d = np.asarray(view_dir, dtype=np.float64)
    x = d - (d @ z) * z
    n = float(np.linalg.norm(x))
    if n < 1e-6:
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = helper - (helper @ z) * z
        n = float(np.linalg.norm(x))
    x = x / n
    z0, z1, z2 = float(z[0]), float(z[1]), float(z[2])
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    y = [z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0]  # np.cross(z, x), bit for bit
    return np.array([[x0, x1, x2], y, [z0, z1, z2]])


def _organ_stats(p: np.ndarray) -> np.ndarray:
    """(ORGAN_STATS,) statistics of (N, 3) points in mm (zeros for N = 0)."""
    n = len(p)
    if n == 0:
        return np.zeros(ORGAN_STATS)
    mean = p.sum(axis=0) / n
    std = np.sqrt(((p - mean) ** 2).sum(axis=0) / n)
    s = np.sort(p, axis=0)
    # np.quantile's default ("linear") interpolation, per axis (positions in Python floats: the same values)
    pos = [(n - 1) * q for q in QUANTILES]
    lo = [math.floor(x) for x in pos]
    hi = [min(i + 1, n - 1) for i in lo]
    frac = np.array([[x - i] for x, i in zip(pos, lo)])
    s_lo = s.take(lo, axis=0)
    quant = s_lo + (s.take(hi, axis=0) - s_lo) * frac
    return np.concatenate([mean, std, quant.ravel(), [math.log(n)]])


def head_local(
    filament: np.ndarray,
    fruit_ball: np.ndarray,
    point: np.ndarray,
    axis: np.ndarray,
    ball_center: np.ndarray,
    view_point: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray] | None:
    """A head in its frame: (filament (Nf, 3) mm, fruit ball (Nb, 3) mm, the rule's ball centre (3,) mm, all
    relative to the rule's point; c = d·ê the view's cosine with the axis; the frame (3, 3) of `head_frame`),
    or None when the camera sits on the point. Arguments as `head_features`."""
    p = np.asarray(point, dtype=np.float64)
    to_cam = np.asarray(view_point, dtype=np.float64) - p
    dist = float(np.linalg.norm(to_cam))
    if not dist > 1e-9:
        return None
    d = to_cam / dist
    frame = head_frame(axis, d)
    fil = (np.asarray(filament, dtype=np.float64).reshape(-1, 3) - p) @ frame.T * 1000.0
    ball = (np.asarray(fruit_ball, dtype=np.float64).reshape(-1, 3) - p) @ frame.T * 1000.0
    centre = (np.asarray(ball_center, dtype=np.float64) - p) @ frame.T * 1000.0
    return fil, ball, centre, float(d @ frame[2]), frame


def _base_features(fil: np.ndarray, ball: np.ndarray, centre: np.ndarray, c: float) -> np.ndarray:
    """(BASE_FEATURES,) c, the centre (3) and both organs' `_organ_stats`, from `head_local`'s output."""
    return np.concatenate([[c], centre, _organ_stats(fil), _organ_stats(ball)])


def ridge_features(fil: np.ndarray, ball: np.ndarray, centre: np.ndarray, c: float) -> np.ndarray:
    """(N_FEATURES,) the ridge model's features from `head_local`'s output: the base features and each of
    them but c times c."""
    base = _base_features(fil, ball, centre, c)
    return np.concatenate([base, c * base[1:]])


def head_features(
    filament: np.ndarray,
    fruit_ball: np.ndarray,
    point: np.ndarray,
    axis: np.ndarray,
    ball_center: np.ndarray,
    view_point: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The ridge model's features of one head and its frame.

    Args:
        filament: (Nf, 3) metres, the head's filament points; fruit_ball: (Nb, 3) metres, its ball points.
        point: (3,) the rule's picking point, metres; axis: (3,) its unit axis ê; ball_center: (3,) the ball
            centre it used, metres.
        view_point: (3,) the camera centre, metres.

    Returns:
        ((N_FEATURES,) float64, frame (3, 3) of `head_frame`), or None when the camera sits on the point.
    """
    local = head_local(filament, fruit_ball, point, axis, ball_center, view_point)
    if local is None:
        return None
    return ridge_features(*local[:4]), local[4]


HIST_Y_MM: tuple[float, ...] = (-20.0, -10.0, 0.0, 10.0, 20.0)
"""Bin edges across the view (head-frame y, mm) of the MLP's occupancy histograms."""
HIST_Z_MM: tuple[float, ...] = (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0)
"""Bin edges along the rule's axis (head-frame z, mm, 0 at the rule's point) of the histograms."""
N_HIST = (len(HIST_Y_MM) - 1) * (len(HIST_Z_MM) - 1)
"""Cells per organ histogram."""
N_MLP_FEATURES = BASE_FEATURES + 2 * 3 + 2 * N_HIST + 2
"""The base features, each organ's covariances xy, xz, yz (mm²), each organ's (y, z) occupancy histogram
and two shape numbers of the ball's cap (`mlp_features`)."""


_INNER_Y = np.asarray(HIST_Y_MM[1:-1])
_INNER_Z = np.asarray(HIST_Z_MM[1:-1])


def _hist(p: np.ndarray) -> np.ndarray:
    """(N_HIST,) fraction of (N, 3) head-frame points per (y, z) cell, clamped to the edge cells."""
    if len(p) == 0:
        return np.zeros(N_HIST)
    # the inner edges only: searchsorted then puts every point in 0 .. bins - 1 (outside: the edge cells)
    iy = np.searchsorted(_INNER_Y, p[:, 1], side="right")
    iz = np.searchsorted(_INNER_Z, p[:, 2], side="right")
    return np.bincount(iy * (len(HIST_Z_MM) - 1) + iz, minlength=N_HIST) / len(p)


def _cov(p: np.ndarray) -> np.ndarray:
    """(3,) covariances xy, xz, yz (mm²) of (N, 3) points (zeros for N < 2)."""
    if len(p) < 2:
        return np.zeros(3)
    q = p - p.sum(axis=0) / len(p)
    return np.array([q[:, 0] @ q[:, 1], q[:, 0] @ q[:, 2], q[:, 1] @ q[:, 2]]) / len(p)


def mlp_features(fil: np.ndarray, ball: np.ndarray, centre: np.ndarray, c: float) -> np.ndarray:
    """(N_MLP_FEATURES,) the MLP's features from `head_local`'s output (filament, ball (N, 3) mm, centre (3,)
    mm, c): the base features, each organ's covariances, each organ's (y, z) occupancy histogram, and the
    mean depth x and mean y of the ball's points above minus below their median height (the cap's lean
    towards the camera and across the view, mm)."""
    if len(ball) >= 2:
        zmed = median(ball[:, 2])
        above = ball[:, 2] >= zmed
        up, down = ball[above], ball[~above]
        nu, nd = len(up), len(down)  # column sums / counts: np.mean, bit for bit
        tilt = [float(up[:, 0].sum() / nu - down[:, 0].sum() / nd) if nd else 0.0]
        lat = [float(up[:, 1].sum() / nu - down[:, 1].sum() / nd) if nd else 0.0]
    else:
        tilt, lat = [0.0], [0.0]
    return np.concatenate(
        [_base_features(fil, ball, centre, c), _cov(fil), _cov(ball), _hist(fil), _hist(ball), tilt, lat]
    )


def apply_outputs(
    out: np.ndarray, frame: np.ndarray, point: np.ndarray, max_shift_m: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """A model's (N_OUTPUTS,) outputs of one head applied: the corrected point (3,) metres (the shift clipped
    to `max_shift_m`), unit axis (3,) (tilt across the rule's axis clipped to `MAX_AXIS_TILT`) and the
    expected error, mm (>= 0); `frame` (3, 3) the head's frame, `point` (3,) the rule's point."""
    shift = out[:3] / 1000.0
    n = float(np.linalg.norm(shift))
    if n > max_shift_m:
        shift *= max_shift_m / n
    across = out[3:5] / AXIS_SCALE
    m = float(np.linalg.norm(across))
    if m > MAX_AXIS_TILT:
        across *= MAX_AXIS_TILT / m
    local = np.array([across[0], across[1], np.sqrt(max(0.0, 1.0 - float(across @ across)))])
    axis = local @ frame
    error_mm = max(0.0, float(np.exp(out[5])) - ERROR_FLOOR_MM)
    return np.asarray(point, dtype=np.float64) + shift @ frame, axis / np.linalg.norm(axis), error_mm


@dataclass(frozen=True)
class PickModel:
    """Ridge model of the rule's residuals: ``out = ((x - mean) / scale) @ weights + bias``.

    Attributes:
        mean, scale: (N_FEATURES,) feature standardisation.
        weights: (N_FEATURES, N_OUTPUTS) as nested tuples; bias: (N_OUTPUTS,).
    """

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    weights: tuple[tuple[float, ...], ...]
    bias: tuple[float, ...]

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=np.float64)
        ok = (
            len(self.mean) == len(self.scale) == N_FEATURES
            and w.shape == (N_FEATURES, N_OUTPUTS)
            and len(self.bias) == N_OUTPUTS
            and np.all(np.isfinite(np.concatenate([self.mean, self.scale, w.ravel(), self.bias])))
            and min(self.scale) > 0
        )
        if not ok:
            raise ValueError(
                f"PickModel needs {N_FEATURES} finite means and positive scales, ({N_FEATURES}, {N_OUTPUTS}) "
                f"finite weights and {N_OUTPUTS} biases (features of perception.pick_model.head_features)"
            )
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_mean", np.asarray(self.mean, dtype=np.float64))
        object.__setattr__(self, "_scale", np.asarray(self.scale, dtype=np.float64))
        object.__setattr__(self, "_bias", np.asarray(self.bias, dtype=np.float64))

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(..., N_OUTPUTS) outputs of (..., N_FEATURES) feature rows."""
        return ((np.asarray(x, dtype=np.float64) - self._mean) / self._scale) @ self._w + self._bias

    def features(self, *head: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """`head_features` of (filament, fruit_ball, point, axis, ball_center, view_point)."""
        return head_features(*head)

    def correct(
        self, features: np.ndarray, frame: np.ndarray, point: np.ndarray, max_shift_m: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The corrected point (3,) metres, axis (3,) unit and expected error (mm) of one head.

        Args:
            features: (N_FEATURES,) and frame: (3, 3), from `features`; point: (3,) the rule's point.
            max_shift_m: the point moves at most this far, metres.
        """
        return apply_outputs(self.predict(features), frame, point, max_shift_m)

    def to_json(self) -> dict:
        return {k: [list(r) for r in v] if k == "weights" else list(v) for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict) -> PickModel:
        try:
            return cls(
                mean=tuple(float(v) for v in d["mean"]),
                scale=tuple(float(v) for v in d["scale"]),
                weights=tuple(tuple(float(v) for v in row) for row in d["weights"]),
                bias=tuple(float(v) for v in d["bias"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"not a pick model (needs mean, scale, weights, bias): {err}") from err


Layers = tuple[tuple[tuple[tuple[float, ...], ...], tuple[float, ...]], ...]
"""An MLP's layers: (weight (n_in, n_out) as nested tuples, bias (n_out,)) each; tanh between them."""


def _layers_array(layers: Layers) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)) for w, b in layers]


def _chain_ok(layers: list[tuple[np.ndarray, np.ndarray]], n_in: int, n_out: int) -> bool:
    """Whether the layers map n_in to n_out features with finite weights."""
    n = n_in
    for w, b in layers:
        if w.ndim != 2 or w.shape[0] != n or b.shape != (w.shape[1],):
            return False
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            return False
        n = w.shape[1]
    return bool(layers) and n == n_out


def mlp_forward(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    """(..., n_out) of an MLP (tanh hidden layers, linear last layer) on (..., n_in) rows."""
    h = x
    for k, (w, b) in enumerate(layers):
        h = h @ w + b
        if k < len(layers) - 1:
            h = np.tanh(h)
    return h


def _stack_nets(nets: list[list[tuple[np.ndarray, np.ndarray]]]) -> tuple | None:
    """K > 1 point nets of one shape with three layers as stacked arrays for `_stacked_forward` (one matrix
    product per layer for all members instead of K), else None."""
    if len(nets) < 2 or any(len(n) != 3 for n in nets):
        return None
    if any(a.shape != b.shape for n in nets[1:] for la, lb in zip(n, nets[0]) for a, b in zip(la, lb)):
        return None
    w1 = np.concatenate([n[0][0] for n in nets], axis=1)  # (F, K H)
    b1 = np.concatenate([n[0][1] for n in nets])
    w2, b2 = np.stack([n[1][0] for n in nets]), np.stack([n[1][1] for n in nets])[:, None]
    w3, b3 = np.stack([n[2][0] for n in nets]), np.stack([n[2][1] for n in nets])[:, None]
    return len(nets), w1, b1, w2, b2, w3, b3


def _stacked_forward(stacked: tuple, z: np.ndarray) -> np.ndarray:
    """(K, ..., n_out) of K stacked three-layer tanh nets (`_stack_nets`) on (..., F) standardised rows: the
    same as each member's `mlp_forward` (up to rounding)."""
    k, w1, b1, w2, b2, w3, b3 = stacked
    lead = z.shape[:-1]
    h = np.tanh(z.reshape(-1, z.shape[-1]) @ w1 + b1)  # (N, K H)
    h = h.reshape(len(h), k, -1).transpose(1, 0, 2)  # (K, N, H)
    h = np.tanh(h @ w2 + b2)
    out = h @ w3 + b3  # (K, N, n_out)
    return out.reshape(k, *lead, out.shape[-1])


@dataclass(frozen=True)
class MlpPickModel:
    """A seed ensemble of small MLPs on the standardised `mlp_features`: each of ``point_nets`` gives the
    point offset (3, mm) and the true axis x, y (2, times `AXIS_SCALE`), their mean is the model's; the
    ``error_layers`` net gives the log expected error (1); each output then ``out * out_scale + out_mean``
    (N_OUTPUTS,): the same outputs as `PickModel`'s (fitted by
    `perception.fit_pick_model.fit_mlp_pick_model`). With K > 1 nets the expected error also grows by
    ``spread_weight`` times the nets' spread (the norm of the per-axis standard deviation of their point
    offsets, mm): heads the nets disagree on are less certain.

    Attributes:
        mean, scale: (N_MLP_FEATURES,) feature standardisation.
        point_nets: K >= 1 `Layers`, each N_MLP_FEATURES -> 5; error_layers: `Layers`, N_MLP_FEATURES -> 1.
        out_mean, out_scale: (N_OUTPUTS,) output de-standardisation.
        spread_weight: >= 0, mm of expected error per mm of the nets' spread.
    """

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    point_nets: tuple[Layers, ...]
    error_layers: Layers
    out_mean: tuple[float, ...]
    out_scale: tuple[float, ...]
    spread_weight: float = 0.0

    def __post_init__(self) -> None:
        try:
            points = [_layers_array(net) for net in self.point_nets]
            error = _layers_array(self.error_layers)
            vec = np.asarray([*self.mean, *self.scale, *self.out_mean, *self.out_scale], dtype=np.float64)
            spread = float(self.spread_weight)
        except (TypeError, ValueError):
            points, error, vec, spread = [], [], np.zeros(0), -1.0
        ok = (
            len(self.mean) == len(self.scale) == N_MLP_FEATURES
            and len(self.out_mean) == len(self.out_scale) == N_OUTPUTS
            and len(vec) == 2 * (N_MLP_FEATURES + N_OUTPUTS)
            and np.all(np.isfinite(vec))
            and min(self.scale) > 0
            and min(self.out_scale) > 0
            and len(points) >= 1
            and all(_chain_ok(p, N_MLP_FEATURES, N_OUTPUTS - 1) for p in points)
            and _chain_ok(error, N_MLP_FEATURES, 1)
            and math.isfinite(spread)
            and spread >= 0.0
        )
        if not ok:
            raise ValueError(
                f"MlpPickModel needs {N_MLP_FEATURES} finite means and positive scales, one or more finite "
                f"point nets {N_MLP_FEATURES} -> 5, a finite error net {N_MLP_FEATURES} -> 1, {N_OUTPUTS} "
                "output means and positive scales and a finite spread_weight >= 0 (features of "
                "perception.pick_model.mlp_features)"
            )
        object.__setattr__(self, "_points", points)
        object.__setattr__(self, "_stacked", _stack_nets(points))
        object.__setattr__(self, "_error", error)
        object.__setattr__(self, "_mean", np.asarray(self.mean, dtype=np.float64))
        object.__setattr__(self, "_scale", np.asarray(self.scale, dtype=np.float64))
        object.__setattr__(self, "_out_mean", np.asarray(self.out_mean, dtype=np.float64))
        object.__setattr__(self, "_out_scale", np.asarray(self.out_scale, dtype=np.float64))

    def features(self, *head: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(`mlp_features` (N_MLP_FEATURES,), frame (3, 3)) of (filament, fruit_ball, point, axis,
        ball_center, view_point) as `head_features` takes them; None when the camera sits on the point."""
        local = head_local(*head)
        if local is None:
            return None
        return mlp_features(*local[:4]), local[4]

    def net_outputs(self, x: np.ndarray) -> np.ndarray:
        """(K, ..., 5) each point net's de-standardised outputs of (..., N_MLP_FEATURES) feature rows."""
        return self._nets((np.asarray(x, dtype=np.float64) - self._mean) / self._scale)

    def _nets(self, z: np.ndarray) -> np.ndarray:
        """`net_outputs` of standardised rows `z`."""
        if self._stacked is not None:
            raw = _stacked_forward(self._stacked, z)
        else:
            raw = np.stack([mlp_forward(p, z) for p in self._points])
        return raw * self._out_scale[:5] + self._out_mean[:5]

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(..., N_OUTPUTS) outputs of (..., N_MLP_FEATURES) feature rows: the point nets' mean, and
        log(expected error + ERROR_FLOOR_MM) of the error net plus ``spread_weight`` times the spread."""
        z = (np.asarray(x, dtype=np.float64) - self._mean) / self._scale
        nets = self._nets(z)
        log_err = mlp_forward(self._error, z) * self._out_scale[5] + self._out_mean[5]
        if len(nets) > 1 and self.spread_weight > 0:
            spread = np.linalg.norm(nets[..., :3].std(axis=0), axis=-1)[..., None]
            log_err = np.log(np.exp(log_err) + self.spread_weight * spread)
        return np.concatenate([nets.mean(axis=0), log_err], axis=-1)

    def correct(
        self, features: np.ndarray, frame: np.ndarray, point: np.ndarray, max_shift_m: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """As `PickModel.correct`, on `features`' output."""
        return apply_outputs(self.predict(features), frame, point, max_shift_m)

    def to_json(self) -> dict:
        def layers(ls: Layers) -> list[dict]:
            return [{"weight": [list(r) for r in w], "bias": list(b)} for w, b in ls]

        return {
            "kind": "mlp",
            "mean": list(self.mean),
            "scale": list(self.scale),
            "point_nets": [layers(net) for net in self.point_nets],
            "error_layers": layers(self.error_layers),
            "out_mean": list(self.out_mean),
            "out_scale": list(self.out_scale),
            "spread_weight": self.spread_weight,
        }

    @classmethod
    def from_json(cls, d: dict) -> MlpPickModel:
        """From `to_json`'s dict; a file of the one-net model before the ensemble (``point_layers``, no
        ``spread_weight``) loads as K = 1."""

        def layers(ls: list) -> Layers:
            return tuple(
                (
                    tuple(tuple(float(v) for v in r) for r in lay["weight"]),
                    tuple(float(v) for v in lay["bias"]),
                )
                for lay in ls
            )

        try:
            nets = d["point_nets"] if "point_nets" in d else [d["point_layers"]]
            if not isinstance(nets, list):
                raise TypeError("point_nets must be a list of nets")
            return cls(
                mean=tuple(float(v) for v in d["mean"]),
                scale=tuple(float(v) for v in d["scale"]),
                point_nets=tuple(layers(net) for net in nets),
                error_layers=layers(d["error_layers"]),
                out_mean=tuple(float(v) for v in d["out_mean"]),
                out_scale=tuple(float(v) for v in d["out_scale"]),
                spread_weight=float(d.get("spread_weight", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(
                "not an MLP pick model (needs mean, scale, point_nets, error_layers, out_mean, out_scale; "
                f"layers of weight and bias): {str(err).splitlines()[0] if str(err) else type(err).__name__}"
            ) from err


def shipped_pick_model_path() -> Path:
    """`assets/weights/pick_model.json`, the model `PickingConfig(pick_model="shipped")` loads."""
    return Path(str(importlib.resources.files("assets").joinpath("weights", "pick_model.json")))


@functools.lru_cache(maxsize=4)
def load_pick_model(path: str = "shipped") -> PickModel | MlpPickModel:
    """The model in a JSON written by ``python -m safflower_cli.fit_pick_model --out PATH`` ("shipped": the
    shipped one): an `MlpPickModel` where its ``kind`` is "mlp", a `PickModel` where it is "ridge" or absent;
    FileNotFoundError with the command that makes it, ValueError (one line) for another file."""
    file = shipped_pick_model_path() if path == "shipped" else Path(path)
    if not file.is_file():
        if path == "shipped":
            raise FileNotFoundError(
                f"{file} is missing; fit it with: make pick-model (python -m safflower_cli.fit_pick_model)"
            )
        raise FileNotFoundError(
            f"pick model {file}: no such file (write one: python -m safflower_cli.fit_pick_model --out PATH)"
        )
    try:
        with open(file) as f:
            d = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{file} is not a pick model JSON: {err}") from err
    d = d.get("model", d) if isinstance(d, dict) else d
    if not isinstance(d, dict):
        raise ValueError(f"{file} is not a pick model JSON (needs an object)")
    kind = d.get("kind", "ridge")
    if kind == "mlp":
        return MlpPickModel.from_json(d)
    if kind == "ridge":
        return PickModel.from_json(d)
    raise ValueError(f"{file}: unknown pick model kind {kind!r} (valid: 'ridge', 'mlp')")
