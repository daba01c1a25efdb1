"""SafflowerPick-v1 / SafflowerHarvest-v1 against v0, -v2 against v1 and -v3 against v2: the registrations,
and the stated tolerances between the versions' defaults on what the reward and info report (contacts per
organ, damage, the scripted agents' results) on a few plants.

Tolerances (v1 = v0 with `plant_contact="sensed"` and `fruit_ball_collider="sphere"`,
`safflower_env.registration.VERSION_DEFAULTS`), per
scripted-picker episode on the same seed: the same success, episode length within 2 steps, the steps with an
arm contact per organ within 2 (and at most 20 % of v0's), the contact points per organ summed over the
episode within 25 % + 3, the same filament-damage outcome (whether any filament was touched, the target's own
florets included), the final TCP-target distance within 1.5 mm. Per scripted-harvester episode: the same heads
cut in the same order, damaged heads within 1, the same false and empty cuts. Measured when v1 was made
(12 reach episodes on 4 plants): every episode identical in success and length, and in contact steps per
organ but for the fruit balls in two episodes (10 and 9 steps against 8); final distances within 0.7 mm.

Tolerances of v2 (v1 with `controller="site"`: another control law, so looser in the path than v0-v1), per
scripted-picker episode on the same seed: the same success and filament-damage outcome, the episode at most
2 steps shorter and 4 steps longer, the steps with an arm contact per organ within max(3, 25 % of v1's), the
final TCP-target distance within 2.5 mm; per scripted-harvester episode: the same heads cut in the same
order, damaged heads within 1, the same false and empty cuts, the episode's steps within 5 % of v1's.
Measured when v2 was made (16 reach episodes on 4 plants): the same success (16 of 16) and damage in every
episode, lengths -2 to +3 steps (mostly longer: the Cartesian spring settles more softly than the IK),
contact steps per organ within 3 (fruit balls 13 against 10 in one episode), final distances 0.5-2.2 mm
closer; the harvester (4 episodes on 2 plants) cut the same heads in the same order, no damage, no false or
empty cut, in 4 steps fewer to 2 more.

Tolerances of v3 (v2 with `frame_skip=3`: three physics substeps of 1/60 s per control step instead of
five of 0.01 s), per scripted-picker episode on the same seed: the same plant and head, success and
filament-damage outcome, the episode within 3 steps, the steps with an arm contact per organ within
max(3, 25 % of v2's), the final TCP-target distance within 2 mm; per scripted-harvester episode: the same
heads cut in the same order, damaged heads within 1, the same false and empty cuts, the episode's steps
within 5 % of v2's. Measured on these tests' episodes when v3 was made (8 reach episodes on 4 plants): the
same success (8 of 8) and damage in every episode, lengths 0 to +2 steps, contact steps per organ within 1,
final distances -0.2 to +1.3 mm from v2's (at most 2.4 mm); the harvester (3 episodes on 2 plants) cut the
same heads in the same order, no damage, no false or empty cut, in 1.5-3.4 % more steps.
"""

from __future__ import annotations

import safflower_env  # noqa: F401  (first: registers the envs and selects headless EGL before mujoco loads)

# isort: split
import gymnasium as gym
import pytest

from agents.demo import harvest_episode
from agents.scripted import ScriptedHarvester, ScriptedPicker
from safflower_env.env_config import EnvConfig
from safflower_env.registration import (
    ENV_IDS,
    LATEST_VERSION,
    MAX_STEPS,
    TASK_ENV_IDS,
    VERSION_DEFAULTS,
    env_id,
    task_and_version,
)
from safflower_env.scene.config import MAX_TIMESTEP_S, SceneConfig
from safflower_env.tasks.reach import ORGANS

REACH_SEEDS = tuple(range(8))
HARVEST_SEEDS = (0, 1, 2)


def test_every_version_is_registered_with_its_defaults_and_time_limit():
    assert TASK_ENV_IDS == ENV_IDS["v0"] == {"reach": "SafflowerPick-v0", "harvest": "SafflowerHarvest-v0"}
    assert ENV_IDS["v1"] == {"reach": "SafflowerPick-v1", "harvest": "SafflowerHarvest-v1"}
    assert ENV_IDS["v2"] == {"reach": "SafflowerPick-v2", "harvest": "SafflowerHarvest-v2"}
    assert ENV_IDS["v3"] == {"reach": "SafflowerPick-v3", "harvest": "SafflowerHarvest-v3"}
    assert LATEST_VERSION == "v3"
    # Each version is the one before it with some defaults changed (none taken back).
    assert dict(VERSION_DEFAULTS["v2"]) == dict(VERSION_DEFAULTS["v1"], controller="site")
    assert dict(VERSION_DEFAULTS["v3"]) == dict(VERSION_DEFAULTS["v2"], frame_skip=3)
    for version, ids in ENV_IDS.items():
        for task, id_ in ids.items():
            spec = gym.spec(id_)
            assert env_id(task, version) == id_
            assert spec.max_episode_steps == MAX_STEPS[task]
            want = dict(VERSION_DEFAULTS[version], **({} if task == "reach" else {"task": task}))
            assert spec.kwargs == want
    assert dict(VERSION_DEFAULTS["v0"]) == {}
    for bad, match in ((("reach", "v4"), "version"), (("pick", "v1"), "task")):
        with pytest.raises(ValueError, match=match):
            env_id(*bad)
    for version, ids in ENV_IDS.items():
        for task, id_ in ids.items():
            assert task_and_version(id_) == (task, version)
    with pytest.raises(ValueError, match="not a SafflowerPick env id"):
        task_and_version("Pusher-v5")
    with pytest.raises(ValueError, match="fruit_ball_collider"):
        EnvConfig(fruit_ball_collider="box")


