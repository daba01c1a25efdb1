"""Agents: scripted picker, episode metrics, SB3 training/evaluation CLIs, point-cloud extractor, demo."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from agents.evaluate import EpisodeResult, run_episode, summarize
from agents.extractors import PointCloudExtractor, split_point_keys
from agents.scripted import ObsLayout, PickerConfig, ScriptedPicker, approach_direction, quat_to_mat
from safflower_cli import add_common_arguments

ORACLE = {"target_source": "oracle", "plant_bank_size": 4}


def _parse(module: Any, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    add_common_arguments(parser)  # what `safflower` adds to every subcommand
    return parser.parse_args(argv)


# ----------------------------------------------------------------------------------------------- geometry
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return quat_to_mat(q / np.linalg.norm(q))


def test_quat_to_mat_is_a_rotation_and_matches_mujoco():
    import mujoco

    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        r = quat_to_mat(q)
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q)
        np.testing.assert_allclose(r, ref.reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_approach_direction_lies_in_blade_plane_and_comes_from_below():
    rng = np.random.default_rng(1)
    elev, tilt = 0.6, 1.0
    reached = 0
    for _ in range(200):
        rot = _random_rotation(rng)
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        d = approach_direction(rot, axis, elev, tilt)
        assert abs(np.linalg.norm(d) - 1.0) < 1e-9
        assert abs(d @ rot[:, 0]) < 1e-9, "travel must stay in the blade (y-z) plane"
        assert d @ rot[:, 2] >= math.cos(tilt) - 1e-9, "tilt from the tool axis is bounded"
        if math.isclose(d @ axis, math.sin(elev), abs_tol=1e-9):
            reached += 1
        else:  # the wanted elevation was not reachable within the tilt bound: never from above the neck plane
            assert d @ axis <= math.sin(elev) + 1e-9
    assert reached > 50


def test_approach_direction_for_the_home_tool_pose_and_an_upright_head():
    # home pose: tool axis along world +x, blades close along world y, tool y up
    rot = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    d = approach_direction(rot, np.array([0.0, 0.0, 1.0]), 0.5, 1.0)
    np.testing.assert_allclose(d, [math.cos(0.5), 0.0, math.sin(0.5)], atol=1e-12)
    flat = approach_direction(rot, np.array([0.0, 0.0, 1.0]), 0.0, 1.0)
    np.testing.assert_allclose(flat, [1.0, 0.0, 0.0], atol=1e-12)


def test_picker_plans_in_the_held_tool_frame_of_the_reset_info():
    # measured TCP still at home (tool y up); the env holds a blade-aligned frame for a tilted head
    home = np.array([0.5, 0.5, 0.5, 0.5])
    from safflower_env.control import blade_aligned_quat

    axis = np.array([0.4, 0.2, 0.8])
    axis /= np.linalg.norm(axis)
    held = blade_aligned_quat(home, axis)
    state = np.zeros(28)
    state[15:19], state[19:22], state[22:25] = home, (0.5, 0.1, 1.0), axis
    picker = ScriptedPicker(PickerConfig(approach_elevation_rad=1.3, max_tilt_rad=1.4), ObsLayout(6))
    picker.reset(state, {"tool_quat": tuple(held)})
    pre, d = picker.plan(state)
    rot = quat_to_mat(held)
    assert d @ axis == pytest.approx(math.sin(1.3))  # the wanted elevation above the neck plane
    assert abs(d @ rot[:, 0]) < 1e-9, "travel in the held blade plane"
    np.testing.assert_allclose(pre, state[19:22] - 0.12 * d)
    picker.reset(state, {})  # no held orientation in the info: the measured TCP frame
    _, d_home = picker.plan(state)
    assert abs(d_home @ quat_to_mat(home)[:, 0]) < 1e-9
    assert not np.allclose(d_home, d)


def test_from_env_uses_the_flatter_approach_with_level_blades():
    env = gym.make("SafflowerPick-v0", tool_orientation="home", **ORACLE)
    cfg = ScriptedPicker.from_env(env).config
    assert (cfg.approach_elevation_rad, cfg.max_tilt_rad) == (0.9, 1.0)
    assert ScriptedPicker.from_env(gym.make("SafflowerPick-v0", **ORACLE)).config == PickerConfig()
    env.close()


@pytest.mark.parametrize(
    "field,value",
    [
        ("approach_elevation_rad", -0.1),
        ("approach_distance_m", 0.0),
        ("gain", 1.5),
        ("max_ee_step_m", math.nan),
    ],
)
def test_picker_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        PickerConfig(**{field: value})


def test_obs_layout_rejects_wrong_state_size():
    with pytest.raises(ValueError, match="expected"):
        ObsLayout(6).state(np.zeros(5))
    with pytest.raises(ValueError, match="observation"):
        ObsLayout(6).state({"foo": np.zeros(28)})


# ----------------------------------------------------------------------------------------------- metrics
class _ScriptedInfoEnv(gym.Env):
    """A stand-in env that replays a fixed sequence of infos (tests the metric bookkeeping exactly)."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, infos: list[dict[str, Any]]):
        self.infos = infos

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {"target_source": "oracle", "perception_error": 0.002}

    def step(self, action):
        info = self.infos[self.t]
        self.t += 1
        done = self.t == len(self.infos)
        return np.zeros(1, np.float32), -1.0, bool(info["is_success"]) and done, False, info


