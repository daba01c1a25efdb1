"""Tests of SafflowerPick-v0: config validation, IK controller, env API, checkers, determinism, rewards."""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the env and selects headless EGL before mujoco loads)

# isort: split
import dataclasses
import os
import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safflower_env.control import IKConfig, TcpController, blade_aligned_quat
from safflower_env.env_config import EnvConfig
from safflower_env.robot import arm_scene_xml_path

ARM_JOINTS = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
FAST = dict(target_source="oracle", plant_bank_size=2)


# ----------------------------------------------------------------------------- config
def test_config_defaults_are_valid_and_frozen():
    cfg = EnvConfig()
    assert cfg.obs_mode == "state" and cfg.control == "ee_delta" and cfg.tolerance == 0.005
    assert cfg.control_hz == 20.0 and cfg.wind is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.obs_mode = "goal"  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"obs_mode": "pixels"}, "'state', 'goal', 'pointcloud', 'rgb', 'depth', 'rgbd'"),
        ({"image_width": 8}, "image_width"),
        ({"target_source": "gt"}, "'perception', 'oracle'"),
        ({"control": "torque"}, "'ee_delta', 'joint_delta'"),
        ({"reward_type": "shaped"}, "'dense', 'sparse'"),
        ({"tolerance": 0.0}, "(0.0, 0.1]"),
        ({"tolerance": float("nan")}, "tolerance"),
        ({"noise": "high"}, "'off', 'realistic'"),
        ({"cameras": 7}, "[1, 3]"),
        ({"cameras": "ring"}, "'single', 'rig3'"),
        ({"plant": "tree"}, "'potted', 'field'"),
        ({"plant": 3}, "PlantConfig"),
        ({"scene": "greenhouse"}, "'potted', 'row'"),
        ({"wind": 1}, "True, False"),
        ({"render_mode": "rgb"}, "'rgb_array', 'depth_array', 'human'"),
        ({"plant_bank_size": 0}, "plant_bank_size"),
        ({"pointcloud_points": 8}, "[16, 65536]"),
        ({"pointcloud_every_k": 0}, "pointcloud_every_k"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"control_hz": -1.0}, "control_hz"),
        ({"max_ee_step_m": 0.5}, "(0.0, 0.05]"),
        ({"terminate_on_success": "yes"}, "terminate_on_success"),
        ({"pointcloud_reuse_static": 1}, "pointcloud_reuse_static"),
    ],
)
def test_bad_config_values_raise_value_error_naming_valid_values(kwargs, needle):
    with pytest.raises(ValueError) as err:
        EnvConfig.from_kwargs(**kwargs)
    assert needle in str(err.value)
    assert next(iter(kwargs)) in str(err.value)


def test_unknown_kwarg_lists_valid_arguments():
    with pytest.raises(
        ValueError, match="unknown SafflowerPick argument.*obs_modee.*valid arguments: obs_mode"
    ):
        EnvConfig.from_kwargs(obs_modee="state")


def test_gym_make_rejects_bad_kwargs():
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make("SafflowerPick-v0", obs_mode="pixels", target_source="oracle")
    with pytest.raises(ValueError, match="unknown SafflowerPick argument"):
        gym.make("SafflowerPick-v0", bogus=1)


# ----------------------------------------------------------------------------- IK controller
@pytest.fixture(scope="module")
def arm():
    model = mujoco.MjModel.from_xml_path(str(arm_scene_xml_path()))
    ctrl = TcpController(model, "tcp", ARM_JOINTS)
    q0 = model.key_qpos[0].copy()
    pos, mat = ctrl.forward(q0)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.ravel())
    return model, ctrl, q0, pos, mat, quat


def test_ik_jacobian_matches_finite_differences(arm):
    model, ctrl, q0, pos, _, _ = arm
    ctrl._fk_jac(q0)
    jac = ctrl._jac[:3, :6].copy()
    num = np.stack([(ctrl.forward(q0 + 1e-6 * e)[0] - pos) / 1e-6 for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(jac, num, atol=1e-5)


def test_ik_solve_reaches_poses_with_held_orientation(arm):
    _, ctrl, q0, pos, mat, quat = arm
    rng = np.random.default_rng(0)
    for _ in range(10):
        # The home pose is folded (elbow 2.4 rad): targets lie in front of it, away from the base (-x).
        target = pos + rng.uniform([-0.15, -0.1, -0.1], [-0.02, 0.1, 0.1])
        res = ctrl.solve(target, quat, q0)
        assert res.success, res
        p, m = ctrl.forward(res.q)
        assert np.linalg.norm(p - target) <= ctrl.config.pos_tol_m
        assert np.abs(m - mat).max() < 0.05
        assert np.all(res.q >= ctrl.lower) and np.all(res.q <= ctrl.upper)


def test_ik_reports_unreachable_targets(arm):
    _, ctrl, q0, pos, _, quat = arm
    res = ctrl.solve(pos + np.array([0.0, 0.0, 3.0]), quat, q0, max_iters=60)
    assert not res.success and res.pos_error_m > 1.0


def test_track_step_moves_tcp_by_the_commanded_delta(arm):
    _, ctrl, q0, pos, mat, quat = arm
    q, p_des = q0.copy(), pos.copy()
    step = np.array([-0.02, 0.01, 0.015])
    for _ in range(5):
        p_des = p_des + step
        q, _ = ctrl.track_step(q, p_des, quat)
    p, m = ctrl.forward(q)
    assert np.linalg.norm(p - p_des) < 0.003
    assert np.abs(m - mat).max() < 0.01
    q2, _ = ctrl.track_step(q, p, quat)  # zero delta: the arm holds still
    np.testing.assert_allclose(q2, q, atol=1e-3)
    # Anti wind-up: a far target is pulled to within max_err_m of the commanded TCP.
    _, used = ctrl.track_step(q, p + np.array([0.0, 0.0, 0.5]), quat, max_err_m=0.02)
    np.testing.assert_allclose(np.linalg.norm(used - p), 0.02, rtol=1e-6)


def test_ik_config_validation():
    with pytest.raises(ValueError, match="damping"):
        IKConfig(damping=0.0)
    with pytest.raises(ValueError, match="max_iters"):
        IKConfig(max_iters=0)


def test_controller_rejects_unknown_names(arm):
    model = arm[0]
    with pytest.raises(ValueError, match="site"):
        TcpController(model, "nope", ARM_JOINTS)
    with pytest.raises(ValueError, match="joint 'nope'"):
        TcpController(model, "tcp", ["nope"])


# ----------------------------------------------------------------------------- env
def make(**kwargs):
    return gym.make("SafflowerPick-v0", **{**FAST, **kwargs})


def _checker_warnings(env) -> list[str]:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("obs_mode", ["state", "goal"])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(obs_mode):
    env = make(obs_mode=obs_mode)
    assert _checker_warnings(env) == []
    env.close()


def test_spaces_and_observation_layout():
    env = make()
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    assert env.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    assert obs.shape == (28,) and obs.dtype == np.float64 and env.observation_space.contains(obs)
    entry = u.bank_entry(info["bank_index"])
    np.testing.assert_allclose(obs[12:15], entry.data.site_xpos[entry.arm.tcp_site])
    np.testing.assert_allclose(obs[19:22], u._target)
    np.testing.assert_allclose(obs[25:28], obs[12:15] - obs[19:22])
    assert abs(np.linalg.norm(obs[15:19]) - 1.0) < 1e-9 and abs(np.linalg.norm(obs[22:25]) - 1.0) < 1e-9
    assert info["target_source"] == "oracle" and info["perception_error"] == 0.0
    for key in ("is_success", "distance", "true_distance", "harvest_success", "contacts", "target_source"):
        assert key in info
    assert set(info["contacts"]) >= {"filament", "stem", "leaf"}
    assert u.physics_timestep == pytest.approx(0.01) and u.bank_entry(0).model.opt.timestep == pytest.approx(
        0.01
    )
    env.close()


def _rollout(env, seed, steps=25):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        out.append(np.append(obs, [reward, info["distance"]]))
        if term or trunc:
            break
    return np.concatenate(out)


def test_same_seed_same_rollout_different_seed_different():
    a, b = make(), make()
    ra, rb = _rollout(a, 11), _rollout(b, 11)
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(_rollout(a, 12), ra)
    a.close()
    b.close()


def test_pickle_round_trip_gives_the_same_episode():
    env = make(obs_mode="goal", reward_type="sparse")
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.config == env.unwrapped.config
    o1, _ = env.reset(seed=5)
    o2, _ = clone.reset(seed=5)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    env.close()
    clone.close()


def test_ee_delta_moves_the_tcp_towards_the_commanded_direction():
    env = make(tool_orientation="home")
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["tool_quat"], env.unwrapped._entry.arm.hold_quat)
    start = obs[12:15].copy()
    for _ in range(5):
        obs, *_ = env.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))
    moved = obs[12:15] - start
    assert 0.07 < moved[2] <= 0.1 + 1e-3  # 5 steps of at most 2 cm
    assert np.linalg.norm(moved[:2]) < 0.01
    # orientation held
    assert abs(abs(float(np.dot(obs[15:19], env.unwrapped._entry.arm.hold_quat))) - 1.0) < 1e-3
    env.close()


