"""PointNet++ segmentation (single- and multi-scale grouping) and PointSafNet, one configurable network.

PointSafNet (Agronomy 2025) is PointNet++-MSG with Star Blocks in SA2 (wrapped by depth-wise separable
layers), Contextual Anchor Attention in SA3 and depth-wise separable layers in the SA3 MLP; every placement
is a switch (``dsc_layers``, ``star_layers``, ``caa_layers``; SA layers are numbered from 1) for the paper's
ablations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from perception.models.blocks import (
    LAYER_FOLDS,
    ContextualAnchorAttention,
    DepthwiseSeparable,
    FoldedDepthwiseLinear,
    LinearBNReLU,
    StarBlock,
    inference_linear,
)
from perception.models.grouping import (
    ball_query_scales,
    farthest_point_sample,
    index_points,
    three_nn_interpolate,
)


@dataclass(frozen=True)
class SASpec:
    """One set-abstraction layer.

    Attributes:
        npoint: centroids S sampled by FPS; ``None`` groups all points into one (global) centroid.
        radii: ball radius per scale, in normalised coordinate units (see
            ``perception.data.normalize_points``).
        nsamples: neighbours K per scale.
        mlps: per-scale MLP widths; the layer outputs the concatenation of each scale's last width.
    """

    npoint: int | None
    radii: tuple[float, ...]
    nsamples: tuple[int, ...]
    mlps: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        if self.npoint is not None and self.npoint < 1:
            raise ValueError(f"SASpec.npoint must be >= 1 or None, got {self.npoint}")
        if not self.mlps or any(not m or min(m) < 1 for m in self.mlps):
            raise ValueError(f"SASpec.mlps must be non-empty tuples of positive widths, got {self.mlps}")
        if self.npoint is not None:
            if not (len(self.radii) == len(self.nsamples) == len(self.mlps)):
                raise ValueError(
                    f"SASpec radii, nsamples and mlps need one entry per scale, got {len(self.radii)}, "
                    f"{len(self.nsamples)}, {len(self.mlps)}"
                )
            if min(self.radii) <= 0 or min(self.nsamples) < 1:
                raise ValueError(
                    f"SASpec radii must be > 0 and nsamples >= 1, got {self.radii}, {self.nsamples}"
                )
        elif len(self.mlps) != 1:
            raise ValueError("a global SASpec (npoint=None) has exactly one MLP")

    @property
    def out_channels(self) -> int:
        return sum(m[-1] for m in self.mlps)

    @classmethod
    def from_dict(cls, d: dict) -> SASpec:
        return cls(
            npoint=d.get("npoint"),
            radii=tuple(float(r) for r in d.get("radii", ())),
            nsamples=tuple(int(k) for k in d.get("nsamples", ())),
            mlps=tuple(tuple(int(w) for w in m) for m in d["mlps"]),
        )


def _scale_mlp(in_channels: int, widths: Sequence[int], dsc: bool, star: bool, literal: bool, expansion: int):
    """Per-scale shared MLP; with ``star`` the first two layers are DSC with a Star Block between them."""
    layers: list[nn.Module] = []
    c = in_channels
    for j, w in enumerate(widths):
        use_dsc = dsc or (star and j < 2)
        layers.append(DepthwiseSeparable(c, w, literal) if use_dsc else LinearBNReLU(c, w))
        c = w
        if star and j == 0:
            layers.append(StarBlock(c, expansion, literal))
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """PointNet++ set abstraction (single- or multi-scale grouping) with optional DSC, Star Block and CAA.

    CAA, when enabled, gates the layer's input point features (k-NN over the input points) before grouping.
    """

    def __init__(
        self,
        spec: SASpec,
        in_features: int,
        *,
        dsc: bool = False,
        star: bool = False,
        caa: bool = False,
        literal: bool = False,
        star_expansion: int = 4,
    ) -> None:
        super().__init__()
        self.spec = spec
        self.caa = ContextualAnchorAttention(in_features, literal) if caa and in_features > 0 else None
        self.scales = nn.ModuleList(
            _scale_mlp(in_features + 3, m, dsc, star, literal, star_expansion) for m in spec.mlps
        )

    def forward(
        self, xyz: torch.Tensor, feats: torch.Tensor | None, npoint: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """xyz: (B, N, 3), feats: (B, N, C) or None -> new_xyz (B, S, 3), new_feats (B, S, C_out).

        ``npoint``: the centroid count S (default the spec's; ignored by a global layer)."""
        if self.caa is not None and feats is not None:
            feats = self.caa(xyz, feats)
        if self.spec.npoint is None:
            grouped = xyz if feats is None else torch.cat([xyz, feats], dim=-1)
            new_feats = self.scales[0](grouped.unsqueeze(1)).amax(dim=2)
            return xyz.mean(dim=1, keepdim=True), new_feats
        new_xyz = index_points(xyz, farthest_point_sample(xyz, npoint or self.spec.npoint))
        source = xyz if feats is None else torch.cat([xyz, feats], dim=-1)
        centre = new_xyz.unsqueeze(2)  # (B, S, 1, 3)
        outs = []
        idxs = ball_query_scales(self.spec.radii, self.spec.nsamples, xyz, new_xyz)  # (B, S, K) per scale
        for idx, mlp in zip(idxs, self.scales):
            grouped = index_points(source, idx)  # (B, S, K, 3 + C): xyz relative to the centroid, then feats
            grouped[..., :3] -= centre
            outs.append(mlp(grouped).amax(dim=2))
        return new_xyz, torch.cat(outs, dim=-1)


class FeaturePropagation(nn.Module):
    """PointNet++ feature propagation: 3-NN inverse-distance interpolation, skip concat, shared MLP."""

    def __init__(self, in_channels: int, mlp: Sequence[int]) -> None:
        super().__init__()
        layers, c = [], in_channels
        for w in mlp:
            layers.append(LinearBNReLU(c, w))
            c = w
        self.mlp = nn.Sequential(*layers)

    def forward(
        self, xyz1: torch.Tensor, xyz2: torch.Tensor, feats1: torch.Tensor | None, feats2: torch.Tensor
    ) -> torch.Tensor:
        """xyz1: (B, N, 3) targets, xyz2: (B, S, 3) sources, feats1: (B, N, C1) skip, feats2: (B, S, C2)."""
        h = three_nn_interpolate(xyz1, xyz2, feats2)
        if feats1 is not None:
            h = torch.cat([feats1, h], dim=-1)
        return self.mlp(h)


def _check_layers(name: str, layers: Sequence[int], n: int) -> tuple[int, ...]:
    layers = tuple(int(i) for i in layers)
    if any(i < 1 or i > n for i in layers):
        raise ValueError(f"{name} must hold SA layer numbers in 1..{n}, got {layers}")
    return layers


class PointNet2Seg(nn.Module):
    """PointNet++ part/semantic segmentation network (SSG, MSG or PointSafNet, by its specs and switches).

    Args:
        sa: set-abstraction specs, shallow to deep (the last normally global, ``npoint=None``).
        fp: feature-propagation MLP widths, deepest first (one per SA layer).
        num_classes: output classes.
        in_channels: per-point input channels; the first 3 are xyz, the rest (e.g. rgb) are features.
        head_width: width of the per-point head layer.
        dropout: dropout before the classifier.
        dsc_layers: SA layers (1-based) whose MLPs use depth-wise separable layers.
        star_layers: SA layers with a Star Block (between two DSC layers) in each scale's MLP.
        caa_layers: SA layers whose input features are gated by Contextual Anchor Attention.
        literal_blocks: use the literal image-style Star/CAA/DSC kernels (mix by tensor order) instead of the
            order-safe adaptation.
        star_expansion: Star Block channel expansion factor.
    """

    scales_centroids = True
    """Density matching applies: ``forward(x, centroid_scale)`` keeps the centroids' training spacing."""

    def __init__(
        self,
        sa: Sequence[SASpec | dict],
        fp: Sequence[Sequence[int]],
        num_classes: int = 4,
        in_channels: int = 6,
        head_width: int = 128,
        dropout: float = 0.5,
        dsc_layers: Sequence[int] = (),
        star_layers: Sequence[int] = (),
        caa_layers: Sequence[int] = (),
        literal_blocks: bool = False,
        star_expansion: int = 4,
    ) -> None:
        super().__init__()
        specs = [s if isinstance(s, SASpec) else SASpec.from_dict(s) for s in sa]
        if in_channels < 3:
            raise ValueError(f"in_channels must be >= 3 (xyz first), got {in_channels}")
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        if len(fp) != len(specs):
            raise ValueError(f"need one FP layer per SA layer: {len(specs)} SA, {len(fp)} FP")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        n = len(specs)
        dsc = _check_layers("dsc_layers", dsc_layers, n)
        star = _check_layers("star_layers", star_layers, n)
        caa = _check_layers("caa_layers", caa_layers, n)
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.sa = nn.ModuleList()
        feats = in_channels - 3
        level_channels = [in_channels]  # skip channels per level (level 0 gets the whole input)
        for i, spec in enumerate(specs, start=1):
            self.sa.append(
                SetAbstraction(
                    spec,
                    feats,
                    dsc=i in dsc,
                    star=i in star,
                    caa=i in caa,
                    literal=literal_blocks,
                    star_expansion=star_expansion,
                )
            )
            feats = spec.out_channels
            level_channels.append(feats)
        self.fp = nn.ModuleList()
        below = level_channels[-1]
        for j, widths in zip(range(n - 1, -1, -1), fp):
            self.fp.append(FeaturePropagation(level_channels[j] + below, widths))
            below = widths[-1]
        self.fp_skip_channels = tuple(level_channels[j] for j in range(n - 1, -1, -1))
        """Skip channels of each FP layer (in `fp` order): the features of the level it propagates to."""
        self.head = nn.Sequential(LinearBNReLU(below, head_width), nn.Dropout(dropout))
        self.classifier = nn.Linear(head_width, num_classes)

    def forward(self, x: torch.Tensor, centroid_scale: float = 1.0) -> torch.Tensor:
        """x: (B, N, in_channels) normalised points -> logits (B, N, num_classes).

        ``centroid_scale``: every set abstraction takes this many times its spec's centroids (at least 1,
        at most its input points), e.g. N / N_train for a cloud given more points than in training, so that
        the centroids keep the spacing the layers were trained on (the weights do not depend on it)."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(f"expected input (B, N, {self.in_channels}), got {tuple(x.shape)}")
        if not centroid_scale > 0:
            raise ValueError(f"centroid_scale must be > 0, got {centroid_scale}")
        xyz = x[..., :3].contiguous()
        feats = x[..., 3:].contiguous() if self.in_channels > 3 else None
        xyzs, featss = [xyz], [feats]
        for sa in self.sa:
            npoint = sa.spec.npoint
            if npoint is not None and centroid_scale != 1.0:
                npoint = min(max(1, round(npoint * centroid_scale)), xyz.shape[1])
            xyz, feats = sa(xyz, feats, npoint)
            xyzs.append(xyz)
            featss.append(feats)
        h = featss[-1]
        for fp, j in zip(self.fp, range(len(self.sa) - 1, -1, -1)):
            skip = x if j == 0 else featss[j]
            h = fp(xyzs[j], xyzs[j + 1], skip, h)
        return self.classifier(self.head(h))


class _FirstLayer(nn.Module):
    """The first layer of a per-scale MLP in gather-after-matmul form (inference only, folded norms).

    The layer is affine in each grouped row ``[p - c, f]`` (neighbour ``p`` relative to its centroid ``c``,
    then its features ``f``): ``main @ [p - c, f] + bias``, plus, for a folded DSC layer
    (:class:`~perception.models.blocks.FoldedDepthwiseLinear`), ``context @ mean_K([p - c, f])``. So it is
    computed once per input point (N rows) and gathered, instead of on every grouped row (S * K rows):
    ``y = Z[idx] (+ mean_K(Zc[idx])) - (main_xyz (+ context_xyz)) @ c`` with ``Z = [p, f] @ main^T + bias``.
    The same function up to float rounding.
    """

    def __init__(self, layer: nn.Module) -> None:
        super().__init__()
        if isinstance(layer, FoldedDepthwiseLinear):
            main, context, bias, relu = layer.main, layer.context, layer.bias, layer.relu
        else:  # a LinearBNReLU with its norm folded (`_foldable`)
            main, context, bias, relu = layer.linear.weight, None, layer.linear.bias, layer.relu
        width = main.shape[0]
        both = main.data if context is None else torch.cat([main.data, context.data])
        centre = main.data[:, :3] if context is None else main.data[:, :3] + context.data[:, :3]
        self.width = width
        self.has_context = context is not None
        self.relu = relu
        self.weight = nn.Parameter(both.contiguous(), requires_grad=False)  # (C or 2 C, C_in)
        self.bias = nn.Parameter(
            torch.cat([bias.data, bias.data.new_zeros(width if self.has_context else 0)]), requires_grad=False
        )
        self.centre = nn.Parameter(centre.contiguous(), requires_grad=False)  # (C, 3)

    def forward(self, source: torch.Tensor, new_xyz: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """source: (B, N, 3 + C_in) points, features, new_xyz: (B, S, 3), idx: (B, S, K) -> (B, S, K, C)."""
        gathered = index_points(inference_linear(source, self.weight, self.bias), idx)  # (B, S, K, C or 2 C)
        shift = inference_linear(new_xyz, self.centre)  # (B, S, C): the centroid's term
        if self.has_context:
            shift = shift - gathered[..., self.width :].mean(dim=2)
            y = gathered[..., : self.width] - shift.unsqueeze(2)
        else:
            y = gathered.sub_(shift.unsqueeze(2))  # in place on the fresh gather
        return F.relu(y, inplace=True) if self.relu else y


def _foldable(layer: nn.Module) -> bool:
    """Whether `layer` (the first of a per-scale MLP of a folded network) has a :class:`_FirstLayer` form."""
    if isinstance(layer, FoldedDepthwiseLinear):
        return True
    return (
        isinstance(layer, LinearBNReLU)
        and isinstance(layer.bn, nn.Identity)
        and layer.linear.bias is not None
    )


class FoldedSetAbstraction(nn.Module):
    """Inference form of a (non-global) :class:`SetAbstraction` of a folded network: the same grouping, each
    scale's first layer computed per input point and gathered (:class:`_FirstLayer`), then the rest of its
    MLP. The same function up to float rounding; not trainable."""

    def __init__(self, sa: SetAbstraction) -> None:
        super().__init__()
        self.spec = sa.spec
        self.caa = sa.caa
        self.first = nn.ModuleList(_FirstLayer(mlp[0]) for mlp in sa.scales)
        self.rest = nn.ModuleList(nn.Sequential(*list(mlp)[1:]) for mlp in sa.scales)

    def forward(
        self, xyz: torch.Tensor, feats: torch.Tensor | None, npoint: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`SetAbstraction.forward`."""
        if self.caa is not None and feats is not None:
            feats = self.caa(xyz, feats)
        new_xyz = index_points(xyz, farthest_point_sample(xyz, npoint or self.spec.npoint))
        source = xyz if feats is None else torch.cat([xyz, feats], dim=-1)
        idxs = ball_query_scales(self.spec.radii, self.spec.nsamples, xyz, new_xyz)
        outs = [
            rest(first(source, new_xyz, idx)).amax(dim=2)
            for idx, first, rest in zip(idxs, self.first, self.rest)
        ]
        return new_xyz, torch.cat(outs, dim=-1)


class FoldedFeaturePropagation(nn.Module):
    """Inference form of a :class:`FeaturePropagation` of a folded network: the first layer's matrix is
    applied to the S source features before the 3-NN interpolation (a weighted sum, so the two commute) and
    to the skip features directly, without the concatenation. The same function up to float rounding."""

    def __init__(self, fp: FeaturePropagation, skip_channels: int) -> None:
        super().__init__()
        first = fp.mlp[0]
        w, b = first.linear.weight.data, first.linear.bias.data
        self.skip_channels = skip_channels
        self.skip = nn.Parameter(w[:, :skip_channels].contiguous(), requires_grad=False)
        self.source = nn.Parameter(w[:, skip_channels:].contiguous(), requires_grad=False)
        self.bias = nn.Parameter(b.clone(), requires_grad=False)
        self.relu = first.relu
        self.rest = nn.Sequential(*list(fp.mlp)[1:])

    def forward(
        self, xyz1: torch.Tensor, xyz2: torch.Tensor, feats1: torch.Tensor | None, feats2: torch.Tensor
    ) -> torch.Tensor:
        """As :meth:`FeaturePropagation.forward`."""
        h = three_nn_interpolate(xyz1, xyz2, inference_linear(feats2, self.source), tree_distances=True)
        if feats1 is not None:
            h = inference_linear(feats1, self.skip, self.bias).add_(h)
        else:
            h = h + self.bias
        return self.rest(F.relu(h, inplace=True) if self.relu else h)


def fold_layers(model: nn.Module) -> None:
    """Replace (in place) the set abstractions and feature propagations of a folded :class:`PointNet2Seg`
    (`perception.models.blocks.fuse_batchnorm`) by their inference forms where they have one
    (:class:`FoldedSetAbstraction`, :class:`FoldedFeaturePropagation`)."""
    if not isinstance(model, PointNet2Seg):
        return
    for i, sa in enumerate(model.sa):
        if (
            isinstance(sa, SetAbstraction)
            and sa.spec.npoint is not None
            and all(_foldable(mlp[0]) for mlp in sa.scales)
        ):
            model.sa[i] = FoldedSetAbstraction(sa)
    channels = model.fp_skip_channels
    for i, fp in enumerate(model.fp):
        first = fp.mlp[0] if isinstance(fp, FeaturePropagation) else None
        if first is not None and isinstance(first.bn, nn.Identity) and first.linear.bias is not None:
            model.fp[i] = FoldedFeaturePropagation(fp, channels[i])


LAYER_FOLDS.append(fold_layers)
