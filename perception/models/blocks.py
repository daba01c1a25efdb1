"""Building blocks of the PointNet family and PointSafNet: shared MLP layers, DSC, Star Block, CAA.

Tensors are channels-last. Grouped neighbourhoods are ``(B, S, K, C)`` (S centroids, K neighbours each);
per-point features are ``(B, S, C)``.

Star Block (StarNet) and Contextual Anchor Attention (PKINet) are image blocks: their 7x7 and strip kernels
assume neighbouring grid cells are neighbours in space. In a grouped point tensor they are not: the S axis is
in farthest-point order (consecutive samples are *far* apart by construction) and, in the reference code, the
K axis is in index order, so a literal port depends on point order. Each block therefore has two forms:

- order-safe (default, ``literal=False``): every spatial kernel is replaced by an operator over point
  neighbourhoods that does not depend on point order: the depthwise kernel becomes a per-channel mix of each
  point with the mean of its neighbourhood (:class:`NeighbourhoodDepthwise`); CAA's local average pool
  becomes a mean over each point's k nearest neighbours and its strip convolutions become per-channel weights
  over the neighbours ranked by distance (:class:`RankedDepthwise`).
- literal (``literal=True``): the image layers applied to the ``(B, C, K, S)`` / ``(B, C, S, 1)`` tensor as
  in the original code, kept for comparison. With this package's grouping (FPS from a geometric start,
  distance-sorted neighbours) its output does not change when the input points are permuted, but its kernels
  still mix centroids that are adjacent only in sampling order, i.e. spatially unrelated ones.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from perception.models.grouping import index_points, knn

_ONEDNN_LINEAR = (
    getattr(torch.ops.mkldnn, "_linear_pointwise", None) if torch.backends.mkldnn.is_available() else None
)
"""torch's oneDNN linear kernel (the one its inductor CPU backend calls), or None in a build without it."""


def inference_linear(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None, relu: bool = False
) -> torch.Tensor:
    """``F.linear(x, weight, bias)`` (then ReLU) for the folded inference forms.

    On CPU float32 tensors that need no gradient it runs torch's oneDNN kernel
    (``torch.ops.mkldnn._linear_pointwise``, ReLU fused; torch is pinned, and a build without it falls
    back): on this project's AMD machines at one thread about twice as fast as the default (MKL) product
    for one matrix in isolation, ~8 % on PointSafNet's whole folded forward (``bench/perception_speed.py``,
    ``inference_model_mkl``); the same product up to float rounding (~1e-6 relative). Anywhere else (GPU,
    other dtypes, autograd) it is ``F.linear``.
    """
    if (
        _ONEDNN_LINEAR is not None
        and x.device.type == "cpu"
        and x.dtype == torch.float32
        and weight.dtype == torch.float32
        and not (torch.is_grad_enabled() and (x.requires_grad or weight.requires_grad))
    ):
        return _ONEDNN_LINEAR(x, weight, bias, "relu" if relu else "none", [], "")
    y = F.linear(x, weight, bias)
    return F.relu(y, inplace=True) if relu else y


