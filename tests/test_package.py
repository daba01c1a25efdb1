"""Packaging and start-up behaviour: console script, headless GL default, package data."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run_python(code: str, env: dict[str, str]) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=True
    )
    return out.stdout.strip()


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    env.update(extra)
    return env


def test_headless_default_is_egl_without_display():
    code = "import os, safflower_env; print(os.environ.get('MUJOCO_GL'))"
    assert _run_python(code, _clean_env()) == "egl"


def test_user_choice_of_gl_backend_is_respected():
    code = "import os, safflower_env; print(os.environ.get('MUJOCO_GL'))"
    assert _run_python(code, _clean_env(MUJOCO_GL="osmesa")) == "osmesa"
    assert _run_python(code, _clean_env(DISPLAY=":0")) == "None"


def test_import_registers_env():
    code = "import gymnasium as gym, safflower_env; print('SafflowerPick-v0' in gym.registry)"
    assert _run_python(code, _clean_env()) == "True"


def test_cli_lists_all_subcommands():
    from safflower_cli import COMMANDS

    out = subprocess.run(
        [sys.executable, "-m", "safflower_cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for name in COMMANDS:
        assert name in out


def test_cli_unknown_subcommand_fails_cleanly():
    res = subprocess.run(
        [sys.executable, "-m", "safflower_cli", "no-such-cmd"], capture_output=True, text=True
    )
    assert res.returncode == 2
    assert "invalid choice" in res.stderr


def test_every_cli_module_defines_the_subcommand_protocol():
    from safflower_cli import COMMANDS, command_module

    missing = []
    for name in COMMANDS:
        try:
            module = command_module(name)
        except ModuleNotFoundError as exc:
            missing.append(f"{name}: {exc}")
            continue
        assert callable(module.add_arguments) and callable(module.run), name
        assert module.__name__.startswith("safflower_cli."), name  # commands live in the command package
    assert not missing, missing


def test_wheel_carries_assets(tmp_path):
    """A plain (non-editable) install must find the arm MJCF and the shipped weights (package data)."""
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    wheel = next(tmp_path.glob("safflower_pick-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    xml = [n for n in names if n.startswith("assets/") and n.endswith(".xml")]
    assert xml, "no MJCF in the wheel"
    weights = [n for n in names if n.startswith("assets/weights/") and n.endswith(".pt")]
    if not any(p.suffix == ".pt" for p in (ROOT / "assets" / "weights").glob("*.pt")):
        pytest.skip("no shipped weights in this checkout")
    assert weights, "shipped weights missing from the wheel"
