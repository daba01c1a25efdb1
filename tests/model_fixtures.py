"""Inputs shared by the network tests (`test_models.py`, `test_inference_forms.py`)."""

from __future__ import annotations

import numpy as np
import torch


def cloud_batch(b: int = 2, n: int = 256, seed: int = 0) -> torch.Tensor:
    """(b, n, 6) float32 random clouds: xyz ~ N(0, 0.4), rgb uniform in 0..1."""
    rng = np.random.default_rng(seed)
    xyz = rng.normal(0, 0.4, (b, n, 3))
    return torch.from_numpy(np.concatenate([xyz, rng.random((b, n, 3))], -1).astype(np.float32))