def _info(success: bool, filament: int, true_d: float, target: int | None = None) -> dict[str, Any]:
    """`target`: contacts with the target head's own florets (default: all `filament` contacts)."""
    own = filament if target is None else target
    return {
        "is_success": success,
        "harvest_success": true_d <= 0.005,
        "true_distance": true_d,
        "contacts": {
            "filament": filament,
            "fruit_ball": 0,
            "stem": 0,
            "leaf": int(filament > 1),
            "target_filament": own,
        },
    }


def test_run_episode_metrics_cut_step_and_filament_before_neck():
    infos = [_info(False, 0, 0.1), _info(False, 1, 0.05), _info(True, 2, 0.004)]
    res = run_episode(_ScriptedInfoEnv(infos), lambda obs: np.zeros(1), seed=3)
    assert (res.steps, res.cut_step, res.success_once, res.success_at_end) == (3, 3, True, True)
    assert res.harvest_success and math.isclose(res.true_error_mm, 4.0)
    assert res.filament_before_neck, "the contact at step 2 came before the cut step"
    assert res.contacts["filament"] == 2 and res.contacts["leaf"] == 1
    assert math.isclose(res.perception_error_mm, 2.0) and res.ret == -3.0
    # contact only on the cut step itself is not damage on the way in
    res2 = run_episode(_ScriptedInfoEnv([_info(False, 0, 0.1), _info(True, 1, 0.003)]), lambda o: np.zeros(1))
    assert not res2.filament_before_neck and res2.contacts["filament"] == 1
    # brushing a neighbour's florets on the way is counted apart from the target's own tuft
    infos3 = [_info(False, 1, 0.1, target=0), _info(True, 1, 0.003, target=1)]
    res3 = run_episode(_ScriptedInfoEnv(infos3), lambda o: np.zeros(1))
    assert res3.any_filament_before_neck and not res3.filament_before_neck


def test_summarize_rates_and_errors():
    a = EpisodeResult(seed=0, steps=10, ret=-1.0, success_once=True, harvest_success=True, true_error_mm=2.0)
    b = EpisodeResult(seed=1, steps=30, ret=-3.0, filament_before_neck=True)
    b.contacts["filament"] = 4
    s = summarize([a, b], wall_s=1.5)
    assert s["success_once"] == 0.5 and s["harvest_success"] == 0.5
    assert s["episode_len"] == 20.0 and s["return"] == -2.0 and s["mean_true_error_mm"] == 2.0
    assert s["contacts"]["filament"] == [0, 4] and s["no_filament_before_neck_rate"] == 0.5
    assert s["false_pick_rate"] == 0.0 and s["perception_fallback_rate"] == 0.0
    c = EpisodeResult(seed=2, target_source="perception", false_pick=True)
    d = EpisodeResult(seed=3, target_source="oracle", perception_fallback=True)
    s = summarize([a, b, c, d])
    assert s["false_pick_rate"] == 0.25 and s["perception_fallback_rate"] == 0.25
    with pytest.raises(ValueError):
        summarize([])


# ----------------------------------------------------------------------------------------------- scripted
def test_scripted_picker_succeeds_on_seeded_oracle_episodes():
    env = gym.make("SafflowerPick-v0", **ORACLE)
    picker = ScriptedPicker.from_env(env)
    try:
        results = [run_episode(env, picker, seed=s) for s in range(10)]
    finally:
        env.close()
    assert all(r.target_source == "oracle" for r in results)
    successes = sum(r.harvest_success for r in results)
    assert successes >= 9, [(r.seed, r.steps, round(r.true_error_mm, 1), r.contacts) for r in results]


