"""safflower_env.wrappers: the success-radius curriculum alone, inside SB3 SAC + HER, the plain example."""

from __future__ import annotations

import importlib.util
import json
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from safflower_env.wrappers import (
    DEFAULT_ANNEAL_STEPS,
    DEFAULT_START_RADIUS_M,
    SuccessRadiusCurriculum,
    curriculum_radius,
)

GOAL = {"obs_mode": "goal", "target_source": "oracle", "reward_type": "sparse", "plant_bank_size": 2}
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sac_her_curriculum.py"


def test_curriculum_radius_is_geometric_and_ends_at_the_final_radius():
    radii = [curriculum_radius(t, 0.05, 0.005, 1000) for t in (0, 250, 500, 750, 1000, 5000)]
    assert math.isclose(radii[0], 0.05) and math.isclose(radii[2], math.sqrt(0.05 * 0.005))
    assert math.isclose(radii[4], 0.005) and math.isclose(radii[5], 0.005)
    ratios = [a / b for a, b in zip(radii[:4], radii[1:5])]
    assert all(math.isclose(r, ratios[0]) for r in ratios), "the same factor per step"


def test_curriculum_wrapper_defaults_reward_and_env_success():
    env = SuccessRadiusCurriculum(gym.make("SafflowerPick-v0", **GOAL))
    assert env.start_m == DEFAULT_START_RADIUS_M and env.anneal_steps == DEFAULT_ANNEAL_STEPS
    assert env.end_m == env.unwrapped.config.tolerance == 0.005
    obs, _ = env.reset(seed=0)
    dg = obs["desired_goal"]
    ag = dg + np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.07]])
    np.testing.assert_array_equal(env.compute_reward(ag, dg[None], [{}, {}]), [0.0, -1.0])
    assert env.compute_reward(dg, dg, {}) == 0.0 and isinstance(env.compute_reward(dg, dg, {}), float)
    for _ in range(5):
        obs, reward, terminated, _, info = env.step(env.action_space.sample())
        # the HER invariant at the current radius; success and termination stay the env's 5 mm
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert info["is_success"] == (info["distance"] <= 0.005)
        assert reward == -float(info["distance"] > env.radius)
    assert env.num_steps == 5
    env.set_num_steps(DEFAULT_ANNEAL_STEPS)
    assert math.isclose(env.radius, 0.005)
    np.testing.assert_array_equal(env.compute_reward(ag, dg[None], None), [-1.0, -1.0])
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "kw", "match"),
    [
        ({"obs_mode": "state"}, {}, "obs_mode='goal'"),
        ({"obs_mode": "goal", "reward_type": "dense"}, {}, "reward_type='sparse'"),
        ({}, {"start_m": 0.004}, "must exceed"),
        ({}, {"start_m": float("nan")}, "start_m"),
        ({}, {"anneal_steps": 2.5}, "anneal_steps"),
        ({}, {"start_step": -1}, "start_step"),
        ({}, {"end_m": 0.0}, "end_m"),
        ({}, {"schedule": "linear"}, "steps, success"),
        ({}, {"schedule": "success", "gate": 0.0}, "gate"),
        ({}, {"schedule": "success", "window": 2.5}, "window"),
        ({}, {"schedule": "success", "shrink": 1.0}, "shrink"),
    ],
)
def test_curriculum_wrapper_rejects_bad_envs_and_values(kwargs, kw, match):
    env_kwargs = {**GOAL, **kwargs}
    base = gym.make("SafflowerPick-v0", **env_kwargs)
    with pytest.raises(ValueError, match=match) as err:
        SuccessRadiusCurriculum(base, **kw)
    assert "\n" not in str(err.value)
    base.close()