def _rot(quat):
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


@pytest.mark.parametrize("axis", [(0.0, 0.0, 1.0), (0.3, -0.2, 0.9), (-0.6, 0.1, 0.5), (1.0, 0.0, 0.0)])
def test_blade_aligned_quat_puts_tool_y_on_the_axis_and_keeps_the_tool_pointing_away(axis):
    home = np.array([0.5, 0.5, 0.5, 0.5])  # tool z along world +x, tool y along world +z
    rot, rot0 = _rot(blade_aligned_quat(home, np.array(axis) * 3.0)), _rot(home)
    a = np.array(axis) / np.linalg.norm(axis)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    np.testing.assert_allclose(rot[:, 1], a, atol=1e-9)  # blade width along the head axis
    if abs(a @ rot0[:, 2]) < 0.99:  # the cutter still points away from the arm, as much as it can
        assert rot[:, 2] @ rot0[:, 2] == pytest.approx(np.sqrt(1.0 - (a @ rot0[:, 2]) ** 2))
    else:  # head axis along the home tool axis: the blade-closing direction is kept
        assert rot[:, 0] @ rot0[:, 0] == pytest.approx(1.0)
    # an upright head keeps the home orientation
    np.testing.assert_allclose(_rot(blade_aligned_quat(home, rot0[:, 1])), rot0, atol=1e-9)


@pytest.mark.parametrize("source", ["oracle", "perception"])
def test_head_tool_orientation_turns_the_blades_to_the_target_axis(source):
    env = make(target_source=source)
    tilted = 0
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        base = env.unwrapped
        hold = _rot(info["tool_quat"])
        axis = obs[22:25]
        home = _rot(base._entry.arm.hold_quat)
        aligned = abs(float(hold[:, 1] @ axis) - 1.0) < 1e-6
        # blade plane perpendicular to the observed axis, or (aligned pose unreachable) the home orientation
        assert aligned or np.allclose(hold, home, atol=1e-9)
        tilted += aligned and float(home[:, 1] @ axis) < 0.97
        for _ in range(15):
            obs, *_ = env.step(np.zeros(3, dtype=np.float32))
        assert abs(abs(float(np.dot(obs[15:19], info["tool_quat"]))) - 1.0) < 1e-4, "the TCP turns to it"
    assert tilted > 0, "some targets are tilted heads with the blades turned"
    env.close()


def test_straight_line_oracle_controller_succeeds_and_terminates():
    """A straight line from home to the target is often blocked by other organs' colliders (that is the
    task); over a few seeds it must succeed at least once, and success must terminate the episode."""
    env = make()
    successes = 0
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        for _ in range(100):
            delta = obs[19:22] - obs[12:15]
            action = np.clip(delta / env.unwrapped.config.max_ee_step_m, -1, 1).astype(np.float32)
            obs, reward, term, trunc, info = env.step(action)
            assert info["is_success"] == (info["distance"] <= 0.005)
            assert term == info["is_success"]
            if term or trunc:
                break
        if term:
            successes += 1
            assert info["harvest_success"] and reward == sum(info["reward_terms"].values())
            assert info["reward_terms"]["success"] == env.unwrapped.config.success_bonus
    assert successes >= 1
    env.close()


def test_nan_and_inf_actions_raise_and_out_of_range_actions_are_clipped():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.nan, 0, 0], dtype=np.float32))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([0, np.inf, 0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6, dtype=np.float32))
    a, b = make(), make()
    a.reset(seed=4)
    b.reset(seed=4)
    oa, *_ = a.step(np.array([5.0, -7.0, 0.3], dtype=np.float32))
    ob, *_ = b.step(np.array([1.0, -1.0, 0.3], dtype=np.float32))
    np.testing.assert_array_equal(oa, ob)
    for e in (env, a, b):
        e.close()


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_reward_equals_sum_of_terms_and_her_invariant(reward_type):
    env = make(obs_mode="goal", reward_type=reward_type, tolerance=0.05)
    u = env.unwrapped
    obs, _ = env.reset(seed=2)
    goals, infos, rewards = [], [], []
    for _ in range(60):
        delta = obs["desired_goal"] - obs["achieved_goal"]
        action = np.clip(delta / 0.02 + env.np_random.normal(0, 0.3, 3), -1, 1).astype(np.float32)
        obs, reward, term, trunc, info = env.step(action)
        assert reward == sum(info["reward_terms"].values())
        assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        goals.append((obs["achieved_goal"], obs["desired_goal"]))
        infos.append(info)
        rewards.append(reward)
        if term or trunc:
            break
    ag = np.array([g[0] for g in goals])
    dg = np.array([g[1] for g in goals])
    batch = u.compute_reward(ag, dg, np.array(infos))
    np.testing.assert_array_equal(batch, np.array(rewards))
    # Relabelled goals (HER): the achieved goal as the goal gives the success reward.
    relabel = u.compute_reward(ag, ag, np.array(infos))
    expected = 0.0 if reward_type == "sparse" else u.config.success_bonus
    assert np.all(
        relabel
        >= expected
        + np.array([sum(i["reward_terms"][k] for k in ("filament", "stem", "leaf")) for i in infos])
        - 1e-12
    )
    assert info["is_success"] == (info["distance"] <= 0.05)
    env.close()


