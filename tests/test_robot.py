"""The robot is a value passed in: scene names, arm binding, state layout and env come from the instance."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from plant_fixtures import make_test_plant

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from safflower_env.arm import ArmBinding
from safflower_env.observation import ObsLayout
from safflower_env.robot import UR5E_CUTTER, RobotDescription
from safflower_env.scene import SceneConfig, build_scene
from safflower_env.sensors import SensorRigConfig

ROOT = Path(__file__).resolve().parents[1]
RENAMED = dataclasses.replace(UR5E_CUTTER, name="ur5e_cutter_b", prefix="armB/")
"""The same arm under another prefix: a second description, no edit anywhere else."""
ORACLE = {"target_source": "oracle", "plant_bank_size": 1, "noise": "off"}


def test_a_renamed_robot_names_every_arm_element_of_its_scene():
    rig = SensorRigConfig.preset("single_wrist")
    scene = build_scene(make_test_plant(), SceneConfig(rig=rig), RENAMED)
    names = RENAMED.names
    assert scene.robot is RENAMED and names.tcp_site == "armB/tcp" and names.joints[0] == "armB/shoulder_pan"
    m = scene.model
    for n in (*names.bodies, names.base_body, names.flange_body):
        scene.id("body", n)
    for g in names.cutter_geoms:
        scene.id("geom", g)
    assert scene.sensor_cameras[-1] == names.wrist_camera == "armB/wrist_cam"
    assert scene.tcp_site == scene.id("site", "armB/tcp") and scene.home_key == m.key("armB/home").id
    assert not any(m.body(b).name.startswith(UR5E_CUTTER.prefix) for b in range(m.nbody))
    with pytest.raises(KeyError):
        ArmBinding.bind(m, UR5E_CUTTER)  # the default's names are not in this scene
    arm = ArmBinding.bind(m, RENAMED)
    np.testing.assert_array_equal(arm.qadr, scene.arm_qpos_adr)
    np.testing.assert_array_equal(arm.act, scene.arm_actuators)
    assert arm.tcp_site == scene.tcp_site and arm.key_id == scene.home_key and arm.geoms.sum() > 10
    np.testing.assert_array_equal(arm.home_q, m.key_qpos[scene.home_key][scene.arm_qpos_adr])


def test_an_env_with_a_renamed_robot_steps_like_the_default():
    """Only names differ, so the episode is the same bit for bit; the env's parts all see the instance."""
    runs = []
    for robot in (UR5E_CUTTER, RENAMED):
        env = gym.make("SafflowerPick-v0", robot=robot, **ORACLE)
        u = env.unwrapped
        obs, _ = env.reset(seed=3)
        action = np.array([0.3, -0.2, 0.5], dtype=np.float32)
        steps = [env.step(action)[:2] for _ in range(3)]
        entry = u.bank_entry(0)
        assert u.robot is robot and u.task.robot is robot and entry.arm.robot is robot
        assert entry.scene.robot is robot and u.layout == ObsLayout.for_robot(robot)
        assert entry.model.site(entry.arm.tcp_site).name == robot.names.tcp_site
        runs.append((obs, steps))
        env.close()
    (obs0, steps0), (obs1, steps1) = runs
    np.testing.assert_array_equal(obs0, obs1)
    for (o0, r0), (o1, r1) in zip(steps0, steps1):
        np.testing.assert_array_equal(o0, o1)
        assert r0 == r1


def test_the_env_refuses_a_robot_that_is_not_a_description():
    with pytest.raises(ValueError, match="RobotDescription"):
        gym.make("SafflowerPick-v0", robot="ur5e", **ORACLE)


def test_a_description_with_another_joint_count_gives_its_state_layout():
    three = dataclasses.replace(
        UR5E_CUTTER, joints=UR5E_CUTTER.joints[:3], actuators=UR5E_CUTTER.actuators[:3]
    )
    assert ObsLayout.for_robot(three).size == 2 * 3 + 16
    with pytest.raises(ValueError, match="one position actuator per driven joint"):
        RobotDescription(joints=("a",), actuators=())


def _names_read(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names
    }


def test_ur5e_cutter_is_named_in_robot_py_and_the_env_default_only():
    """Every other module is handed a description (the env's `robot` keyword default is the one site)."""
    found = sorted(
        str(p.relative_to(ROOT))
        for pkg in ("safflower_env", "agents", "perception", "bench", "examples")
        for p in (ROOT / pkg).rglob("*.py")
        if "UR5E_CUTTER" in _names_read(p)
    )
    assert found == ["safflower_env/env.py", "safflower_env/robot.py"]
