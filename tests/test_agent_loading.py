"""Safe agent loading: `eval-agent --model X.zip` never unpickles the zip's cloudpickled `data` entries."""

from __future__ import annotations

import base64
import json
import pathlib
import pickle
import zipfile
from pathlib import Path

import pytest
import torch


class _Touch:
    """Unpickling this calls `Path.touch(marker)`: the stand-in for arbitrary code in a crafted model."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.marker),)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    from agents.train import TrainConfig, _build_model, make_single_env

    out = tmp_path_factory.mktemp("agent")
    cfg = TrainConfig(steps=200, learning_starts=120, env_kwargs={"plant_bank_size": 1})
    env = make_single_env(cfg.full_env_kwargs())
    model = _build_model(cfg, env)
    model.save(out / "model.zip")
    env.close()
    (out / "config.json").write_text(json.dumps(cfg.to_json()))
    return out


def _crafted(src: Path, dst: Path, marker: Path) -> None:
    """A copy of `src` whose `data` JSON carries a cloudpickled entry that would create `marker`."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            blob = zin.read(item)
            if item == "data":
                data = json.loads(blob)
                payload = base64.b64encode(pickle.dumps(_Touch(marker))).decode()
                data["observation_space"] = {":type:": "<class 'x'>", ":serialized:": payload}
                blob = json.dumps(data).encode()
            zout.writestr(item, blob)


def test_crafted_model_runs_no_code(run_dir: Path, tmp_path: Path):
    from agents.train import load_model

    marker = tmp_path / "pwned"
    bad = run_dir / "crafted.zip"
    _crafted(run_dir / "model.zip", bad, marker)
    model, cfg = load_model(bad)
    assert not marker.exists()
    assert cfg["algo"] == "sac"
    with zipfile.ZipFile(run_dir / "model.zip") as zf:
        saved = torch.load(zf.open("policy.pth"), weights_only=True)
    for k, v in model.policy.state_dict().items():
        assert torch.equal(v, saved[k]), k


def test_model_without_config_or_with_foreign_weights_is_refused(run_dir: Path, tmp_path: Path):
    from agents.train import load_model

    marker = tmp_path / "pwned"
    lone = tmp_path / "lone" / "x" / "model.zip"
    lone.parent.mkdir(parents=True)
    _crafted(run_dir / "model.zip", lone, marker)
    with pytest.raises(ValueError, match="config.json"):
        load_model(lone)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "config.json").write_text((run_dir / "config.json").read_text())
    (tmp_path / "junk" / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable SB3 model zip"):
        load_model(tmp_path / "junk")
    assert not marker.exists()