def test_compute_reward_accepts_her_placeholder_infos():
    """SB3's HerReplayBuffer passes empty info dicts unless copy_info_dict=True: no contact terms then."""
    u = make(obs_mode="goal").unwrapped
    ag = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    dg = np.zeros((2, 3))
    r = u.compute_reward(ag, dg, np.array([{}, {}]))
    np.testing.assert_allclose(r, [u.config.success_bonus, -0.1])
    u.close()


def test_compute_reward_only_in_goal_mode():
    assert not hasattr(make().unwrapped, "compute_reward")
    assert callable(make(obs_mode="goal").unwrapped.compute_reward)


def test_reset_options_pick_a_head_and_reject_bad_ones():
    env = make()
    env.reset(seed=0, options={"bank_index": 0})
    valid = [c.head for c in env.unwrapped.bank_entry(0).candidates]
    _, info = env.reset(seed=0, options={"bank_index": 0, "head": valid[-1]})
    assert info["head"] == valid[-1]
    with pytest.raises(ValueError, match="valid heads"):
        env.reset(options={"bank_index": 0, "head": 999})
    with pytest.raises(ValueError, match="valid options"):
        env.reset(options={"target": 1})
    env.close()


def test_render_modes_and_double_close():
    env = make(render_mode="rgb_array", render_width=64, render_height=48)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()
    env.close()
    env = make(render_mode="depth_array", render_width=64, render_height=48)
    env.reset(seed=0)
    depth = env.render()
    assert depth.shape == (48, 64) and depth.dtype == np.float32
    assert 0.3 < float(np.median(depth)) < 5.0  # metres, not the raw z-buffer in [0, 1]
    env.close()
    env.close()
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        assert "human" not in make().unwrapped.metadata["render_modes"]
        with pytest.raises(ValueError, match="needs a display"):
            make(render_mode="human")


def test_async_vector_env_with_two_envs():
    envs = gym.vector.AsyncVectorEnv([lambda: make(), lambda: make()])
    obs, _ = envs.reset(seed=[0, 1])
    assert obs.shape == (2, 28)
    obs, rew, term, trunc, info = envs.step(np.zeros((2, 3), dtype=np.float32))
    assert obs.shape == (2, 28) and rew.shape == (2,)
    envs.close()


def _pointcloud_env() -> gym.Env:
    return make(obs_mode="pointcloud", pointcloud_points=64, pointcloud_every_k=1)


def test_spawned_vector_workers_render_point_clouds_with_their_own_egl_contexts():
    envs = gym.vector.AsyncVectorEnv([_pointcloud_env] * 2, context="spawn")
    obs, _ = envs.reset(seed=[0, 1])
    first = obs["pointcloud"]
    assert first.shape == (2, 64, 6) and np.ptp(first[..., :3], axis=1).max() > 0.1  # plants, not zeros
    obs, *_ = envs.step(np.full((2, 3), 0.5, dtype=np.float32))
    assert obs["pointcloud"].shape == (2, 64, 6) and not np.array_equal(obs["pointcloud"], first)
    envs.close()


def test_joint_delta_control():
    env = make(control="joint_delta")
    assert env.action_space.shape == (6,)
    obs, _ = env.reset(seed=0)
    q0 = obs[:6].copy()
    for _ in range(3):
        obs, *_ = env.step(np.array([1, 0, 0, 0, 0, 0], dtype=np.float32))
    assert obs[0] - q0[0] > 0.15  # 3 steps of 0.1 rad target increments, servo lag allowed
    env.close()


def test_no_mujoco_warnings_under_random_actions():
    env = make()
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(100):
        *_, trunc, info = env.step(env.action_space.sample())
        assert not info["physics_unstable"]
    assert all(w.number == 0 for w in env.unwrapped._entry.data.warning)
    env.close()


def test_pointcloud_mode_checkers_only_warn_about_the_cloud_shape():
    env = make(obs_mode="pointcloud", pointcloud_points=128, pointcloud_every_k=2)
    caught = _checker_warnings(env)
    assert all("unconventional shape" in w for w in caught), caught  # the one documented SB3 warning
    obs, _ = env.reset(seed=0)
    cloud = obs["pointcloud"]
    assert cloud.shape == (128, 6) and cloud.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.ptp(cloud[:, :3], axis=0).max() > 0.1  # a plant, not a point
    obs2, *_ = env.step(np.zeros(3, dtype=np.float32))
    obs3, *_ = env.step(np.zeros(3, dtype=np.float32))  # step 2: re-rendered
    np.testing.assert_array_equal(obs2["pointcloud"], cloud)
    assert not np.array_equal(obs3["pointcloud"], cloud)
    env.close()


def test_pointcloud_reuse_of_the_static_scene_equals_a_full_render_while_the_arm_occludes():
    """The static scene's frames plus a depth pass of the moving geoms give the full render's clean cloud,
    bit for bit, on a fixed camera (hidden points dropped) and on the wrist camera (rendered in full)."""
    from agents.scripted import ScriptedPicker
    from safflower_env.sensors import frames_to_cloud, render_frames
    from safflower_env.sensors.camera import static_sensing

    env = make(obs_mode="pointcloud", noise="off", cameras="single_wrist")
    u = env.unwrapped
    picker = ScriptedPicker.from_env(env)
    obs, info = env.reset(seed=0)
    picker.reset(obs, info)
    entry = u._entry
    assert static_sensing(entry.scene).tolist() == [True, False]  # sensor0 fixed, the wrist camera moves
    at_rest = len(u.sensors.sense(entry, np.random.default_rng(0), reuse=True).points)
    counts = []
    for k in range(40):
        obs, _, term, trunc, _ = env.step(picker(obs))
        if k % 4 == 3:
            fast = u.sensors.sense(entry, np.random.default_rng(0))
            frames = render_frames(entry.scene, None, u.sensors.cache(), data=entry.data)
            full = frames_to_cloud(frames, crop_box=u.sensors.of(entry).crop)
            np.testing.assert_array_equal(fast.points, full.points)
            np.testing.assert_array_equal(fast.labels, full.labels)
            np.testing.assert_array_equal(fast.camera_index, full.camera_index)
            counts.append(int((full.camera_index == 0).sum()))
        if term or trunc:
            break
    rest0 = int((u.sensors.sense(entry, np.random.default_rng(0), reuse=True).camera_index == 0).sum())
    assert at_rest > 0 and min(counts) < rest0  # the arm did hide part of the plant from sensor0
    env.close()
    windy = make(obs_mode="pointcloud", wind=True)
    windy.reset(seed=0)
    assert static_sensing(windy.unwrapped._entry.scene) is None  # swaying heads: always the full render
    windy.close()


