"""Test session set-up: choose MuJoCo's headless GL backend before any test module imports mujoco."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from perception.data import write_synthetic_dataset
from perception.models import build_model, save_checkpoint
from safflower_env._headless import configure_headless_gl

configure_headless_gl()
os.environ.setdefault("OMP_NUM_THREADS", "2")


@pytest.fixture
def one_torch_thread():
    """The CI machine has 2 shared cores: one torch thread avoids oversubscription (restored after)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    """A small synthetic labelled dataset (3 / 2 / 2 clouds of 600 points) for the command tests."""
    return write_synthetic_dataset(
        tmp_path_factory.mktemp("d"), {"train": 3, "val": 2, "test": 2}, num_points=600
    )


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> Path:
    """An untrained PointNet checkpoint (64 points) for the command tests."""
    path = tmp_path_factory.mktemp("w") / "pointnet.pt"
    save_checkpoint(path, build_model("pointnet"), {"num_points": 64})
    return path
