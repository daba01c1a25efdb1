"""Test session set-up: choose MuJoCo's headless GL backend before any test module imports mujoco."""

from __future__ import annotations

import os

import pytest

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