def test_lighting_is_drawn_per_bank_entry_from_the_bank_seed():
    """lighting="randomised": every plant of the bank under its own lights, the same for the same bank seed
    on any env; the cameras see it; "fixed" keeps the scene's own lights (no draw)."""
    kw = dict(obs_mode="rgb", image_width=64, image_height=48, plant_bank_size=2)
    fixed, lit, again = make(**kw), make(lighting="randomised", **kw), make(lighting="randomised", **kw)
    other = make(lighting="randomised", bank_seed=5, **kw)
    lights = []
    for env in (fixed, lit, again, other):
        obs, _ = env.reset(seed=0, options={"bank_index": 0})
        m = env.unwrapped.bank_entry(0).model
        lights.append((m.light_dir.copy(), m.light_diffuse.copy(), obs["sensor0_rgb"]))
    m1 = lit.unwrapped.bank_entry(1).model
    for a, b in zip(lights[1], lights[2]):
        np.testing.assert_array_equal(a, b)  # same bank seed: the same lights and image
    assert not np.array_equal(lights[0][0], lights[1][0])  # drawn, not the scene's own
    assert not np.array_equal(lights[1][1], lights[3][1])  # another bank seed, other lights
    assert not np.array_equal(m1.light_diffuse, lights[1][1])  # each entry its own
    assert not np.array_equal(lights[0][2], lights[1][2])  # and the camera sees it
    for env in (fixed, lit, again, other):
        env.close()
    with pytest.raises(ValueError, match="lighting='noon' is invalid; valid values: 'fixed', 'randomised'"):
        EnvConfig(lighting="noon")


@pytest.mark.parametrize("obs_mode", ["rgb", "depth", "rgbd"])
def test_image_modes_pass_both_checkers_with_per_camera_images(obs_mode):
    env = make(
        obs_mode=obs_mode, cameras="single_wrist", image_width=64, image_height=48, pointcloud_every_k=2
    )
    assert _checker_warnings(env) == []  # depth is a uint8 image too: SB3's CNN takes every image key
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    want = {"state"}
    if obs_mode != "depth":
        want |= {"sensor0_rgb", "wrist_rgb"}
    if obs_mode != "rgb":
        want |= {"sensor0_depth", "wrist_depth"}
    assert set(obs) == want
    for key in want - {"state"}:
        assert obs[key].shape[:2] == (48, 64) and obs[key].dtype == np.uint8
    if obs_mode != "depth":
        assert obs["sensor0_rgb"].std() > 5  # a picture, not a blank frame
    if obs_mode != "rgb":
        depth = env.unwrapped.images.depth_metres("sensor0_depth", obs["sensor0_depth"])
        assert 0.2 < float(np.median(depth[depth > 0])) < 3.0  # metres: the plant and the floor
    # the wrist camera moves with the arm: its image changes when the arm does, at the k-th step
    key = "wrist_rgb" if obs_mode != "depth" else "wrist_depth"
    obs1, *_ = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    np.testing.assert_array_equal(obs1[key], obs[key])
    obs2, *_ = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    assert not np.array_equal(obs2[key], obs[key])
    env.close()


@pytest.mark.parametrize("obs_mode", ["state", "goal", "pointcloud", "rgb", "depth", "rgbd"])
@pytest.mark.parametrize("env_id", ["SafflowerPick-v0", "SafflowerHarvest-v0"])
def test_every_obs_mode_of_both_envs_changes_when_the_arm_moves(env_id, obs_mode):
    """A few steps of a constant action: the observation moves with the arm, and the k-th step's cloud or
    images equal a fresh sense / render of the same state (the one step loop refreshes them in both envs)."""
    kw = dict(target_source="oracle", plant_bank_size=1, obs_mode=obs_mode, pointcloud_every_k=3)
    kw.update(cameras="single_wrist", image_width=48, image_height=40, pointcloud_points=256)
    env = gym.make(env_id, **kw)
    u = env.unwrapped
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[:3] = (0.0, 0.6, 0.8)  # the TCP rises and turns aside; the harvest env's cutter stays open
    if env_id == "SafflowerHarvest-v0":
        action[3] = -1.0
    first, _ = env.reset(seed=2)
    obs = first
    for _ in range(2):
        obs, *_ = env.step(action)
    rng_state = u.np_random.bit_generator.state  # the k-th step draws the cloud sample from it
    obs, *_ = env.step(action)
    assert env.observation_space.contains(obs)
    state0, state1 = u.layout.state(first), u.layout.state(obs)
    tcp = u.layout.tcp
    assert np.linalg.norm(state1[tcp] - state0[tcp]) > 0.02  # the arm moved
    if obs_mode == "goal":
        assert not np.array_equal(obs["achieved_goal"], first["achieved_goal"])
    if obs_mode == "pointcloud":
        assert not np.array_equal(obs["pointcloud"], first["pointcloud"])
        rng = np.random.default_rng()
        rng.bit_generator.state = rng_state
        np.testing.assert_array_equal(obs["pointcloud"], u.sensors.observe_cloud(u._entry, rng))
    if obs_mode in ("rgb", "depth", "rgbd"):
        fresh = u.sensors.observe_images(u._entry, u.images)
        assert set(fresh) == set(obs) - {"state"}
        for key, image in fresh.items():
            np.testing.assert_array_equal(obs[key], image)
            if key.startswith("wrist"):
                assert not np.array_equal(obs[key], first[key]), key
    env.close()


def test_uint8_depth_is_the_float_depth_to_half_a_step():
    """`depth_dtype="uint8"` (default) codes the metres of `depth_dtype="float32"` linearly over each
    camera's range (0 = no depth); decoding gives the metres back within half a step."""
    from safflower_env.observation import depth_from_uint8, depth_to_uint8

    kw = dict(obs_mode="depth", cameras="single_wrist", image_width=64, image_height=48, plant_bank_size=1)
    coded, metres = make(**kw), make(depth_dtype="float32", **kw)
    a, _ = coded.reset(seed=4)
    b, _ = metres.reset(seed=4)
    spec = coded.unwrapped.images
    assert metres.unwrapped.observation_space["wrist_depth"].dtype == np.float32
    for i, name in enumerate(spec.names):
        key = f"{name}_depth"
        far, near = spec.max_range_m[i], spec.min_range_m[i]
        assert a[key].dtype == np.uint8 and b[key].dtype == np.float32
        assert ((a[key] == 0) == (b[key] == 0)).all() and (b[key] > 0).any()
        back = spec.depth_metres(key, a[key])
        assert np.abs(back - b[key]).max() <= 0.5 * (far - near) / 254 + 1e-6
        np.testing.assert_array_equal(depth_to_uint8(b[key], near, far), a[key])
    edges = depth_to_uint8(np.array([0.0, 0.1, 3.0, 1.55]), 0.1, 3.0)
    assert edges.tolist() == [0, 1, 255, 128]
    np.testing.assert_allclose(depth_from_uint8(edges, 0.1, 3.0), [0.0, 0.1, 3.0, 1.55], atol=0.006)
    with pytest.raises(ValueError, match="depth_dtype='uint16' is invalid; valid values: 'uint8', 'float32'"):
        EnvConfig(depth_dtype="uint16")
    coded.close()
    metres.close()


