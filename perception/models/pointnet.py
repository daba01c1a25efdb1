"""PointNet segmentation (Qi et al. 2017) without the T-Net alignment networks.

Per-point shared MLP -> global max-pooled feature -> concatenated with the local feature -> per-point MLP
head. The input/feature T-Nets are omitted: inputs are already centred and upright, and rotations are only
about z.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from perception.models.blocks import LinearBNReLU


def _mlp(in_channels: int, widths: Sequence[int]) -> tuple[nn.Sequential, int]:
    layers, c = [], in_channels
    for w in widths:
        layers.append(LinearBNReLU(c, int(w)))
        c = int(w)
    return nn.Sequential(*layers), c


class PointNetSeg(nn.Module):
    """PointNet semantic segmentation network.

    Args:
        num_classes: output classes.
        in_channels: per-point input channels (xyz first).
        local_mlp: widths of the per-point layers whose output is the local feature.
        global_mlp: widths of the layers before the global max pool.
        seg_mlp: widths of the per-point head applied to ``[local, global]``.
        dropout: dropout before the classifier.
    """

    scales_centroids = False
    """No centroids: density matching does not apply (more points change its global max-pool instead)."""

    def __init__(
        self,
        num_classes: int = 4,
        in_channels: int = 6,
        local_mlp: Sequence[int] = (64, 64),
        global_mlp: Sequence[int] = (64, 128, 1024),
        seg_mlp: Sequence[int] = (512, 256, 128),
        dropout: float = 0.3,
    ) -> None:
        super().__init__()
        if in_channels < 3:
            raise ValueError(f"in_channels must be >= 3 (xyz first), got {in_channels}")
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        if not local_mlp or not global_mlp or not seg_mlp:
            raise ValueError("local_mlp, global_mlp and seg_mlp must each hold at least one width")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.local, c_local = _mlp(in_channels, local_mlp)
        self.globl, c_global = _mlp(c_local, global_mlp)
        self.seg, c_seg = _mlp(c_local + c_global, seg_mlp)
        self.dropout = nn.Dropout(dropout)
        self.classifier = nn.Linear(c_seg, num_classes)

    def forward(self, x: torch.Tensor, centroid_scale: float = 1.0) -> torch.Tensor:
        """x: (B, N, in_channels) normalised points -> logits (B, N, num_classes); ``centroid_scale`` is
        accepted for a common signature with PointNet++ and unused (PointNet has no centroids)."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(f"expected input (B, N, {self.in_channels}), got {tuple(x.shape)}")
        local = self.local(x)
        g = self.globl(local).amax(dim=1, keepdim=True).expand(-1, x.shape[1], -1)
        return self.classifier(self.dropout(self.seg(torch.cat([local, g], dim=-1))))
