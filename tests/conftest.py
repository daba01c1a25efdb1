"""Test session set-up: choose MuJoCo's headless GL backend before any test module imports mujoco."""

from __future__ import annotations

import os

from safflower_env._headless import configure_headless_gl

configure_headless_gl()
os.environ.setdefault("OMP_NUM_THREADS", "2")
