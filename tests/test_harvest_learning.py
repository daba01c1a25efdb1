"""The learnable harvest: its reward (potential-based shaping, harvesting pays), the cutter observation, and
the demonstration-started SAC recipe of `safflower train-agent --task harvest` (run folder, counted steps,
metrics on held-out plants)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import safflower_env  # noqa: F401  (registers the envs)
from agents.evaluate import EpisodeResult, harvest_metrics
from agents.scripted import ScriptedHarvester, quat_to_mat
from safflower_env.tasks.harvest import CUT_TERMS, HARVEST_STATE_TERMS, HarvestConfig
from safflower_env.tasks.reach import TERM_ORDER

N_STATE = 28


def _env(**kw):
    return gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=2, **kw)


def _scripted_episode(env, seed, max_steps=None):
    """(reset info, [(obs, reward, info), ...]) of the scripted harvester."""
    harvester = ScriptedHarvester.from_env(env.unwrapped)
    obs, info0 = env.reset(seed=seed)
    harvester.reset(obs, info0)
    rows, info, done = [], info0, False
    while not done and (max_steps is None or len(rows) < max_steps):
        obs, reward, term, trunc, info = env.step(harvester(obs, info))
        rows.append((obs, reward, info, term))
        done = term or trunc
    return info0, rows


def test_shaping_telescopes_to_the_potential_difference():
    """With gamma 1 the shaped distance terms of an episode sum to phi(last) - phi(first), phi = -w d
    (0 once the harvest is done): the shaping adds no return of its own (it keeps the optimal policy)."""
    w = 3.0
    env = _env(shaping_weight=w, shaping_gamma=1.0)
    try:
        info0, rows = _scripted_episode(env, seed=3, max_steps=150)
        total = sum(info["reward_terms"]["distance"] for _, _, info, _ in rows)
        _, _, last, term = rows[-1]
        phi_last = 0.0 if term else -w * last["distance"]
        assert total == pytest.approx(phi_last - (-w * info0["distance"]), abs=1e-9)
        assert any(info["cut"] is not None for _, _, info, _ in rows)  # it crossed at least one re-target
    finally:
        env.close()


def test_reward_is_the_sum_of_its_terms_and_compute_reward_reproduces_it():
    env = _env(obs_mode="goal")
    try:
        _, rows = _scripted_episode(env, seed=4, max_steps=120)
        u = env.unwrapped
        for obs, reward, info, _ in rows:
            terms = info["reward_terms"]
            assert reward == sum(terms[k] for k in (*TERM_ORDER, *CUT_TERMS))
            assert u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
    finally:
        env.close()


def test_without_shaping_the_distance_term_is_the_reach_penalty():
    env = _env(shaping_weight=0.0)
    try:
        _, rows = _scripted_episode(env, seed=5, max_steps=30)
        weight = env.unwrapped.config.distance_weight
        for _, _, info, _ in rows:
            assert info["reward_terms"]["distance"] == -weight * info["distance"]
    finally:
        env.close()


def test_harvesting_pays_more_than_standing_still():
    """The default reward ranks the scripted harvester (which cuts heads, brushing tufts on the way) above
    a policy that never moves: under the earlier weights (+1 a head, a per-step distance penalty) standing
    still won, and no agent learned to cut."""
    env = _env()
    try:
        _, rows = _scripted_episode(env, seed=6)
        harvested = rows[-1][2]["heads_harvested"]
        scripted = sum(r for _, r, _, _ in rows)
        env.reset(seed=6)
        idle, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(np.array([0.0, 0.0, 0.0, -1.0], np.float32))
            idle += r
            done = term or trunc
        assert harvested >= 2
        assert scripted > idle + HarvestConfig().harvest_bonus
    finally:
        env.close()


def test_cutter_observation_is_the_target_in_the_tool_frame_and_the_cutter_state():
    env = _env()
    try:
        assert env.observation_space.shape == (N_STATE + sum(t.size for t in HARVEST_STATE_TERMS),)
        step_m = env.unwrapped.config.max_ee_step_m
        _, rows = _scripted_episode(env, seed=7, max_steps=200)
        saw_await = saw_closed = False
        prev_target = None
        for obs, _, info, _ in rows:
            assert env.observation_space.contains(obs)
            tcp, quat, target, axis = obs[12:15], obs[15:19], obs[19:22], obs[22:25]
            rot = quat_to_mat(quat)
            rel = np.clip(rot.T @ (target - tcp) / step_m, -10, 10)
            np.testing.assert_allclose(obs[28:31], rel, atol=1e-6)
            np.testing.assert_allclose(obs[31:34], rot.T @ axis, atol=1e-6)
            if info["cut"] is not None and info["distance"] <= 0.015:
                assert obs[34] == 1.0  # a cut at the target: awaiting the next target
            if prev_target is not None and np.linalg.norm(target - prev_target) > 1e-3:
                assert obs[34] == 0.0  # a new target: no longer awaiting
            saw_await |= obs[34] == 1.0
            saw_closed |= obs[35] == 1.0
            if info["cut"] is not None:
                assert obs[35] == 1.0  # the command that cut is up
            prev_target = target.copy()
        assert saw_await and saw_closed
    finally:
        env.close()


@pytest.mark.parametrize(("trigger", "cuts"), [("level", 5), ("rising", 1)])
def test_cut_trigger_level_cuts_every_raised_step_rising_only_the_first(trigger, cuts):
    env = _env(cut_trigger=trigger)
    try:
        env.reset(seed=8)
        for _ in range(5):
            _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 1.0], np.float32))
        assert info["cuts"] == cuts
        with pytest.raises(ValueError, match="cut_trigger"):
            HarvestConfig(cut_trigger="toggle")
    finally:
        env.close()


def test_harvest_metrics_count_heads_false_cuts_and_plants():
    rows = [
        EpisodeResult(seed=0, bank_index=0, heads_harvested=3, harvestable_heads=4, cuts=4, false_cuts=0),
        EpisodeResult(seed=1, bank_index=1, heads_harvested=2, harvestable_heads=2, cuts=3, false_cuts=1),
        EpisodeResult(seed=2, bank_index=1, heads_harvested=0, harvestable_heads=3, cuts=0, false_cuts=0),
    ]
    m = harvest_metrics(rows)
    assert m["harvest_rate"] == pytest.approx(5 / 9)
    assert m["false_cut_episode_rate"] == pytest.approx(1 / 3)
    assert m["plant_success_rate"] == pytest.approx(1 / 3)
    assert m["plants"] == 2 and m["cuts_per_episode"] == pytest.approx(7 / 3)
    assert harvest_metrics([EpisodeResult(seed=0)]) == {}


def test_demonstration_config_is_validated():
    from agents.train import TrainConfig

    with pytest.raises(ValueError, match="demo_episodes"):
        TrainConfig(task="harvest", obs_mode="goal", demo_episodes=2)  # HER / goal observations
    with pytest.raises(ValueError, match="demo_episodes"):
        TrainConfig(task="harvest", obs_mode="state", algo="td3", demo_episodes=2)
    with pytest.raises(ValueError, match="task"):
        TrainConfig(task="prune")
    with pytest.raises(ValueError, match="ent_coef"):
        TrainConfig(ent_coef="auto_-1")
    cfg = TrainConfig(task="harvest", obs_mode="state", demo_episodes=2)
    assert cfg.env_id == "SafflowerHarvest-v0" and cfg.full_env_kwargs()["plant_bank_size"] >= 64


def test_train_agent_harvest_with_demonstrations_then_eval_on_held_out_plants(tmp_path):
    """The harvest recipe end to end on a tiny budget: the demonstrations fill the buffer and count towards
    the steps, the cloned actor is saved with the run, eval-agent scores plants of another bank seed."""
    from agents.train import load_model
    from safflower_cli import eval_agent as evaluate
    from safflower_cli import train_agent as train

    run_dir = tmp_path / "run"
    argv = ["--task", "harvest", "--obs-mode", "state", "--demo-episodes", "1", "--bc-iterations", "50"]
    argv += ["--critic-warmup", "20", "--steps", "400", "--batch-size", "32", "--eval-freq", "0"]
    argv += ["--checkpoint-freq", "0", "--out", str(run_dir), "--no-progress"]
    argv += ["--env-kwargs", json.dumps({"plant_bank_size": 2})]
    parser = _parser(train)
    assert train.run(parser.parse_args(argv)) == 0
    summary = json.loads((run_dir / "summary.json").read_text())
    demos = json.loads((run_dir / "demonstrations.json").read_text())
    assert summary["steps"] == 400 and 0 < demos["demo_steps"] < 400
    assert summary["demo_steps"] == demos["demo_steps"] and demos["demo_scores"]["harvest_rate"] > 0
    config = json.loads((run_dir / "config.json").read_text())
    assert config["env_id"] == "SafflowerHarvest-v0" and config["task"] == "harvest"
    model, _ = load_model(run_dir)
    assert model.num_timesteps == 400

    out = tmp_path / "eval.json"
    args = _parser(evaluate).parse_args(["--model", str(run_dir), "--episodes", "2", "--json", str(out)])
    args.no_progress = True
    assert evaluate.run(args) == 0
    metrics = json.loads(out.read_text())
    assert metrics["env_kwargs"]["bank_seed"] == evaluate.TEST_BANK_SEED  # plants never trained on
    assert metrics["plants"] == 2  # each episode on its own plant
    assert 0.0 <= metrics["harvest_rate"] <= 1.0 and "false_cut_episode_rate" in metrics


def _parser(module):
    import argparse

    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    parser.add_argument("--no-progress", action="store_true")
    return parser