def test_scripted_picker_uses_only_the_observation():
    """Two different envs giving the same observation get the same action (no hidden simulator access)."""
    env = gym.make("SafflowerPick-v0", **ORACLE)
    obs, _ = env.reset(seed=0)
    env.close()
    a1 = ScriptedPicker(layout=ObsLayout(6))(obs)
    a2 = ScriptedPicker(layout=ObsLayout(6))({"observation": obs.copy()})
    assert a1.shape == (3,) and a1.dtype == np.float32 and np.all(np.abs(a1) <= 1.0)
    np.testing.assert_array_equal(a1, a2)


def test_scripted_picker_rejects_joint_control():
    env = gym.make("SafflowerPick-v0", control="joint_delta", **ORACLE)
    with pytest.raises(ValueError, match="ee_delta"):
        ScriptedPicker.from_env(env)
    env.close()


# ----------------------------------------------------------------------------------------------- extractor
def test_split_point_keys_and_errors():
    space = spaces.Dict(
        {"state": spaces.Box(-1, 1, (28,)), "pointcloud": spaces.Box(-1, 1, (64, 6), dtype=np.float32)}
    )
    assert split_point_keys(space) == (["pointcloud"], ["state"])
    assert split_point_keys(spaces.Box(-1, 1, (32, 3))) == ([""], [])
    with pytest.raises(ValueError, match="no point-cloud key"):
        split_point_keys(spaces.Dict({"state": spaces.Box(-1, 1, (4,))}))
    with pytest.raises(ValueError):
        split_point_keys(spaces.Discrete(3))


def test_pointcloud_extractor_is_order_invariant_and_shaped():
    space = spaces.Dict(
        {"state": spaces.Box(-1, 1, (5,)), "pointcloud": spaces.Box(-1, 1, (32, 6), dtype=np.float32)}
    )
    torch.manual_seed(0)
    ext = PointCloudExtractor(space, features_dim=16)
    obs = {"state": torch.randn(2, 5), "pointcloud": torch.randn(2, 32, 6)}
    out = ext(obs)
    assert out.shape == (2, 16)
    perm = torch.randperm(32)
    shuffled = {"state": obs["state"], "pointcloud": obs["pointcloud"][:, perm]}
    torch.testing.assert_close(ext(shuffled), out)
    bare = PointCloudExtractor(spaces.Box(-1, 1, (32, 3)), features_dim=8)
    assert bare(torch.randn(3, 32, 3)).shape == (3, 8)


def test_pointcloud_extractor_inside_ppo_on_the_env():
    from stable_baselines3 import PPO

    env = gym.make(
        "SafflowerPick-v0", obs_mode="pointcloud", pointcloud_points=64, pointcloud_every_k=10, **ORACLE
    )
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=32,
        batch_size=16,
        n_epochs=1,
        seed=0,
        device="cpu",
        policy_kwargs={"features_extractor_class": PointCloudExtractor, "features_extractor_kwargs": {}},
    )
    assert isinstance(model.policy.features_extractor, PointCloudExtractor)
    before = [p.detach().clone() for p in model.policy.features_extractor.parameters()]
    model.learn(total_timesteps=32)
    after = list(model.policy.features_extractor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before)), "the extractor must be trained"
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.close()


# ----------------------------------------------------------------------------------------------- train/eval
def test_train_smoke_saves_a_model_that_loads_and_acts(tmp_path):
    from agents.train import load_model, make_single_env
    from safflower_cli import eval_agent as evaluate
    from safflower_cli import train_agent as train

    run_dir = tmp_path / "run"
    argv = ["--steps", "300", "--out", str(run_dir), "--learning-starts", "120", "--eval-freq", "150"]
    argv += ["--eval-episodes", "2", "--checkpoint-freq", "150", "--batch-size", "64", "--no-progress"]
    argv += ["--env-kwargs", json.dumps({"plant_bank_size": 2})]
    assert train.run(_parse(train, argv)) == 0
    for name in ("model.zip", "config.json", "evaluations.npz", "learning_curve.png", "summary.json"):
        assert (run_dir / name).is_file(), name
    assert (run_dir / "logs" / "part0" / "progress.csv").is_file()
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["algo"] == "sac" and cfg["her"] is True and cfg["env_kwargs"]["obs_mode"] == "goal"

    model, _ = load_model(run_dir)
    assert model.num_timesteps == 300
    env = make_single_env(cfg["env_kwargs"])
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=np.float32))
    env.close()

    # resume continues the same run to a larger step count
    assert train.run(_parse(train, [*argv[:1], "400", *argv[2:], "--resume"])) == 0
    model, _ = load_model(run_dir)
    assert model.num_timesteps == 400
    evals = np.load(run_dir / "evaluations.npz")
    assert list(evals["timesteps"]) == [150, 300]

    out_json = tmp_path / "eval.json"
    args = _parse(evaluate, ["--model", str(run_dir), "--episodes", "2", "--json", str(out_json)])
    assert evaluate.run(args) == 0
    metrics = json.loads(out_json.read_text())
    for key in ("success_once", "success_at_end", "harvest_success", "return", "episode_len", "contacts"):
        assert key in metrics, key
    assert metrics["episodes"] == 2 and len(metrics["contacts"]["filament"]) == 2
    assert metrics["env_id"] == metrics["trained_on"] == "SafflowerPick-v0"

    # the same policy scored on another version of its task (trained on v0, run on v2's site servos)
    v2_json = tmp_path / "eval_v2.json"
    argv = ["--model", str(run_dir), "--episodes", "1", "--env-version", "v2", "--json", str(v2_json)]
    assert evaluate.run(_parse(evaluate, argv)) == 0
    v2 = json.loads(v2_json.read_text())
    assert (v2["env_id"], v2["trained_on"], v2["episodes"]) == ("SafflowerPick-v2", "SafflowerPick-v0", 1)