def test_success_schedule_shrinks_only_after_enough_episodes_end_within_the_radius():
    env = SuccessRadiusCurriculum(
        gym.make("SafflowerPick-v0", **GOAL), schedule="success", window=3, gate=0.6
    )
    assert env.radius == env.start_m
    env.set_num_steps(10**6)  # the step count does not move this schedule
    assert env.radius == env.start_m
    # a policy that stays put ends its episodes far from the goal: the radius holds
    for seed in range(3):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
            done = term or trunc
        assert info["distance"] > env.start_m or seed < 2
    assert env.radius == env.start_m
    # episodes that end within the radius (counted directly) shrink it by `shrink` once the gate is passed
    for d in (0.01, 0.06, 0.01):
        env._episode_end(d)
    assert math.isclose(env.radius, 0.8 * env.start_m)
    for _ in range(40):
        env._episode_end(0.0)
    assert env.radius == env.end_m  # never below the env's tolerance
    env.close()


def test_curriculum_wrapper_inside_sb3_sac_her_relabels_at_its_radius(one_torch_thread):
    from stable_baselines3 import SAC, HerReplayBuffer

    env = SuccessRadiusCurriculum(gym.make("SafflowerPick-v0", **GOAL), anneal_steps=1000)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, learning_starts=100, seed=0)
    model.learn(total_timesteps=160)
    assert env.num_steps == 160 and math.isclose(env.radius, curriculum_radius(160, 0.05, 0.005, 1000))
    # HER's relabelled rewards come from the wrapper: reached goals within the radius are 0, not -1
    buf = model.replay_buffer
    samples = buf.sample(256, env=model.get_vec_normalize_env())
    achieved = samples.next_observations["achieved_goal"].cpu().numpy().astype(np.float64)
    desired = samples.observations["desired_goal"].cpu().numpy().astype(np.float64)
    dist = np.linalg.norm(achieved - desired, axis=-1)
    rewards = samples.rewards.cpu().numpy().ravel()
    # stored (unrelabelled) rewards were computed at the wider radius of their step: compare outside that band
    clear = (dist <= env.radius) | (dist > env.start_m)
    np.testing.assert_array_equal(rewards[clear], -(dist[clear] > env.radius).astype(np.float32))
    assert np.any(rewards == 0.0), "HER's future goals within the radius count as reached"
    env.close()


def _load_example():
    spec = importlib.util.spec_from_file_location("sac_her_curriculum", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("recipe", ["sb3-defaults", "train-agent"])
def test_plain_sac_her_example_runs_and_writes_its_result(tmp_path, one_torch_thread, recipe):
    out = tmp_path / "result.json"
    args = [
        "--steps",
        "150",
        "--eval-episodes",
        "1",
        "--eval-every",
        "0",
        "--recipe",
        recipe,
        "--out",
        str(out),
    ]
    assert _load_example().main(args) == 0
    result = json.loads(out.read_text())
    assert result["steps"] == 150 and 0.0 <= result["success_rate"] <= 1.0 and result["recipe"] == recipe
    assert result["env_kwargs"] == {"obs_mode": "goal", "target_source": "oracle", "reward_type": "sparse"}
    for key in ("command", "wall_s", "train_wall_s", "versions", "curve"):
        assert key in result


@pytest.mark.slow
def test_plain_sac_her_example_reaches_80_percent_in_60k_steps(tmp_path, one_torch_thread):
    """Issue 13's done-when with the README's SAC settings (about 25 min on one CPU core). With SB3's default
    SAC settings the same script reached 2 % (docs/results/sac_her_curriculum_seed0.json)."""
    out = tmp_path / "result.json"
    args = ["--steps", "60000", "--eval-every", "0", "--recipe", "train-agent", "--out", str(out)]
    assert _load_example().main(args) == 0
    assert json.loads(out.read_text())["success_rate"] >= 0.8


def test_readme_rl_example_runs_as_written_with_fewer_steps(one_torch_thread):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.DOTALL)
    blocks = [b for b in blocks if "HerReplayBuffer" in b]
    assert blocks, "the README's first RL example uses SAC + HerReplayBuffer"
    code = blocks[0].replace(".learn(50_000)", ".learn(150)")
    assert "SuccessRadiusCurriculum(env)" in code and ".learn(150)" in code
    namespace: dict = {"gym": gym}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - our own documentation
    assert namespace["model"].num_timesteps == 150 and namespace["env"].num_steps == 150
    namespace["env"].close()
