"""The shipped policies (`assets/agents/`, `bench/ship_agent.py`) load safely and replay their recorded
evaluation: `safflower eval-agent --model assets/agents/<run>` on the held-out bank seed gives the episode the
README's figures were computed from."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    ("harvest_ppo_demos", "harvest_rl/ppo_demos/eval_heldout_oracle.json"),
    ("harvest_ppo_demos_perception", "harvest_rl/ppo_demos_perception/eval_heldout_oracle.json"),
    ("reach_sac_her", "sac_her/eval100_seed0_oracle.json"),
]


@pytest.mark.parametrize(("run", "recorded"), CASES)
def test_shipped_policy_replays_its_first_recorded_episode(run, recorded, tmp_path, capsys):
    from safflower_cli import eval_agent as evaluate

    reference = json.loads((ROOT / "docs" / "results" / recorded).read_text())
    first = reference["per_episode"][0]
    parser = argparse.ArgumentParser()
    evaluate.add_arguments(parser)
    parser.add_argument("--no-progress", action="store_true")
    out = tmp_path / "eval.json"
    argv = ["--model", str(ROOT / "assets" / "agents" / run), "--episodes", "1", "--target-source", "oracle"]
    argv += ["--bank-seed", str(reference["env_kwargs"]["bank_seed"]), "--json", str(out), "--no-progress"]
    argv += ["--plants", str(reference["env_kwargs"]["plant_bank_size"])]
    assert evaluate.run(parser.parse_args(argv)) == 0
    got = json.loads(out.read_text())["per_episode"][0]
    keys = ("seed", "bank_index", "steps", "success_once", "heads_harvested", "harvestable_heads", "cuts")
    for key in keys:
        assert got[key] == first[key], key
    assert json.loads(capsys.readouterr().out)["episodes"] == 1
    assert (ROOT / "assets" / "agents" / run / "model.zip").stat().st_size < 1_000_000  # no optimiser state
