"""RLlib backend of `safflower train-agent` (slow: starts a local Ray): PPO for a few iterations on
SafflowerPick-v0, then `safflower eval-agent` writes the same evaluation JSON as for an SB3 run."""

from __future__ import annotations

import json

import pytest

from agents.evaluate import summarize
from safflower_cli import main

pytestmark = pytest.mark.slow


def test_rllib_ppo_trains_and_evaluates_like_an_sb3_run(tmp_path, capsys):
    pytest.importorskip("tree", reason="the rllib extra (make test-slow installs it)")
    run = tmp_path / "ppo"
    env_kwargs = json.dumps({"plant_bank_size": 2})
    args = ["--algo", "ppo", "--obs-mode", "state", "--steps", "600", "--batch-size", "64"]
    args += ["--env-runners", "1", "--env-kwargs", env_kwargs, "--out", str(run), "--no-progress"]
    assert main(["train-agent", "--backend", "rllib", *args]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["backend"] == "rllib" and summary["timesteps"] >= 600 and summary["iterations"] >= 2
    assert (run / "rllib_policy.pt").is_file() and (run / "rllib_checkpoint").is_dir()
    out = tmp_path / "eval.json"
    assert (
        main(["eval-agent", "--model", str(run), "--episodes", "2", "--json", str(out), "--no-progress"]) == 0
    )
    result = json.loads(out.read_text())
    from agents.evaluate import EpisodeResult

    sb3_keys = set(summarize([EpisodeResult(seed=0, target_source="oracle")]))
    assert sb3_keys <= set(result) and result["episodes"] == 2
    assert all(len(e) for e in result["per_episode"]) and result["env_kwargs"]["obs_mode"] == "state"
    with pytest.raises(SystemExit):
        main(["train-agent", "--backend", "nope", "--out", str(tmp_path / "x")])
    capsys.readouterr()
    assert main(["train-agent", "--backend", "rllib", "--algo", "td3", "--obs-mode", "state",
                 "--out", str(tmp_path / "td3")]) == 2  # fmt: skip
    assert "ppo, sac" in capsys.readouterr().err
