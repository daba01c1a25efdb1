"""The MuJoCo-native TCP controller (`controller="site"`, `safflower_env.control_site`; the default of
`SafflowerPick-v2`): the config checks, the default scenes untouched, the servos switched on the same bank,
holding, tracking and determinism. The scripted picker's and harvester's results with it against the IK are
the v1-v2 tolerances of `tests/test_env_versions.py` (v2 is v1 with `controller="site"`).
"""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the envs and selects headless EGL before mujoco loads)

# isort: split
import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safflower_env.control_site import TCP_REF_SITE, TCP_SERVO_GROUP, SiteController
from safflower_env.env_config import EnvConfig
from safflower_env.registration import env_id


def _make(controller: str = "site", task: str = "reach", bank: int = 1, **kw):
    return gym.make(
        env_id(task, "v1"), target_source="oracle", plant_bank_size=bank, controller=controller, **kw
    )


def test_controller_config_is_checked():
    assert EnvConfig().controller == "ik"
    with pytest.raises(ValueError, match="controller"):
        EnvConfig(controller="mocap")
    with pytest.raises(ValueError, match="ee_delta"):
        EnvConfig(controller="site", control="joint_delta")


def test_default_scenes_have_no_site_servos_and_site_scenes_the_same_bank():
    ik, site = _make("ik"), _make("site")
    try:
        a, b = ik.unwrapped.bank_entry(0), site.unwrapped.bank_entry(0)
        assert a.model.nu == 6 and a.site_control is None
        assert mujoco.mj_name2id(a.model, mujoco.mjtObj.mjOBJ_SITE, TCP_REF_SITE) == -1
        assert a.model.opt.disableactuator == 0
        # The same plant, heads and reachable targets (the bank's checks ran on the joint servos).
        assert [c.head for c in a.candidates] == [c.head for c in b.candidates]
        for ca, cb in zip(a.candidates, b.candidates):
            np.testing.assert_array_equal(ca.point, cb.point)
            np.testing.assert_array_equal(ca.hold_quat, cb.hold_quat)
        # Switched: the joint servos' group off, the TCP servos' on.
        assert b.model.nu == 12
        assert b.model.opt.disableactuator & 1 and not b.model.opt.disableactuator & (1 << TCP_SERVO_GROUP)
        assert b.model.actuator_group[b.site_control.act].tolist() == [TCP_SERVO_GROUP] * 6
        assert set(b.model.actuator_trntype[b.site_control.act].tolist()) == {int(mujoco.mjtTrn.mjTRN_SITE)}
        with pytest.raises(ValueError, match="tcp_ref_site"):
            SiteController(a.model)
    finally:
        ik.close()
        site.close()


@pytest.mark.parametrize("frame_skip", [5, 3])  # 3: SafflowerPick-v3's substeps of 1/60 s
def test_site_servos_hold_the_pose_track_commands_and_are_deterministic(frame_skip):
    env = _make(terminate_on_success=False, frame_skip=frame_skip)
    try:
        runs = []
        for _ in range(2):
            obs, info = env.reset(seed=3)
            u = env.unwrapped
            hold = np.array(info["tool_quat"])
            trace = [obs]
            for _ in range(30):
                obs, *_ = env.step(np.zeros(3, np.float32))
                trace.append(obs)
            assert np.linalg.norm(obs[12:15] - u._p_des) < 1e-4  # at rest on the setpoint
            assert 2 * np.arccos(min(1.0, abs(float(obs[15:19] @ hold)))) < 1e-3  # the held orientation
            start = obs[12:15].copy()
            for _ in range(5):
                obs, *_ = env.step(np.array([0.0, 0.0, 1.0], np.float32))
                trace.append(obs)
            moved = obs[12:15] - start
            step = u.config.max_ee_step_m
            assert 3.5 * step < moved[2] <= 5 * step and np.abs(moved[:2]).max() < 0.005
            runs.append(np.array(trace))
        np.testing.assert_array_equal(runs[0], runs[1])
    finally:
        env.close()