def test_sb3_cnn_policy_trains_on_rgbd_images():
    """SB3's `MultiInputPolicy` puts its NatureCNN on every image key of `obs_mode="rgbd"` (depth too) and
    PPO trains a few hundred steps."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.torch_layers import NatureCNN

    env = make(obs_mode="rgbd", image_width=64, image_height=64, plant_bank_size=1, pointcloud_every_k=1)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = PPO("MultiInputPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
        extractors = model.policy.features_extractor.extractors
        cnn = {k for k, m in extractors.items() if isinstance(m, NatureCNN)}
        assert cnn == {"sensor0_rgb", "sensor0_depth"}
        model.learn(total_timesteps=256)
        assert model.num_timesteps >= 256
        action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
        assert action.shape == (3,)
    finally:
        torch.set_num_threads(threads)
        env.close()


def test_perception_with_ground_truth_labels_targets_a_real_head():
    from safflower_env.env import MATCH_RADIUS_M

    env = make(target_source="perception", weights="ground_truth", noise="realistic")
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info["target_source"] == "perception" and not info["perception_fallback"]
        entry = env.unwrapped.bank_entry(info["bank_index"])
        target = env.unwrapped._target
        # true labels: the target lies on some head (harvestable or not); scored against a harvestable one
        assert min(np.linalg.norm(target - h.point) for h in entry.true_heads) < MATCH_RADIUS_M
        assert info["false_pick"] == (info["perception_error"] > MATCH_RADIUS_M)
        assert info["false_pick"] == info["false_pick_on_non_harvestable"]
        assert 0.0 < info["perception_error"] and info["pick_confidence"] >= 0.25
        t = info["reset_time_s"]
        assert {"render", "cloud", "preprocessing", "network", "picking"} <= set(t)
        lp = env.unwrapped.last_perception
        assert lp.points.shape[1] == 6 and len(lp.labels) == len(lp.points)
        assert lp.view_points.shape == (1, 3)  # the one sensor camera's centre reached the rule
    env.close()


def test_perception_failure_falls_back_to_the_oracle(tmp_path):
    from perception.models import build_model, save_checkpoint

    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    weights = tmp_path / "untrained.pt"
    save_checkpoint(weights, build_model("pointnet", profile="cpu"), meta={"num_points": 256})
    env = make(target_source="perception", weights=str(weights))
    obs, info = env.reset(seed=0)
    if info["perception_fallback"]:  # an untrained network rarely finds a head
        assert info["target_source"] == "oracle" and info["perception_reason"]
        assert info["perception_error"] == 0.0
        np.testing.assert_allclose(obs[19:22], env.unwrapped._true_point)
    obs, *_ = env.step(np.zeros(3, dtype=np.float32))
    assert np.isfinite(obs).all()
    env.close()


def test_missing_weights_give_a_clear_error(tmp_path):
    env = make(target_source="perception", weights=str(tmp_path / "nope.pt"))
    with pytest.raises(FileNotFoundError, match="safflower train"):
        env.reset(seed=0)
    env.close()


def test_wind_sways_the_target_head():
    env = make(wind=True)
    obs, info = env.reset(seed=0)
    start = obs[19:22].copy()
    path = []
    for _ in range(30):
        obs, _, _, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        path.append(obs[19:22].copy())
        assert not info["physics_unstable"]
    moved = np.linalg.norm(np.array(path) - start, axis=1)
    assert 1e-4 < moved.max() < 0.05
    np.testing.assert_allclose(obs[19:22], env.unwrapped._true_point)  # oracle target follows its head
    # same seed, same gusts
    other = make(wind=True)
    other.reset(seed=0)
    for _ in range(30):
        o2, *_ = other.step(np.zeros(3, dtype=np.float32))
    np.testing.assert_array_equal(o2, obs)
    env.close()
    other.close()


def test_terminate_on_success_can_be_switched_off():
    env = make(terminate_on_success=False, tolerance=0.1)
    obs, _ = env.reset(seed=3)
    successes = 0
    for _ in range(40):
        action = np.clip((obs[19:22] - obs[12:15]) / 0.02, -1, 1).astype(np.float32)
        obs, reward, term, trunc, info = env.step(action)
        assert not term
        successes += info["is_success"]
    assert successes > 0
    env.close()


def test_perception_resets_are_deterministic():
    a = make(target_source="perception", weights="ground_truth", noise="realistic", plant_bank_size=1)
    b = make(target_source="perception", weights="ground_truth", noise="realistic", plant_bank_size=1)
    for seed in (0, 1):
        oa, ia = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        np.testing.assert_array_equal(oa, ob)
        assert ia["perception_error"] == ib["perception_error"]
    a.close()
    b.close()


def test_row_scene_and_field_plant_build_and_step():
    for kwargs in ({"scene": "row"}, {"plant": "field"}):
        env = make(plant_bank_size=1, **kwargs)
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(env.action_space.sample())
        assert np.isfinite(obs).all()
        r = env.unwrapped.reachability()
        assert 0 < r["reachable"] <= r["harvestable"]
        env.close()


def test_physics_instability_truncates_with_a_flag_instead_of_raising():
    env = make(plant_bank_size=1)
    env.reset(seed=0)
    env.unwrapped.bank_entry(0).data.qvel[:] = np.nan
    obs, reward, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
    assert trunc and info["physics_unstable"] and not term
    assert np.isfinite(obs).all() and np.isfinite(reward)
    obs, reward, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
    assert not info["physics_unstable"]  # recovered at the home pose
    env.close()


def test_reset_frames_are_rendered_once_per_bank_scene():
    env = make(target_source="perception", weights="ground_truth", plant_bank_size=1)
    env.reset(seed=0)
    entry = env.unwrapped.bank_entry(0)
    frames = env.unwrapped.sensors.of(entry).frames
    assert frames is not None
    _, info = env.reset(seed=1)
    assert env.unwrapped.sensors.of(entry).frames is frames  # reused; only the depth noise is drawn again
    assert info["reset_time_s"]["render"] < 0.01
    assert not hasattr(entry, "frames")  # the sensors keep what they sensed, not the bank entry
    env.close()
    assert env.unwrapped.sensors.of(entry).frames is None  # dropped with the bank


def test_physical_reachability_is_a_subset_of_kinematic():
    phys = make(plant_bank_size=3, bank_seed=3)
    kin = make(plant_bank_size=3, bank_seed=3, reachability="kinematic")
    phys.unwrapped.warm_bank()
    kin.unwrapped.warm_bank()
    rp, rk = phys.unwrapped.reachability(), kin.unwrapped.reachability()
    assert 0 < rp["reachable"] <= rp["kinematic"] and rk["reachable"] == rk["kinematic"]
    assert rp["check"] == "physical" and rk["check"] == "kinematic"
    assert 0 < rp["blade_aligned"] <= rp["reachable"]  # most heads are picked with the blades turned
    compared = 0
    for i in range(3):
        ep, ek = phys.unwrapped.bank_entry(i), kin.unwrapped.bank_entry(i)
        if ep.scene.plants[0].seed == ek.scene.plants[0].seed:  # same plant (no rebuild attempt skipped it)
            assert {c.head for c in ep.candidates} <= {c.head for c in ek.candidates}
            compared += 1
    assert compared >= 1
    phys.close()
    kin.close()


@pytest.mark.slow
def test_default_perception_env_passes_the_checkers():
    """The registered defaults (perception with the shipped weights, realistic depth noise)."""
    from safflower_env.env import shipped_weights_path

    if not os.path.exists(shipped_weights_path()):
        pytest.skip("no shipped PointSafNet weights")
    env = gym.make("SafflowerPick-v0", plant_bank_size=2)
    assert env.unwrapped.config.target_source == "perception"
    assert _checker_warnings(env) == []
    _, info = env.reset(seed=0)
    assert info["target_source"] == "perception"
    assert info["false_pick"] == (info["perception_error"] > 0.03)  # chosen without the truth, scored by it
    env.close()


# ----------------------------------------------------------------------------- step-loop speedups
def test_ik_chain_model_matches_the_full_scene_kinematics():
    env = make(wind=True)  # wind joints: the scene has dofs the arm chain does not
    env.reset(seed=0)
    entry = env.unwrapped._entry
    m = entry.model
    ctrl = entry.arm.ctrl
    assert ctrl._kin_model.nv == 6 < m.nv and ctrl._kin_model.ngeom == 0
    d = mujoco.MjData(m)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-3.0, 3.0, 6)
        d.qpos[:] = m.qpos0
        d.qpos[entry.arm.qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, jacr, entry.arm.tcp_site)
        pos, mat = ctrl.forward(q)
        np.testing.assert_array_equal(pos, d.site_xpos[entry.arm.tcp_site])
        np.testing.assert_array_equal(mat.ravel(), d.site_xmat[entry.arm.tcp_site])
        ctrl._fk_jac(q)
        full = np.vstack([jacp, jacr])[:, entry.arm.dadr]
        np.testing.assert_allclose(ctrl._jac[:, ctrl._dsel], full, rtol=0, atol=1e-12)
    env.close()


def _rollout(env, seed, steps=60):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    obs = []
    for _ in range(steps):
        o, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        obs.append(o)
    return np.array(obs)


def test_exact_speedup_flags_leave_the_motion_unchanged():
    from safflower_env.scene import builder

    base = make()
    base.reset(seed=0)
    flags = base.unwrapped._entry.model.opt.disableflags
    midphase, gravity = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE), int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    assert flags & midphase and flags & gravity  # every moving body (the arm) is gravity-compensated
    ref = _rollout(base, 3)
    for off, atol in ((midphase, 0.0), (gravity, 1e-9)):
        env = make()
        env.reset(seed=0)
        for i in range(env.unwrapped.config.plant_bank_size):
            env.unwrapped.bank_entry(i).model.opt.disableflags &= ~off  # back to MuJoCo's default
        np.testing.assert_allclose(_rollout(env, 3), ref, rtol=0, atol=atol)
        env.close()
    base.close()
    # Heads on wind joints are not compensated: their scene keeps gravity.
    windy = make(wind=True)
    windy.reset(seed=0)
    assert not windy.unwrapped._entry.model.opt.disableflags & gravity
    assert builder._exact_speedup_flags(windy.unwrapped._entry.model) == midphase
    windy.close()


@pytest.mark.parametrize("plant_contact", ["compliant", "sensed"])
def test_contact_counts_match_a_per_contact_classification(plant_contact):
    env = make(tolerance=0.001, terminate_on_success=False, plant_contact=plant_contact)
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    step = u.config.max_ee_step_m
    seen = targeted = 0
    for _ in range(60):  # straight into the head: the cutter brushes florets and the fruit ball
        action = np.clip((obs[19:22] - obs[12:15]) / step + np.array([0.0, 0.0, 0.3]), -1, 1)
        obs, _, _, _, info = env.step(action.astype(np.float32))
        entry, d = u._entry, u._entry.data
        want = dict.fromkeys(("filament", "fruit_ball", "stem", "leaf", "target_filament"), 0)
        names = {0: "filament", 1: "fruit_ball", 2: "leaf", 3: "stem"}
        for g1, g2 in d.contact.geom[: d.ncon]:
            for arm_g, other in ((g1, g2), (g2, g1)):
                if entry.arm.geoms[arm_g] and not entry.arm.geoms[other] and entry.geom_organ[other] >= 0:
                    want[names[int(entry.geom_organ[other])]] += 1
                    own = entry.scene.geom_head[other] == info["head"] and entry.scene.geom_plant[other] == 0
                    want["target_filament"] += int(entry.geom_organ[other] == 0 and own)
        assert info["contacts"] == want
        targeted += want["target_filament"]
        seen += sum(want.values())
    assert seen > 0  # the rollout did touch the plant
    assert targeted > 0  # ... and the target head's own florets
    env.close()


def _straight_in(env, seed, steps=60):
    """TCP positions and contact counts of a rollout straight into the target head."""
    obs, _ = env.reset(seed=seed)
    step = env.unwrapped.config.max_ee_step_m
    tcp, touched = [], 0
    for _ in range(steps):
        action = np.clip((obs[19:22] - obs[12:15]) / step + np.array([0.0, 0.0, 0.3]), -1, 1)
        obs, _, _, _, info = env.step(action.astype(np.float32))
        tcp.append(obs[12:15].copy())
        touched += sum(info["contacts"].values()) > 0
    return np.array(tcp), touched


def test_sensed_plant_contact_moves_like_the_compliant_plant():
    """The compliant plant's forces are small by design; "sensed" drops them (and their cost): the same
    rollout pressed into a head for 3 s (60 steps) stays within 2 mm (1.63 mm measured) and within 0.5 mm
    for its first half (0.38), touches the plant on about as many steps, and is deterministic (also on an env
    that was used before)."""
    kw = dict(tolerance=0.001, terminate_on_success=False)
    compliant, sensed = make(**kw), make(plant_contact="sensed", **kw)
    a, touched_a = _straight_in(compliant, 1)
    b, touched_b = _straight_in(sensed, 1)
    assert touched_a > 0 and abs(touched_a - touched_b) <= 0.2 * touched_a
    dev = np.linalg.norm(a - b, axis=1)
    assert dev.max() < 2e-3 and dev[:30].max() < 5e-4
    _straight_in(sensed, 3)
    np.testing.assert_array_equal(_straight_in(sensed, 1)[0], b)
    compliant.close()
    sensed.close()
    with pytest.raises(ValueError, match="plant_contact"):
        EnvConfig(plant_contact="soft")


def test_large_finite_actions_are_clipped_not_rejected():
    a, b = make(), make()
    a.reset(seed=2)
    b.reset(seed=2)
    oa, *_ = a.step(np.array([1e308, -1e308, 0.5]))  # a @ a overflows, yet every entry is finite
    ob, *_ = b.step(np.array([1.0, -1.0, 0.5]))
    np.testing.assert_array_equal(oa, ob)
    a.close()
    b.close()


def test_action_space_samples_are_bit_identical_to_gymnasium_box():
    from gymnasium import spaces

    for control in ("ee_delta", "joint_delta"):
        env = make(control=control)
        space = env.action_space
        ref = spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)
        assert isinstance(space, spaces.Box) and space == ref
        space.seed(11)
        ref.seed(11)
        for _ in range(200):
            a, b = space.sample(), ref.sample()
            assert a.dtype == b.dtype == np.float32 and space.contains(a)
            np.testing.assert_array_equal(a, b)
        clone = pickle.loads(pickle.dumps(space))
        np.testing.assert_array_equal(clone.sample(), space.sample())
        env.close()


# ----------------------------------------------------------------------------- step fast paths
def test_clip_array_matches_maximum_minimum():
    from safflower_env.control import clip_array

    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 3.0, 50)
    x[[3, 7]] = np.nan
    lo, hi = np.full(50, -1.5), np.full(50, 2.0)
    ref = np.minimum(np.maximum(x, lo), hi)
    np.testing.assert_array_equal(clip_array(x, lo, hi), ref)
    out = x.copy()
    assert clip_array(out, lo, hi, out=out) is out
    np.testing.assert_array_equal(out, ref)


@pytest.mark.parametrize("control", ["ee_delta", "joint_delta"])
def test_step_action_types_give_identical_steps(control):
    """float32 arrays (the fast path), float64 arrays and lists of the clipped values step identically."""
    envs = [make(control=control) for _ in range(3)]
    for env in envs:
        env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(12):
        a32 = (rng.uniform(-1.6, 1.6, envs[0].action_space.shape)).astype(np.float32)
        clipped = np.clip(a32.astype(np.float64), -1.0, 1.0)
        outs = [envs[0].step(a32), envs[1].step(clipped), envs[2].step(clipped.tolist())]
        for obs, reward, term, trunc, info in outs[1:]:
            np.testing.assert_array_equal(obs, outs[0][0])
            assert reward == outs[0][1] and term == outs[0][2] and trunc == outs[0][3]
            assert info == outs[0][4] and list(info) == list(outs[0][4])
    with pytest.raises(ValueError, match="NaN or inf"):
        envs[0].step(np.full(envs[0].action_space.shape, np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        envs[0].step(np.zeros(7, dtype=np.float32))
    for env in envs:
        env.close()


@pytest.mark.parametrize(("low", "high", "shape"), [(-1.0, 1.0, (3,)), (0.0, 4.0, (2, 3)), (-0.3, 0.7, (5,))])
def test_bounded_box_sample_paths_match_gymnasium(low, high, shape):
    from gymnasium import spaces

    from safflower_env.env import _BoundedBox

    space, ref = (cls(low, high, shape=shape, dtype=np.float32) for cls in (_BoundedBox, spaces.Box))
    space.seed(3)
    ref.seed(3)
    for _ in range(2000):
        a, b = space.sample(), ref.sample()
        assert a.shape == b.shape == shape and a.dtype == np.float32
        np.testing.assert_array_equal(a, b)


# ----------------------------------------------------------------------------- reliability
_FORK_SCRIPT = """
import safflower_env
import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv

kw = dict(plant_bank_size=1, weights={weights!r})
parent = gym.make("SafflowerPick-v0", **kw)
parent.reset(seed=0)  # the parent has rendered (EGL) and run torch
envs = AsyncVectorEnv([lambda: gym.make("SafflowerPick-v0", **kw)] * 2, context="fork")
obs, _ = envs.reset(seed=0)
envs.step(np.zeros((2, 3), dtype=np.float32))
envs.close()
parent.reset(seed=1)  # the parent renders again after the fork
print("fork ok", obs.shape)
"""


def _run_python(code: str, timeout_s: float) -> str:
    """Run `code` in a fresh interpreter; a hang fails the test after `timeout_s` instead of blocking it."""
    import subprocess
    import sys

    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s, check=False
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"the subprocess hung for {timeout_s} s (deadlock)")
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_async_vector_env_forked_after_the_parent_rendered_and_ran_torch_does_not_hang():
    from safflower_env.env import shipped_weights_path

    weights = None if os.path.exists(shipped_weights_path()) else "ground_truth"
    assert "fork ok (2, 28)" in _run_python(_FORK_SCRIPT.format(weights=weights), timeout_s=240)


def _episode(env, seed: int, steps: int = 4) -> list:
    """Reset with `seed` and step fixed actions: the observations, rewards and infos (timings dropped)."""
    obs, info = env.reset(seed=seed)
    info.pop("reset_time_s")
    out = [(obs, info)]
    for i in range(steps):
        action = np.full(env.action_space.shape, 0.5 - 0.3 * i, dtype=np.float32)
        out.append(env.step(action))
    return out


def _assert_bit_identical(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_bit_identical(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_bit_identical(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b or (a != a and b != b), (a, b)


@pytest.mark.parametrize("obs_mode", ["state", "goal", "pointcloud", "rgbd"])
@pytest.mark.parametrize("source", ["oracle", "perception"])
def test_a_reused_env_reseeded_repeats_a_fresh_envs_episode(obs_mode, source):
    kw = dict(obs_mode=obs_mode, target_source=source, plant_bank_size=1, pointcloud_every_k=2)
    if source == "perception":
        kw["weights"] = "ground_truth"
    used = make(**kw)
    _episode(used, seed=5)  # renders the bank scene's frames with another arm pose
    _episode(used, seed=6)
    fresh = make(**kw)
    _assert_bit_identical(_episode(used, seed=0), _episode(fresh, seed=0))
    used.close()
    fresh.close()


@pytest.mark.parametrize("env_id", ["SafflowerPick-v0", "SafflowerHarvest-v0"])
def test_a_failed_reset_leaves_the_previous_episode_intact(env_id):
    """Bad reset options raise before anything changes: the old episode goes on untouched (the next step
    equals a twin's that never saw the bad reset), also for the harvest task's plant state."""
    env, twin = gym.make(env_id, **FAST), gym.make(env_id, **FAST)
    for e in (env, twin):
        e.reset(seed=3, options={"bank_index": 0})
    for bad in ({"bank_index": 1, "head": 999}, {"bank_index": 1.7}, {"bank_index": True}, {"head": "2"}):
        with pytest.raises(ValueError, match="valid heads|give an integer"):
            env.reset(seed=9, options=bad)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[:3] = (0.3, -0.2, 0.1)
    for _ in range(3):
        _assert_bit_identical(env.step(action), twin.step(action))  # same scene, controls and RNG
    assert env.unwrapped._entry.index == 0
    _, info = env.reset(options={"bank_index": np.int64(1)})
    assert info["bank_index"] == 1
    env.close()
    twin.close()


@pytest.mark.parametrize("env_id", ["SafflowerPick-v0", "SafflowerHarvest-v0"])
def test_a_failed_first_reset_does_not_break_the_next_good_one(env_id):
    """A made env's first reset fails: the next good reset and its steps work (Gymnasium's passive checker,
    which breaks on that path, is off in the registrations), and step before any good reset refuses."""
    env = gym.make(env_id, **FAST)
    assert "PassiveEnvChecker" not in str(env)
    with pytest.raises(ValueError, match="valid heads"):
        env.reset(seed=0, options={"bank_index": 1, "head": 999})
    with pytest.raises(RuntimeError, match="no episode is running"):
        env.unwrapped.step(np.zeros(env.action_space.shape, dtype=np.float32))
    env.reset(seed=0)
    for _ in range(2):
        obs, reward, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert np.isfinite(reward) and env.observation_space.contains(obs)
    env.close()


def test_a_reset_failing_midway_makes_step_refuse_until_the_next_good_reset(monkeypatch):
    env = make(target_source="perception", weights="ground_truth", plant_bank_size=2)
    env.reset(seed=0, options={"bank_index": 0})
    inner = env.unwrapped

    def broken(*args, **kwargs):
        raise RuntimeError("sensor failure")

    monkeypatch.setattr(inner.task, "_perceive", broken)
    with pytest.raises(RuntimeError, match="sensor failure"):
        env.reset(seed=1, options={"bank_index": 1})
    with pytest.raises(RuntimeError, match=r"the last reset failed\); call reset\(\)"):
        inner.step(np.zeros(3, dtype=np.float32))
    monkeypatch.undo()
    env.reset(seed=1, options={"bank_index": 1})
    assert np.isfinite(env.step(np.zeros(3, dtype=np.float32))[1])
    env.close()


def test_sensor_renderers_are_bounded_and_the_bank_is_released():
    from safflower_env.env_config import MAX_PLANT_BANK

    env = make(target_source="perception", weights="ground_truth", plant_bank_size=3)
    for i in range(3):
        env.reset(seed=i, options={"bank_index": i})
    inner = env.unwrapped
    renderers = inner.sensors.renderers
    assert renderers is None or len(renderers) == 0  # rest frames only: no renderer kept
    env.close()
    assert inner._bank == {} and inner.sensors.renderers is None
    pc = make(obs_mode="pointcloud", plant_bank_size=6, pointcloud_every_k=1)
    for i in range(6):
        pc.reset(seed=i, options={"bank_index": i})
        pc.step(np.zeros(3, dtype=np.float32))
    renderer = next(iter(pc.unwrapped.sensors.renderers._items.values()))[1]
    assert len(pc.unwrapped.sensors.renderers) <= 4 and renderer._mjr_context.shadowSize == 0
    pc.close()
    bound = rf"plant_bank_size=4096 is out of range; valid range: \[1, {MAX_PLANT_BANK}\]"
    with pytest.raises(ValueError, match=bound):
        make(plant_bank_size=4096)


def test_perception_runs_torch_and_blas_on_the_configured_threads(monkeypatch):
    import torch

    from perception.segment import Segmenter
    from safflower_env.env import shipped_weights_path

    if not os.path.exists(shipped_weights_path()):
        pytest.skip("no shipped PointSafNet weights")
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads() -> list[int]:
        return sorted(lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas")

    seen, seen_blas = [], []
    predict = Segmenter.predict

    def spy(self, *args, **kwargs):
        seen.append(torch.get_num_threads())
        seen_blas.append(blas_threads())
        return predict(self, *args, **kwargs)

    monkeypatch.setattr(Segmenter, "predict", spy)
    before = torch.get_num_threads()
    with threadpool_limits(limits=3, user_api="blas"):  # a BLAS setting of the caller's own, kept outside
        for threads in (None, 1, 2):
            env = make(target_source="perception", plant_bank_size=1, torch_threads=threads)
            env.reset(seed=0)
            env.close()
            assert torch.get_num_threads() == before  # restored after each network call
            assert set(blas_threads()) == {3}  # and the BLAS pools
    assert seen == [before, 1, 2]
    assert [set(b) for b in seen_blas] == [{3}, {1}, {2}]  # numpy's and scipy's BLAS at the same count
    assert all(len(b) >= 2 for b in seen_blas[1:])
    with pytest.raises(ValueError, match="torch_threads=0"):
        make(torch_threads=0)


def test_large_render_sizes_complex_actions_and_numpy_scalars():
    env = make(render_mode="rgb_array", render_width=1500, render_height=32, plant_bank_size=1)
    env.reset(seed=0)
    assert env.render().shape == (32, 1500, 3)  # wider than the model's 1280-pixel offscreen buffer
    with pytest.raises(ValueError, match="complex"):
        env.step(np.array([0.1 + 1j, 0.0, 0.0]))
    with pytest.raises(ValueError, match="complex"):
        env.step([0.1, 0.2j, 0.0])
    env.close()
    cfg = EnvConfig(tolerance=np.float32(0.01), plant_bank_size=np.int64(2), wind=np.bool_(False))
    assert type(cfg.tolerance) is float and type(cfg.plant_bank_size) is int and cfg.wind is False
    with pytest.raises(ValueError, match="tolerance"):
        EnvConfig(tolerance=np.complex128(0.01))
    with pytest.raises(ValueError, match="plant_bank_size=2.0"):
        EnvConfig(plant_bank_size=np.float64(2.0))


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_the_reward_has_one_definition_for_steps_and_batches(reward_type):
    """`ReachReward.compute` on Python scalars (the step) and on arrays (compute_reward): the same bits."""
    from safflower_env.tasks.reach import ReachReward

    rew = ReachReward.from_config(EnvConfig(reward_type=reward_type, tolerance=0.01))
    rng = np.random.default_rng(0)
    dist = np.concatenate([rng.uniform(0.0, 0.05, 200), [0.0, 0.01]])
    flags = rng.integers(0, 3, (3, dist.size))
    batch, batch_terms = rew.compute(dist, *flags)
    for i, d in enumerate(dist.tolist()):
        r, terms = rew.compute(d, *(int(f[i]) for f in flags))
        assert type(r) is float and r == sum(terms.values())
        assert np.float64(r).tobytes() == batch[i].tobytes()
        for k, v in terms.items():
            assert np.float64(v).tobytes() == np.broadcast_to(batch_terms[k], dist.shape)[i].tobytes(), k


def test_cameras_accepts_a_sensor_rig_config():
    from safflower_env.sensors import SensorRigConfig

    a = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=1, cameras="rig3")
    b = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=1,
                 cameras=SensorRigConfig.preset("rig3"))  # fmt: skip
    try:
        assert b.unwrapped.config.camera_count == 3
        pa = a.unwrapped.perceive_scene(0, np.random.default_rng(0), true_labels=True)
        pb = b.unwrapped.perceive_scene(0, np.random.default_rng(0), true_labels=True)
        assert np.array_equal(pa.points, pb.points)
    finally:
        a.close()
        b.close()
    with pytest.raises(ValueError, match="SensorRigConfig"):
        gym.make("SafflowerPick-v0", target_source="oracle", cameras=2.5)