def test_v1_defaults_apply_and_arguments_still_win():
    v0 = gym.make("SafflowerPick-v0", target_source="oracle", plant_bank_size=1)
    v1 = gym.make("SafflowerPick-v1", target_source="oracle", plant_bank_size=1)
    mine = gym.make("SafflowerPick-v1", target_source="oracle", plant_bank_size=1, plant_contact="compliant")
    try:
        assert v0.unwrapped.config.plant_contact == "compliant"  # v0's defaults are EnvConfig's, unchanged
        assert v1.unwrapped.config.plant_contact == "sensed"
        assert v1.unwrapped.config.fruit_ball_collider == "sphere"
        assert v0.unwrapped.config.fruit_ball_collider == "ellipsoid"
        assert mine.unwrapped.config.plant_contact == "compliant"
        assert mine.unwrapped.config.replace(fruit_ball_collider="ellipsoid") == v0.unwrapped.config
        harvest = gym.make("SafflowerHarvest-v1", target_source="oracle", plant_bank_size=1)
        assert harvest.unwrapped.task.name == "harvest" and harvest.unwrapped.config.plant_contact == "sensed"
        harvest.close()
        v2 = gym.make("SafflowerHarvest-v2", target_source="oracle", plant_bank_size=1)
        assert v2.unwrapped.task.name == "harvest" and v2.unwrapped.config.controller == "site"
        assert v2.unwrapped.config.replace(controller="ik") == harvest.unwrapped.config
        ik = gym.make("SafflowerPick-v2", controller="ik", plant_bank_size=1)
        assert ik.unwrapped.config.controller == "ik"  # an argument still wins
        v2.close()
        ik.close()
    finally:
        for env in (v0, v1, mine):
            env.close()