def test_seeded_training_is_reproducible(tmp_path):
    """Two runs with the same seed give bit-identical policies (SB3's determinism convention)."""
    from agents.train import TrainConfig, load_model, train

    cfg = TrainConfig(
        steps=160,
        learning_starts=110,
        eval_freq=0,
        checkpoint_freq=0,
        batch_size=32,
        env_kwargs={"plant_bank_size": 2},
    )
    params = []
    for k in range(2):
        train(cfg, tmp_path / f"run{k}")
        model, _ = load_model(tmp_path / f"run{k}")
        params.append(torch.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert torch.equal(params[0], params[1])
    other = TrainConfig(**{**cfg.__dict__, "seed": 1})
    train(other, tmp_path / "run_seed1")
    model, _ = load_model(tmp_path / "run_seed1")
    assert not torch.equal(params[0], torch.cat([p.detach().flatten() for p in model.policy.parameters()]))


def test_train_config_validation():
    from agents.train import TrainConfig

    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="her"):
        TrainConfig(algo="ppo", her=True)
    with pytest.raises(ValueError, match="env_kwargs"):
        TrainConfig(env_kwargs={"obs_mode": "state"})
    with pytest.raises(ValueError, match="learning_starts"):
        TrainConfig(learning_starts=150, n_envs=2)  # HER needs a finished episode per env first
    assert TrainConfig().use_her and TrainConfig().resolved_reward_type == "sparse"
    assert not TrainConfig(algo="ppo").use_her and TrainConfig(algo="ppo").resolved_reward_type == "dense"


def test_her_tolerance_curriculum_schedule_and_wrapper():
    from agents.train import TrainConfig, curriculum_kwargs, her_tolerance
    from safflower_env.wrappers import SuccessRadiusCurriculum

    cfg = TrainConfig(steps=1000, her_tolerance_start_m=0.04, her_anneal_fraction=0.5)
    assert cfg.curriculum_active and cfg.env_tolerance == 0.005
    tols = [her_tolerance(cfg, t) for t in (0, 100, 250, 499, 500, 900)]
    assert math.isclose(tols[0], 0.04) and math.isclose(tols[4], 0.005) and math.isclose(tols[5], 0.005)
    assert all(a > b for a, b in zip(tols[:4], tols[1:5])), "the radius shrinks monotonically"
    assert not TrainConfig(her_tolerance_start_m=None).curriculum_active
    assert not TrainConfig(reward_type="dense").curriculum_active
    with pytest.raises(ValueError, match="her_tolerance_start_m"):
        TrainConfig(her_tolerance_start_m=0.004)  # must be wider than the env tolerance

    # train-agent wraps each training env in the shipped curriculum, following her_tolerance per env
    assert curriculum_kwargs(TrainConfig(her_tolerance_start_m=None)) is None
    two = TrainConfig(steps=1000, n_envs=2, learning_starts=201, her_tolerance_start_m=0.04)
    kw = curriculum_kwargs(two, start_steps=300)
    assert kw == {"start_m": 0.04, "end_m": 0.005, "anneal_steps": 250, "start_step": 150}
    base = gym.make("SafflowerPick-v0", obs_mode="goal", reward_type="sparse", **ORACLE)
    wrapped = SuccessRadiusCurriculum(base, **kw)
    assert math.isclose(wrapped.radius, her_tolerance(two, 300))
    wrapped.set_num_steps(200)
    assert math.isclose(wrapped.radius, her_tolerance(two, 400))

    env = SuccessRadiusCurriculum(base, **curriculum_kwargs(cfg))
    obs, _ = env.reset(seed=0)
    ag = obs["desired_goal"] + np.array([[0.0, 0.0, 0.03], [0.0, 0.0, 0.07]])
    np.testing.assert_array_equal(env.compute_reward(ag, obs["desired_goal"][None], None), [0.0, -1.0])
    env.set_num_steps(300)  # radius her_tolerance(cfg, 300) < 0.02 m
    np.testing.assert_array_equal(env.compute_reward(ag, obs["desired_goal"][None], None), [-1.0, -1.0])
    for _ in range(5):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)  # HER invariant
        assert info["is_success"] == (info["distance"] <= 0.005)  # success stays the env's
    env.close()


