"""Inputs shared by the network tests (`test_models.py`, `test_inference_forms.py`)."""

from __future__ import annotations

import numpy as np
import torch


def cloud_batch(b: int = 2, n: int = 256, seed: int = 0) -> torch.Tensor:
    """(b, n, 6) float32 random clouds: xyz ~ N(0, 0.4), rgb uniform in 0..1."""
    rng = np.random.default_rng(seed)
    xyz = rng.normal(0, 0.4, (b, n, 3))
    return torch.from_numpy(np.concatenate([xyz, rng.random((b, n, 3))], -1).astype(np.float32))


def trained_looking(name: str, seed: int) -> torch.nn.Module:
    """Model `name` in eval mode with trained-looking (non-identity) norm statistics and depthwise weights:
    two train-mode passes over `cloud_batch(4, 256, seed + i)`, then random affine norms and depthwise steps
    (torch seeded with 0 first)."""
    from perception.models import build_model
    from perception.models.blocks import NeighbourhoodDepthwise

    torch.manual_seed(0)
    model = build_model(name)
    with torch.no_grad():
        for i in range(2):
            model.train()(cloud_batch(4, 256, seed=seed + i))
        for m in model.modules():
            if isinstance(m, NeighbourhoodDepthwise):
                m.self_weight.uniform_(0.5, 1.5)
                m.context_weight.uniform_(-0.5, 0.5)
                m.bias.uniform_(-0.2, 0.2)
            elif isinstance(m, torch.nn.BatchNorm1d):
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.3, 0.3)
    return model.eval()