def _reach_episode(env, picker, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    picker.reset(obs, info)
    steps = dict.fromkeys(ORGANS, 0)
    points = dict.fromkeys(ORGANS, 0)
    n, done = 0, False
    while not done:
        obs, _, term, trunc, info = env.step(picker(obs))
        n += 1
        for k, v in info["contacts"].items():
            steps[k] += v > 0
            points[k] += v
        done = term or trunc
    return {
        "success": bool(info["is_success"]),
        "length": n,
        "steps": steps,
        "points": points,
        "damage": points["filament"] > 0,
        "distance": info["distance"],
        "bank_index": info["bank_index"],
        "head": info["head"],
    }


@pytest.fixture(scope="module")
def reach_rows():
    rows = {}
    for version in ("v0", "v1", "v2", "v3"):
        env = gym.make(env_id("reach", version), target_source="oracle", plant_bank_size=4)
        picker = ScriptedPicker.from_env(env)
        rows[version] = [_reach_episode(env, picker, s) for s in REACH_SEEDS]
        env.close()
    return rows


def test_scripted_reach_episodes_agree_within_the_stated_tolerances(reach_rows):
    a_rows, b_rows = reach_rows["v0"], reach_rows["v1"]
    assert len({(r["bank_index"], r["head"]) for r in a_rows}) >= 4  # a few plants and heads
    assert sum(r["success"] for r in a_rows) >= len(a_rows) - 1  # the scripted picker works on v0 ...
    assert any(sum(r["steps"].values()) for r in a_rows)  # ... and touches the plant
    for a, b in zip(a_rows, b_rows):
        assert (a["bank_index"], a["head"]) == (b["bank_index"], b["head"])  # the same episode
        assert b["success"] == a["success"]
        assert abs(b["length"] - a["length"]) <= 2
        for organ in ORGANS:
            sa, sb = a["steps"][organ], b["steps"][organ]
            assert abs(sb - sa) <= max(2, 0.2 * sa), (organ, a, b)
            pa, pb = a["points"][organ], b["points"][organ]
            assert abs(pb - pa) <= 0.25 * pa + 3, (organ, a, b)
        assert b["damage"] == a["damage"]
        assert abs(b["distance"] - a["distance"]) <= 1.5e-3


@pytest.fixture(scope="module")
def harvest_rows():
    rows = {}
    for version in ("v0", "v1", "v2", "v3"):
        env = gym.make(env_id("harvest", version), target_source="oracle", plant_bank_size=2)
        rows[version] = [harvest_episode(env, ScriptedHarvester.from_env(env), seed=s) for s in HARVEST_SEEDS]
        env.close()
    return rows


def test_scripted_harvest_cuts_the_same_heads_in_both_versions(harvest_rows):
    a_rows, b_rows = harvest_rows["v0"], harvest_rows["v1"]
    assert sum(r["heads_harvested"] for r in a_rows) >= len(a_rows)
    for a, b in zip(a_rows, b_rows):
        assert b["bank_index"] == a["bank_index"]
        assert b["heads_harvested"] == a["heads_harvested"]
        assert [c["harvested"] for c in b["cut_log"]] == [c["harvested"] for c in a["cut_log"]]
        assert abs(b["damaged_heads"] - a["damaged_heads"]) <= 1
        assert (b["false_cuts"], b["empty_cuts"]) == (a["false_cuts"], a["empty_cuts"])


def test_v2_scripted_reach_episodes_agree_with_v1_within_the_stated_tolerances(reach_rows):
    a_rows, b_rows = reach_rows["v1"], reach_rows["v2"]
    assert all(r["success"] for r in b_rows)  # the scripted picker works with the site servos
    assert any(r["damage"] for r in a_rows) and not all(r["damage"] for r in a_rows)  # both outcomes tested
    _assert_close_reach(a_rows, b_rows, lengths=(-2, 4), distance_m=2.5e-3)


def _assert_close_reach(
    a_rows: list[dict], b_rows: list[dict], lengths: tuple[int, int], distance_m: float
) -> None:
    """Per episode of the later version: the same plant and head, success and damage; its length minus the
    earlier one's within `lengths`; contact steps per organ within max(3, 25 %); final distance within
    `distance_m` metres of the earlier one's."""
    for a, b in zip(a_rows, b_rows):
        assert (a["bank_index"], a["head"]) == (b["bank_index"], b["head"])  # the same episode
        assert b["success"] == a["success"]
        assert b["damage"] == a["damage"]
        assert lengths[0] <= b["length"] - a["length"] <= lengths[1], (a, b)
        for organ in ORGANS:
            sa, sb = a["steps"][organ], b["steps"][organ]
            assert abs(sb - sa) <= max(3, 0.25 * sa), (organ, a, b)
        assert abs(b["distance"] - a["distance"]) <= distance_m


def _assert_same_cuts(a_rows: list[dict], b_rows: list[dict]) -> None:
    """The later version's harvester cuts the same heads in the same order, damaged heads within 1, the same
    false and empty cuts, its episodes within 5 % of the earlier version's steps."""
    assert sum(r["heads_harvested"] for r in b_rows) >= len(b_rows)
    for a, b in zip(a_rows, b_rows):
        assert b["bank_index"] == a["bank_index"]
        assert [c["harvested"] for c in b["cut_log"]] == [c["harvested"] for c in a["cut_log"]]
        assert abs(b["damaged_heads"] - a["damaged_heads"]) <= 1
        assert (b["false_cuts"], b["empty_cuts"]) == (a["false_cuts"], a["empty_cuts"])
        assert abs(b["steps"] - a["steps"]) <= 0.05 * a["steps"]


def test_v2_scripted_harvest_cuts_the_same_heads_as_v1(harvest_rows):
    _assert_same_cuts(harvest_rows["v1"], harvest_rows["v2"])


def test_v3_takes_the_coarse_timestep_only_with_sensed_contacts_and_the_site_servos():
    v2 = gym.make("SafflowerPick-v2", target_source="oracle", plant_bank_size=1)
    v3 = gym.make("SafflowerPick-v3", target_source="oracle", plant_bank_size=1)
    try:
        v3.reset(seed=0)
        u = v3.unwrapped
        assert u.config.frame_skip == 3 and u.config.replace(frame_skip=5) == v2.unwrapped.config
        assert u.physics_timestep == pytest.approx(1 / 60)
        assert u.bank_entry(0).model.opt.timestep == u.physics_timestep
    finally:
        v2.close()
        v3.close()
    # The compliant plant and the joint servos keep 0.01 s at most: a clear refusal, not a drifting physics.
    for kwargs in ({"plant_contact": "compliant"}, {"controller": "ik"}):
        with pytest.raises(ValueError, match="only with plant_contact='sensed' and controller='site'"):
            gym.make("SafflowerPick-v3", plant_bank_size=1, **kwargs)
    with pytest.raises(ValueError, match="physics timestep"):
        gym.make("SafflowerPick-v3", plant_bank_size=1, frame_skip=2)  # 0.025 s: above every bound
    assert SceneConfig(timestep_s=MAX_TIMESTEP_S).timestep_s == pytest.approx(1 / 60)  # the scene's bound
    with pytest.raises(ValueError, match="timestep_s"):
        SceneConfig(timestep_s=0.02)


def test_v3_scripted_reach_episodes_agree_with_v2_within_the_stated_tolerances(reach_rows):
    a_rows, b_rows = reach_rows["v2"], reach_rows["v3"]
    assert all(r["success"] for r in b_rows)
    _assert_close_reach(a_rows, b_rows, lengths=(-3, 3), distance_m=2e-3)


def test_v3_scripted_harvest_cuts_the_same_heads_as_v2(harvest_rows):
    _assert_same_cuts(harvest_rows["v2"], harvest_rows["v3"])