def test_resume_without_a_run_fails_clearly(tmp_path):
    from safflower_cli import train_agent as train

    args = _parse(train, ["--steps", "10", "--out", str(tmp_path / "none"), "--resume", "--no-progress"])
    with pytest.raises(FileNotFoundError, match="config.json"):
        train.run(args)


# ----------------------------------------------------------------------------------------------- demo
def test_demo_one_episode_writes_all_files(tmp_path):
    from safflower_cli import demo

    out = tmp_path / "demo"
    args = _parse(demo, ["--episodes", "1", "--out", str(out), "--target-source", "oracle"])
    assert demo.run(args) == 0
    for name in ("demo.mp4", "demo_frame.png", "perception.png", "summary.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    for key in ("episodes", "success_rate", "harvest_success_rate", "mean_true_error_mm", "contacts"):
        assert key in summary, key
    assert summary["episodes"] == 1
    assert set(summary["contacts"]) == {"filament", "stem", "leaf", "target_filament"}
    assert summary["mean_steps"] >= 1 and summary["wall_s"] > 0

    import imageio.v2 as imageio

    reader = imageio.get_reader(out / "demo.mp4")
    frame = reader.get_data(0)
    reader.close()
    assert frame.shape == (480, 640, 3)  # the default --size


def test_demo_harvest_runs_the_chosen_env_version(tmp_path):
    """`--env-version v2 --task harvest`: the scripted harvester on SafflowerHarvest-v2 (TCP site servos),
    which the summary names; it cuts heads there as on v0."""
    from safflower_cli import demo

    out = tmp_path / "harvest"
    argv = ["--task", "harvest", "--env-version", "v2", "--episodes", "1", "--bank-size", "1", "--no-video"]
    args = _parse(demo, [*argv, "--out", str(out), "--target-source", "oracle", "--no-progress"])
    assert demo.run(args) == 0
    summary = json.loads((out / "harvest_summary.json").read_text())
    assert summary["env"] == "SafflowerHarvest-v2"
    assert summary["heads_harvested"] >= 1 and summary["harvest_rate"] > 0.5
    with pytest.raises(SystemExit):
        _parse(demo, ["--env-version", "v9"])


def test_project_points_matches_the_renderer_camera():
    """A point on the camera's optical axis projects to the image centre; offsets move it the right way."""
    import mujoco

    from agents.demo import project_points

    xml = '<mujoco><worldbody><camera name="c" pos="0 0 1" fovy="60"/></worldbody></mujoco>'
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    px = project_points(model, data, 0, np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 2]]), 320, 240)
    np.testing.assert_allclose(px[0], [160, 120])
    assert px[1, 0] > 160 and np.isclose(px[1, 1], 120)  # +x world = right in the image
    assert px[2, 1] < 120  # +y world = up in the image for a camera looking down -z
    assert np.isnan(px[3]).all()  # behind the camera
    f = 0.5 * 240 / np.tan(np.deg2rad(30))
    np.testing.assert_allclose(px[1, 0] - 160, f * 0.1)


def test_demo_with_perception_targets_uses_the_envs_perception(tmp_path):
    """`--weights ground_truth` runs the env's perception path (true labels); the PNG shows its cloud."""
    from safflower_cli import demo

    out = tmp_path / "demo"
    args = _parse(demo, ["--episodes", "1", "--out", str(out), "--weights", "ground_truth", "--no-video"])
    assert demo.run(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["target_source"] == "perception"
    assert "perception path" in summary["perception_png"]["label_source"]
    assert summary["perception_png"]["points"] > 0 and (out / "perception.png").stat().st_size > 0
    assert not (out / "demo.mp4").exists()