class BatchNormLast(nn.BatchNorm1d):
    """BatchNorm over the last (channel) axis of a tensor of any rank."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        return super().forward(x.reshape(-1, shape[-1])).reshape(shape)


class LinearBNReLU(nn.Module):
    """Shared per-point MLP layer (the 1x1 convolution of PointNet): Linear -> BN -> ReLU on the last axis."""

    def __init__(self, in_channels: int, out_channels: int, relu: bool = True) -> None:
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.bn = BatchNormLast(out_channels)
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.bn(self.linear(x))
        # in place on the fresh BN output (BN's backward needs its input, not its output)
        return F.relu(x, inplace=True) if self.relu else x


def _to_image(x: torch.Tensor) -> torch.Tensor:
    """(B, S, K, C) -> (B, C, K, S), the layout the reference PointNet++ code convolves."""
    return x.permute(0, 3, 2, 1)


def _from_image(x: torch.Tensor) -> torch.Tensor:
    return x.permute(0, 3, 2, 1)


class NeighbourhoodDepthwise(nn.Module):
    """Order-safe depthwise "spatial" kernel: ``y_c = a_c * x_c + b_c * mean_K(x_c) + bias_c``.

    The point analogue of a depthwise k x k convolution: each channel mixes a point with its neighbourhood
    (the K axis of a grouped tensor), independently of neighbour order. Initialised to identity.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.self_weight = nn.Parameter(torch.ones(channels))
        self.context_weight = nn.Parameter(torch.zeros(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C) -> (B, S, K, C)."""
        # the same sums in the same order as x * a + mean * b + bias, in place on the fresh product
        out = x * self.self_weight
        return out.add_(x.mean(dim=2, keepdim=True) * self.context_weight).add_(self.bias)


class LiteralDepthwise(nn.Module):
    """Image-style depthwise k x k convolution over the (K, S) axes of a grouped tensor (tensor order)."""

    def __init__(self, channels: int, kernel_size: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, channels, kernel_size, padding=kernel_size // 2, groups=channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C) -> (B, S, K, C)."""
        return _from_image(self.conv(_to_image(x)))


def make_depthwise(channels: int, literal: bool, kernel_size: int) -> nn.Module:
    """Depthwise spatial operator: :class:`LiteralDepthwise` or :class:`NeighbourhoodDepthwise`."""
    return LiteralDepthwise(channels, kernel_size) if literal else NeighbourhoodDepthwise(channels)


class DepthwiseSeparable(nn.Module):
    """Depth-wise separable replacement of a shared-MLP layer: depthwise -> pointwise Linear -> BN -> ReLU.

    The order-safe depthwise step mixes each neighbour with its neighbourhood mean (3 parameters per channel);
    the literal one is a 3x3 depthwise convolution over the grouped tensor. On PointNet++'s 1x1 MLP a DSC
    layer has slightly *more* parameters than the plain layer it replaces (depthwise weights + the same
    pointwise matrix).
    """

    def __init__(self, in_channels: int, out_channels: int, literal: bool = False) -> None:
        super().__init__()
        self.depthwise = make_depthwise(in_channels, literal, kernel_size=3)
        self.pointwise = LinearBNReLU(in_channels, out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C_in) -> (B, S, K, C_out)."""
        return self.pointwise(self.depthwise(x))


class StarBlock(nn.Module):
    """StarNet's Star Block on a grouped tensor, residual.

    Order: depthwise + BN -> two parallel Linear expansions to ``expansion * C`` -> star operation
    ``ReLU6(f1) * f2`` -> Linear back to C + BN -> depthwise -> residual add.
    """

    def __init__(self, channels: int, expansion: int = 4, literal: bool = False) -> None:
        super().__init__()
        if expansion < 1:
            raise ValueError(f"StarBlock expansion must be >= 1, got {expansion}")
        self.dw1 = make_depthwise(channels, literal, kernel_size=7)
        self.bn1 = BatchNormLast(channels)
        self.expand = nn.Linear(channels, 2 * expansion * channels)
        self.project = nn.Linear(expansion * channels, channels, bias=False)
        self.bn2 = BatchNormLast(channels)
        self.dw2 = make_depthwise(channels, literal, kernel_size=7)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C) -> (B, S, K, C)."""
        h = self.bn1(self.dw1(x))
        f1, f2 = self.expand(h).chunk(2, dim=-1)
        h = self.bn2(self.project(F.relu6(f1) * f2))
        return self.dw2(h).add_(x)  # x + dw2(h), in place on the fresh dw2 output


class RankedDepthwise(nn.Module):
    """Order-safe strip convolution: per-channel weights over a point's ``k`` distance-ranked neighbours.

    ``y[s, c] = sum_j w[c, j] * x[nbr_j(s), c] + bias_c``, with ``nbr_0(s) = s``. Initialised to identity.
    """

    def __init__(self, channels: int, k: int) -> None:
        super().__init__()
        weight = torch.zeros(channels, k)
        weight[:, 0] = 1.0
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """x: (B, S, C), idx: (B, S, k') distance-sorted neighbour indices (k' <= k) -> (B, S, C)."""
        k = idx.shape[-1]
        gathered = index_points(x, idx)  # (B, S, k', C)
        return (gathered * self.weight[:, :k].t()).sum(dim=2) + self.bias


class ContextualAnchorAttention(nn.Module):
    """PKINet's Contextual Anchor Attention as a gate on per-point features: ``y = x + x * A``.

    ``A = sigmoid(Linear(strip(strip(Linear(local_mean(x))))))`` with values in (0, 1). Order-safe form: the
    local average pool is a mean over each point's ``pool_k`` nearest neighbours and each strip convolution a
    :class:`RankedDepthwise` over ``strip_k`` ranked neighbours. Literal form: 7x7 average pool, 1x11 and 11x1
    depthwise convolutions over the ``(B, C, S, 1)`` image of the features in sampling order. The 1x1 layers
    carry no norm or activation, as in PKINet.
    """

    def __init__(self, channels: int, literal: bool = False, pool_k: int = 8, strip_k: int = 11) -> None:
        super().__init__()
        self.literal = literal
        self.pool_k = pool_k
        self.strip_k = strip_k
        self.conv1 = nn.Linear(channels, channels)
        self.conv2 = nn.Linear(channels, channels)
        if literal:
            self.pool = nn.AvgPool2d(7, stride=1, padding=3, count_include_pad=False)
            self.h_strip = nn.Conv2d(
                channels, channels, (1, strip_k), padding=(0, strip_k // 2), groups=channels
            )
            self.v_strip = nn.Conv2d(
                channels, channels, (strip_k, 1), padding=(strip_k // 2, 0), groups=channels
            )
        else:
            self.h_strip = RankedDepthwise(channels, strip_k)
            self.v_strip = RankedDepthwise(channels, strip_k)

    def forward(self, xyz: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """xyz: (B, S, 3) point coordinates, x: (B, S, C) features -> (B, S, C)."""
        if self.literal:
            img = x.transpose(1, 2).unsqueeze(-1)  # (B, C, S, 1)
            h = self.conv1(self.pool(img).squeeze(-1).transpose(1, 2))
            h = h.transpose(1, 2).unsqueeze(-1)
            h = self.v_strip(self.h_strip(h)).squeeze(-1).transpose(1, 2)
        else:
            _, idx = knn(max(self.pool_k, self.strip_k), xyz)
            local = index_points(x, idx[..., : self.pool_k]).mean(dim=2)
            strip_idx = idx[..., : self.strip_k]
            h = self.v_strip(self.h_strip(self.conv1(local), strip_idx), strip_idx)
        attention = torch.sigmoid(self.conv2(h))
        return x + x * attention


def _bn_scale_shift(bn: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as ``y = x * scale + shift`` (per channel)."""
    scale = bn.running_var.add(bn.eps).rsqrt()
    if bn.affine:
        scale = scale * bn.weight
    shift = -bn.running_mean * scale
    if bn.affine:
        shift = shift + bn.bias
    return scale, shift


def _fold_into_linear(linear: nn.Linear, bn: nn.BatchNorm1d) -> nn.Linear:
    """A Linear (with bias) computing ``bn(linear(x))`` of the eval-mode BatchNorm."""
    scale, shift = _bn_scale_shift(bn)
    fused = nn.Linear(linear.in_features, linear.out_features, bias=True)
    fused.weight.data = linear.weight.data * scale[:, None]
    bias = linear.bias.data * scale if linear.bias is not None else torch.zeros_like(shift)
    fused.bias.data = bias + shift
    return fused.to(linear.weight.device)


class FoldedDepthwiseLinear(nn.Module):
    """Inference form of an order-safe :class:`DepthwiseSeparable` with its norm folded.

    ``W (a * x + b * mean_K(x) + c) + beta`` is
    ``x @ (W diag a)^T + (mean_K(x) @ (W diag b)^T + W c + beta)``:
    the depthwise step moves into the pointwise matrix and the neighbourhood term is computed once per
    centroid (S rows) instead of per neighbour (S * K rows), without the depthwise step's (B, S, K, C_in)
    temporaries.
    """

    def __init__(self, dw: NeighbourhoodDepthwise, linear: nn.Linear, relu: bool) -> None:
        super().__init__()
        w = linear.weight.data
        beta = linear.bias.data if linear.bias is not None else w.new_zeros(w.shape[0])
        self.main = nn.Parameter(w * dw.self_weight.data[None, :], requires_grad=False)
        self.context = nn.Parameter(w * dw.context_weight.data[None, :], requires_grad=False)
        self.bias = nn.Parameter(w @ dw.bias.data + beta, requires_grad=False)
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C_in) -> (B, S, K, C_out)."""
        y = inference_linear(x, self.main)
        y += inference_linear(x.mean(dim=2, keepdim=True), self.context, self.bias)
        return F.relu(y, inplace=True) if self.relu else y


class FoldedStarBlock(nn.Module):
    """Inference form of an order-safe :class:`StarBlock` with its norms folded (the same function).

    Both depthwise steps move into the matrices beside them, as in :class:`FoldedDepthwiseLinear`: ``dw1``
    into the two halves of ``expand``, ``dw2`` into ``project`` (its neighbourhood mean taken of the star
    product, ``mean_K(P g + p) = P mean_K(g) + p``); ReLU6 and the star product run in place.
    """

    def __init__(self, block: StarBlock) -> None:
        super().__init__()
        dw1, dw2, e, p = block.dw1, block.dw2, block.expand, block.project
        half = e.out_features // 2
        a1, b1, c1 = dw1.self_weight.data, dw1.context_weight.data, dw1.bias.data
        ew, eb = e.weight.data, e.bias.data
        pw = p.weight.data
        pb = p.bias.data if p.bias is not None else pw.new_zeros(pw.shape[0])
        a2, b2, c2 = dw2.self_weight.data, dw2.context_weight.data, dw2.bias.data

        def param(t: torch.Tensor) -> nn.Parameter:
            return nn.Parameter(t.contiguous(), requires_grad=False)

        self.main1, self.main2 = param(ew[:half] * a1), param(ew[half:] * a1)
        self.context1, self.context2 = param(ew[:half] * b1), param(ew[half:] * b1)
        bias = ew @ c1 + eb
        self.bias1, self.bias2 = param(bias[:half]), param(bias[half:])
        self.project_main = param(pw * a2[:, None])
        self.project_context = param(pw * b2[:, None])
        self.project_bias = param((a2 + b2) * pb + c2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, S, K, C) -> (B, S, K, C)."""
        m = x.mean(dim=2, keepdim=True)
        f1 = inference_linear(x, self.main1)
        f1 += inference_linear(m, self.context1, self.bias1)
        f2 = inference_linear(x, self.main2)
        f2 += inference_linear(m, self.context2, self.bias2)
        g = f1.clamp_(0.0, 6.0).mul_(f2)  # ReLU6(f1) * f2
        out = inference_linear(g, self.project_main)
        out += inference_linear(g.mean(dim=2, keepdim=True), self.project_context, self.project_bias)
        return out.add_(x)


class FoldedLinear(nn.Module):
    """Inference form of an ``nn.Linear`` (and of a :class:`LinearBNReLU` with its norm folded): the same
    weights, run by :func:`inference_linear` (ReLU fused when ``relu``)."""

    def __init__(self, linear: nn.Linear, relu: bool = False) -> None:
        super().__init__()
        self.weight = nn.Parameter(linear.weight.data.contiguous(), requires_grad=False)
        bias = linear.bias
        self.bias = None if bias is None else nn.Parameter(bias.data.contiguous(), requires_grad=False)
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (..., C_in) -> (..., C_out)."""
        return inference_linear(x, self.weight, self.bias, self.relu)


class FoldedRankedDepthwise(nn.Module):
    """Inference form of a :class:`RankedDepthwise`: its weights stored rank-major and contiguous, so the
    broadcast product runs on a dense operand (the same products and sums: the same output)."""

    def __init__(self, block: RankedDepthwise) -> None:
        super().__init__()
        self.weight_t = nn.Parameter(block.weight.data.t().contiguous(), requires_grad=False)  # (k, C)
        self.bias = nn.Parameter(block.bias.data.clone(), requires_grad=False)

    def forward(self, x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """As :meth:`RankedDepthwise.forward`."""
        k = idx.shape[-1]
        return (index_points(x, idx) * self.weight_t[:k]).sum(dim=2) + self.bias


def _fold_linears(model: nn.Module) -> None:
    """Replace (in place) each folded :class:`LinearBNReLU` and each remaining ``nn.Linear`` of `model` by
    a :class:`FoldedLinear`, each :class:`RankedDepthwise` by a :class:`FoldedRankedDepthwise`."""
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, LinearBNReLU) and isinstance(child.bn, nn.Identity):
                setattr(parent, name, FoldedLinear(child.linear, child.relu))
            elif isinstance(child, nn.Linear):
                setattr(parent, name, FoldedLinear(child))
            elif isinstance(child, RankedDepthwise):
                setattr(parent, name, FoldedRankedDepthwise(child))


LAYER_FOLDS: list[Callable[[nn.Module], None]] = []
"""The inference forms of the model modules that build on this one, applied in place by `fuse_batchnorm`
after the norms and depthwise steps are folded (each adds its own at import: `perception.models.pointnet2`
its set abstractions' and feature propagations', `fold_layers`), so that this module imports none of them."""


@torch.no_grad()
def fuse_batchnorm(model: nn.Module) -> nn.Module:
    """An inference copy of `model` with every BatchNorm folded into the layer before it (eval mode).

    Folded: the Linear of each :class:`LinearBNReLU` (DSC pointwise layers included), and both norms of an
    order-safe :class:`StarBlock` (``bn1`` into its neighbourhood depthwise step, ``bn2`` into ``project``);
    a literal Star Block's ``bn1`` (after a convolution) stays. Then each order-safe DSC layer and Star
    Block becomes its folded form (:class:`FoldedDepthwiseLinear`, :class:`FoldedStarBlock`: the depthwise
    steps folded into the matrices); a PointNet++ network's set abstractions and feature propagations
    take their inference forms (`perception.models.pointnet2.fold_layers`: first layers computed per point
    before the gathers and the interpolation); every remaining linear layer becomes a :class:`FoldedLinear`
    (:func:`inference_linear`, ReLU fused). The copy gives the original's eval-mode output up to float
    rounding (~3e-5 on the shipped PointSafNet's logits, the same labels: `bench/network_same.py`) and is
    faster on one CPU thread; it cannot be trained (its norms are gone). `model` itself is not changed.
    """
    fused = copy.deepcopy(model).eval()
    _fold_norms(fused)
    _fold_depthwise(fused)
    for fold in LAYER_FOLDS:
        fold(fused)
    _fold_linears(fused)
    return fused


def _fold_depthwise(model: nn.Module) -> None:
    """Replace (in place) each order-safe DSC layer and Star Block with folded norms by its folded form."""
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if (
                isinstance(child, DepthwiseSeparable)
                and isinstance(child.depthwise, NeighbourhoodDepthwise)
                and isinstance(child.pointwise.bn, nn.Identity)
            ):
                folded = FoldedDepthwiseLinear(child.depthwise, child.pointwise.linear, child.pointwise.relu)
                setattr(parent, name, folded)
            elif (
                isinstance(child, StarBlock)
                and isinstance(child.dw1, NeighbourhoodDepthwise)
                and isinstance(child.dw2, NeighbourhoodDepthwise)
                and isinstance(child.bn1, nn.Identity)
                and isinstance(child.bn2, nn.Identity)
            ):
                setattr(parent, name, FoldedStarBlock(child))


def _fold_norms(fused: nn.Module) -> None:
    """Fold every BatchNorm of `fused` (in place) into the layer before it (see `fuse_batchnorm`)."""
    for mod in fused.modules():
        if isinstance(mod, LinearBNReLU) and isinstance(mod.bn, nn.BatchNorm1d):
            mod.linear, mod.bn = _fold_into_linear(mod.linear, mod.bn), nn.Identity()
        elif isinstance(mod, StarBlock):
            if isinstance(mod.bn2, nn.BatchNorm1d):
                mod.project, mod.bn2 = _fold_into_linear(mod.project, mod.bn2), nn.Identity()
            if isinstance(mod.dw1, NeighbourhoodDepthwise) and isinstance(mod.bn1, nn.BatchNorm1d):
                scale, shift = _bn_scale_shift(mod.bn1)
                mod.dw1.self_weight.data = mod.dw1.self_weight.data * scale
                mod.dw1.context_weight.data = mod.dw1.context_weight.data * scale
                mod.dw1.bias.data = mod.dw1.bias.data * scale + shift
                mod.bn1 = nn.Identity()
