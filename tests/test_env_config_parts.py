"""The env config's parts decided in one place each: the sensor rig, the reward, the default target source."""

from __future__ import annotations

import dataclasses
import os

import pytest

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from safflower_env.env_config import EnvConfig
from safflower_env.sensing import default_target_source, shipped_weights_path
from safflower_env.sensors import SensorRigConfig, ring_cameras
from safflower_env.tasks.reach import ReachReward


@pytest.mark.parametrize(
    ("cameras", "fixed", "wrist"),
    [("single", 1, False), ("rig3", 3, False), ("single_wrist", 1, True), ("rig3_wrist", 3, True),
     (1, 1, False), (2, 2, False), (3, 3, False)],
)  # fmt: skip
def test_every_cameras_value_is_one_rig(cameras, fixed, wrist):
    cfg = EnvConfig(cameras=cameras)
    rig = SensorRigConfig.of(cameras)
    assert cfg.rig == rig and cfg.camera_count == len(rig.cameras) == fixed
    assert (rig.wrist_camera is not None) == wrist
    if isinstance(cameras, int) and cameras > 1:
        assert rig.cameras == ring_cameras(cameras)
    if cameras == 1:
        assert rig == SensorRigConfig.preset("single")  # one camera is the single preset's, not a ring's
    custom = SensorRigConfig(cameras=ring_cameras(2, radius_m=0.9))
    assert SensorRigConfig.of(custom) is custom and EnvConfig(cameras=custom).camera_count == 2


@pytest.mark.parametrize(
    ("cameras", "match"),
    [(0, r"\[1, 3\]"), (4, r"\[1, 3\]"), ("ring", "'single', 'rig3'"), (2.5, "SensorRigConfig"),
     (True, "SensorRigConfig"), (None, "SensorRigConfig")],
)  # fmt: skip
def test_a_bad_cameras_value_is_refused_where_the_rig_is_made(cameras, match):
    with pytest.raises(ValueError, match=match):
        SensorRigConfig.of(cameras)
    with pytest.raises(ValueError, match=match):
        EnvConfig(cameras=cameras)


def test_the_reward_takes_every_weight_from_the_config_by_name():
    names = [f.name for f in dataclasses.fields(ReachReward) if f.name != "dense"]
    assert set(names) <= {f.name for f in dataclasses.fields(EnvConfig)}
    changed = {n: 0.01 * (i + 1) for i, n in enumerate(names)}  # each its own value (tolerance <= 0.1)
    reward = ReachReward.from_config(EnvConfig(reward_type="sparse", **changed))
    assert not reward.dense and all(getattr(reward, n) == v for n, v in changed.items())
    assert ReachReward.from_config(EnvConfig()).dense


def test_the_default_target_source_is_decided_in_one_function(tmp_path):
    shipped = os.path.exists(shipped_weights_path())
    assert default_target_source(None) == ("perception" if shipped else "oracle")
    assert default_target_source(str(tmp_path / "run" / "best.pt")) == "perception"
    assert default_target_source("ground_truth") == "perception"
    from safflower_env.env import _resolve_config

    if shipped:
        cfg = _resolve_config(None, None, {"weights": None})
    else:
        with pytest.warns(UserWarning, match="target_source='oracle'"):
            cfg = _resolve_config(None, None, {"weights": None})
    assert cfg.target_source == default_target_source(None)
    assert _resolve_config(None, None, {"weights": "ground_truth"}).target_source == "perception"


def test_every_config_field_has_one_home_in_the_resolved_parts():
    from safflower_env.env_parts import ENV_LEVEL_FIELDS, ControlParts, EnvParts, SensingParts

    control = {f.name for f in dataclasses.fields(ControlParts)} - {"ik"}
    sensing = {f.name for f in dataclasses.fields(SensingParts)} - {"rig"}
    homes = [control, sensing, set(ENV_LEVEL_FIELDS), {"plant"}]
    assert sum(len(h) for h in homes) == len(set().union(*homes))  # no field in two parts
    assert set().union(*homes) == {f.name for f in dataclasses.fields(EnvConfig)}
    cfg = EnvConfig(cameras="rig3_wrist", frame_skip=4, control_hz=25.0, ik_damping=0.2, plant="field")
    parts = EnvParts.of(cfg)
    assert parts.rig == SensorRigConfig.preset("rig3_wrist") and parts.sensing.cameras == "rig3_wrist"
    assert parts.control.ik.damping == 0.2 and parts.control.physics_timestep_s == 1.0 / 100.0
    assert all(getattr(parts.control, n) == getattr(cfg, n) for n in control)
    assert all(getattr(parts.sensing, n) == getattr(cfg, n) for n in sensing)
    from safflower_env.plant import PRESETS

    assert parts.plant == PRESETS["field"]


def test_the_env_hands_its_parts_to_the_bank_and_the_task():
    import gymnasium as gym

    kw = {"target_source": "oracle", "plant_bank_size": 1, "frame_skip": 8, "ik_damping": 0.1}
    env = gym.make("SafflowerPick-v0", **kw)
    u = env.unwrapped
    try:
        entry = u.bank_entry(0)
        assert u.task.parts is u.parts and u.parts.config is u.config
        assert entry.model.opt.timestep == u.parts.control.physics_timestep_s == u.physics_timestep
        assert entry.arm.ctrl.config == u.parts.control.ik and entry.arm.ctrl.config.damping == 0.1
    finally:
        env.close()
