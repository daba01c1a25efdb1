"""SafflowerHarvest-v0: detachable tufts, the cut rule, sequential targets, metrics, determinism."""

from __future__ import annotations

import ast
import pickle
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import safflower_env.tasks
from agents.demo import harvest_episode, harvest_summary
from agents.scripted import ScriptedHarvester
from safflower_env.bank import plant_config
from safflower_env.env import SafflowerPickEnv
from safflower_env.env_config import EnvConfig, make_plant
from safflower_env.observation import ObsLayout
from safflower_env.scene import SceneConfig, build_scene
from safflower_env.tasks import TASKS
from safflower_env.tasks.harvest import CUT_TERMS, HarvestConfig, evaluate_cut, vote_stages, voted_decayed


@pytest.fixture(scope="module")
def oracle_env():
    env = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=2)
    yield env
    env.close()


def test_tuft_is_held_until_released_then_falls():
    plant = make_plant(plant_config(EnvConfig()), np.random.default_rng(3))
    sc = build_scene(plant, SceneConfig(detachable_tufts=True, timestep_s=0.01))
    m, d = sc.model, sc.data
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY
    (plant_i, head), body = next(iter(sc.tuft_bodies.items()))
    start = d.xpos[body].copy()
    mujoco.mj_step(m, d, 100)
    assert np.linalg.norm(d.xpos[body] - start) < 1e-6  # welded and gravity-compensated: no sag
    sc.release_tuft(plant_i, head)
    mujoco.mj_step(m, d, 200)
    z = d.xpos[body][2]
    assert start[2] - z > 0.1 and z > -0.05  # fell, and came to rest on the pot or the floor
    sc.reset()
    sc.restore_tufts()
    assert np.linalg.norm(d.xpos[body] - start) < 1e-9 and d.eq_active[sc.tuft_welds[(plant_i, head)]]


def test_decayed_memory_votes_per_place_and_view():
    """The robot's stage memory: one vote per perception and place (the nearest remembered place within
    the radius, else a new one); "majority" calls a place decayed when flagged in at least half of the views
    that saw it, "any" when flagged once."""
    a, b, far = np.zeros(3), np.array([0.005, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])
    votes: list = []
    vote_stages(votes, [(a, True), (b, True), (far, False)], 0.015)  # a and b: one place, one vote
    assert [(v[1], v[2]) for v in votes] == [(1, 1), (0, 1)]
    np.testing.assert_array_equal(votes[0][0], a)  # a place keeps its first point
    assert [q.tolist() for q in voted_decayed(votes, "majority")] == [a.tolist()]
    vote_stages(votes, [(b, False), (far, False)], 0.015)
    assert [(v[1], v[2]) for v in votes] == [(1, 2), (0, 2)]
    assert len(voted_decayed(votes, "majority")) == 1  # 1 of 2: a tie stays decayed
    vote_stages(votes, [(a, False)], 0.015)
    assert voted_decayed(votes, "majority") == [] and len(voted_decayed(votes, "any")) == 1
    vote_stages(votes, [(np.array([0.02, 0, 0]), True)], 0.015)  # beyond the radius: a new place
    assert len(votes) == 3 and len(voted_decayed(votes, "majority")) == 1


def test_detachable_tufts_reject_wind():
    with pytest.raises(ValueError, match="wind"):
        SceneConfig(detachable_tufts=True, wind_joints=True)


def test_harvest_config_validation():
    with pytest.raises(ValueError, match="max_axis_angle_deg"):
        HarvestConfig(max_axis_angle_deg=95.0)
    with pytest.raises(ValueError, match="settle_steps"):
        HarvestConfig(settle_steps=2.5)
    for bad in (-0.001, 0.06, float("nan")):
        with pytest.raises(ValueError, match="recut_shift_m"):
            HarvestConfig(recut_shift_m=bad)
    with pytest.raises(ValueError, match="decayed_memory"):
        HarvestConfig(decayed_memory="vote")
    with pytest.raises(ValueError, match="either"):
        gym.make("SafflowerHarvest-v0", harvest=HarvestConfig(), settle_steps=3)
    with pytest.raises(ValueError, match="ee_delta"):
        gym.make("SafflowerHarvest-v0", control="joint_delta", target_source="oracle")


def test_the_memory_allows_one_recut_where_a_fresh_pick_moved(oracle_env):
    """A place cut at is ruled out within tried_radius_m, except one re-cut of a pick that moved at least
    recut_shift_m; a second cut there rules it out; recut_shift_m=None never re-cuts."""
    oracle_env.reset(seed=0)
    task = oracle_env.unwrapped.task
    h = task.harvest
    cut = np.array([0.1, 0.0, 0.6])
    task.tried = [cut]
    along = np.array([0.0, 0.0, 1.0])
    assert task._was_tried(cut)  # the same place: never again
    assert task._was_tried(cut + 0.5 * h.recut_shift_m * along)  # moved too little
    assert not task._was_tried(cut + 2.0 * h.recut_shift_m * along)  # a new estimate of the neck: one re-cut
    assert not task._was_tried(cut + 2.0 * h.tried_radius_m * along)  # another place altogether
    task.tried = [cut, cut + 2.0 * h.recut_shift_m * along]  # re-cut once: the place is done
    assert task._was_tried(cut + 4.0 * h.recut_shift_m * along)
    task.harvest = replace(h, recut_shift_m=None)
    try:
        task.tried = [cut]
        assert task._was_tried(cut + 2.0 * h.recut_shift_m * along)
        assert not task._was_tried(cut + 2.0 * h.tried_radius_m * along)
    finally:
        task.harvest = h


def test_cut_rule_at_the_neck_and_beside_it(oracle_env):
    """Blades on the true neck, aligned: the head comes off; 12 mm along the axis: it is only damaged."""
    u = oracle_env.unwrapped
    oracle_env.reset(seed=0)
    entry = u._entry
    cand = u.task.cand
    d = entry.data
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, cand.hold_quat)
    rot = rot.reshape(3, 3)
    flange = entry.model.body(u.robot.scoped(u.robot.flange_body)).id
    cfg = HarvestConfig()
    attached = {h.head for h in entry.true_heads}
    on_neck = evaluate_cut(entry, d, cand.point, rot, u.robot.cutter, cfg, attached, flange)
    assert on_neck.harvested == (cand.head,) and not on_neck.false_cut
    high = cand.point + 0.012 * rot[:, 1]  # into the tuft, above the neck
    above = evaluate_cut(entry, d, high, rot, u.robot.cutter, cfg, attached, flange)
    assert cand.head not in above.harvested and cand.head in above.damaged
    far = evaluate_cut(
        entry, d, cand.point + np.array([0.0, 0.0, 2.0]), rot, u.robot.cutter, cfg, attached, flange
    )
    assert far.empty and not far.false_cut


def test_action_space_and_bad_actions(oracle_env):
    assert oracle_env.action_space.shape == (4,)
    oracle_env.reset(seed=1)
    with pytest.raises(ValueError, match="shape"):
        oracle_env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="NaN"):
        oracle_env.step(np.array([0, 0, np.nan, 0], dtype=np.float32))


def test_scripted_harvest_cuts_heads_and_reward_terms_sum(oracle_env):
    harvester = ScriptedHarvester.from_env(oracle_env)
    obs, info = oracle_env.reset(seed=3)
    harvester.reset(obs, info)
    assert info["heads_harvested"] == 0 and info["harvestable_heads"] >= 1
    targets, done, cut_rewards = set(), False, []
    while not done:
        targets.add(tuple(np.round(oracle_env.unwrapped.task.target, 6)))
        obs, reward, term, trunc, info = oracle_env.step(harvester(obs, info))
        terms = info["reward_terms"]
        assert set(CUT_TERMS) <= set(terms)
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
        if info["cut"] is not None:
            cut_rewards.append(terms["harvest"])
        done = term or trunc
    assert term and info["harvest_done"]
    assert info["heads_harvested"] >= 1 and len(targets) >= 2  # sequential targets
    bonus = oracle_env.unwrapped.task.harvest.harvest_bonus
    assert sum(cut_rewards) == pytest.approx(bonus * info["heads_harvested"])
    # The cut tufts left the plant: they lie well below their heads now.
    entry = oracle_env.unwrapped._entry
    for hid in oracle_env.unwrapped.task.harvested:
        body = entry.scene.tuft_bodies[(0, hid)]
        site = entry.scene.head_sites[(0, hid)]
        assert entry.data.xpos[body][2] < entry.data.site_xpos[site][2] - 0.05


def test_harvest_is_deterministic_on_a_used_env(oracle_env):
    harvester = ScriptedHarvester.from_env(oracle_env)
    a = harvest_episode(oracle_env, harvester, seed=11)
    harvest_episode(oracle_env, harvester, seed=12)
    b = harvest_episode(oracle_env, harvester, seed=11)
    assert a == b
    fresh = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=2)
    try:
        c = harvest_episode(fresh, ScriptedHarvester.from_env(fresh), seed=11)
    finally:
        fresh.close()
    assert c == a
    s = harvest_summary([a, b])
    assert s["harvestable_heads"] == 2 * a["harvestable_heads"]
    assert 0.0 <= s["harvest_rate"] <= 1.0


def test_sensed_plant_contact_harvests_the_same_heads(oracle_env):
    """plant_contact="sensed" (the plant yields freely, contacts found once per step): the scripted
    harvester cuts the same heads of the same plants as with the compliant default, and the falling tufts
    still land (they keep their floor and pot contacts)."""
    kw = dict(target_source="oracle", plant_bank_size=2, plant_contact="sensed")
    sensed = gym.make("SafflowerHarvest-v0", **kw)
    try:
        for seed in (0, 1):
            a = harvest_episode(oracle_env, ScriptedHarvester.from_env(oracle_env), seed=seed)
            b = harvest_episode(sensed, ScriptedHarvester.from_env(sensed), seed=seed)
            assert b["heads_harvested"] == a["heads_harvested"] >= 1
            assert [c["harvested"] for c in b["cut_log"]] == [c["harvested"] for c in a["cut_log"]]
            assert b["damaged_heads"] <= a["damaged_heads"] + 1
        entry = sensed.unwrapped._entry
        m, d = entry.model, entry.data
        for hid in sensed.unwrapped.task.harvested:  # cut tufts rest on the pot or the floor, not below it
            geoms = m.geom_bodyid == entry.scene.tuft_bodies[(0, hid)]
            low = float(d.geom_xpos[geoms, 2].min())
            assert -0.005 < low < d.site_xpos[entry.scene.head_sites[(0, hid)]][2] - 0.05
    finally:
        sensed.close()


def test_goal_mode_compute_reward_matches_step():
    env = gym.make("SafflowerHarvest-v0", target_source="oracle", obs_mode="goal", plant_bank_size=1)
    try:
        harvester = ScriptedHarvester.from_env(env)
        obs, info = env.reset(seed=5)
        harvester.reset(obs, info)
        for _ in range(80):
            obs, reward, term, trunc, info = env.step(harvester(obs["observation"], info))
            again = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            assert again == reward
            if term or trunc:
                break
    finally:
        env.close()


def test_env_checker_passes():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=1)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check(env.unwrapped, warn=True)
    finally:
        env.close()


@pytest.mark.slow
def test_perception_harvest_end_to_end():
    env = gym.make("SafflowerHarvest-v0", target_source="perception", plant_bank_size=2)
    try:
        row = harvest_episode(env, ScriptedHarvester.from_env(env), seed=0)
    finally:
        env.close()
    assert row["heads_harvested"] >= 1


def test_curriculum_wrapper_keeps_the_cut_terms():
    from safflower_env.wrappers import SuccessRadiusCurriculum

    env = SuccessRadiusCurriculum(
        gym.make("SafflowerHarvest-v0", target_source="oracle", obs_mode="goal", reward_type="sparse",
                 plant_bank_size=1)
    )  # fmt: skip
    try:
        harvester = ScriptedHarvester.from_env(env)
        obs, info = env.reset(seed=2)
        harvester.reset(obs, info)
        seen_cut = False
        for _ in range(120):
            obs, reward, term, trunc, info = env.step(harvester(obs, info))
            assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
            if info["cut"] is not None and info["cut"]["harvested"]:
                seen_cut = True
                assert reward >= 0.0  # -(d > radius) + 1 for the head: the cut term is in the reward
            if term or trunc:
                break
        assert seen_cut
    finally:
        env.close()


# ----------------------------------------------------------------------------- one loop, tasks as hooks
def test_harvest_is_a_registration_of_the_one_env_class():
    from safflower_env.harvest_env import SafflowerHarvestEnv

    spec, reach = gym.spec("SafflowerHarvest-v0"), gym.spec("SafflowerPick-v0")
    assert spec.entry_point == reach.entry_point and spec.kwargs == {"task": "harvest"}
    env = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=1, settle_steps=5)
    u = env.unwrapped
    assert type(u) is SafflowerPickEnv and type(u.task) is TASKS["harvest"]
    assert u.task.harvest == HarvestConfig(settle_steps=5) and u.config.cameras == "single_wrist"
    assert u.action_space.shape == (4,) and u.observation_space.shape == (36,)
    for name in ("step", "reset"):  # the alias has no loop of its own
        assert getattr(SafflowerHarvestEnv, name) is getattr(SafflowerPickEnv, name)
    cfg = HarvestConfig(settle_steps=7)
    other = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=1, harvest=cfg)
    assert other.unwrapped.task.harvest is cfg
    clone = pickle.loads(pickle.dumps(u))  # EzPickle replays the keyword arguments once
    assert type(clone.task) is TASKS["harvest"] and clone.task.harvest == u.task.harvest
    a, _ = env.reset(seed=4)
    b, _ = clone.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="task='prune' is invalid; valid values: 'reach', 'harvest'"):
        gym.make("SafflowerPick-v0", task="prune")
    with pytest.raises(ValueError, match="unknown SafflowerPick argument.*settle_steps"):
        gym.make("SafflowerPick-v0", settle_steps=5)
    with pytest.raises(ValueError, match="give a HarvestConfig"):
        gym.make("SafflowerHarvest-v0", harvest={"settle_steps": 5})
    for e in (env, other, clone):
        e.close()


_TYPED = {"config", "robot", "sensors", "rng", "entry", "context", "data"}


def test_tasks_never_take_the_env_and_type_what_they_get():
    """Nothing in `safflower_env/tasks/` takes the env; the context and per-call arguments are typed."""
    folder = Path(safflower_env.tasks.__file__).parent
    files = sorted(folder.glob("*.py"))
    assert len(files) >= 4
    for path in files:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for arg in [*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs]:
                assert arg.arg != "env", f"{path.name}: {node.name} takes the env"
                if arg.arg in _TYPED:
                    hint = "" if arg.annotation is None else ast.unparse(arg.annotation)
                    assert hint not in ("", "Any"), f"{path.name}: {node.name}({arg.arg}: {hint or '?'})"


def test_cutter_state_terms_are_the_target_and_axis_in_the_tcp_frame():
    """The 8 harvest entries after the 28 reach entries: target in the TCP frame in action steps, the axis in
    the TCP frame, `awaiting` from a cut at the target until the next target is set, and `closed`."""
    env = gym.make("SafflowerHarvest-v0", target_source="oracle", plant_bank_size=1, settle_steps=4)
    u = env.unwrapped
    lay = u.layout
    assert lay.reach_size == 28 and lay.size == 36
    terms = (lay.term("target_in_tcp"), lay.term("axis_in_tcp"), lay.term("awaiting"), lay.term("closed"))
    assert terms == (slice(28, 31), slice(31, 34), slice(34, 35), slice(35, 36))
    hi = u.observation_space.high
    assert hi[:28].tolist() == ObsLayout(6).bounds().tolist()  # the reach entries' bounds
    assert hi[28:].tolist() == [10.0] * 3 + [1.0] * 5
    harvester = ScriptedHarvester.from_env(env)
    obs, info = env.reset(seed=3)
    harvester.reset(obs, info)
    step = u.config.max_ee_step_m
    seen_awaiting, cleared, prev = 0, 0, obs
    for _ in range(200):
        entry = u._entry
        rot = entry.data.site_xmat[entry.arm.tcp_site].reshape(3, 3)
        tcp = entry.data.site_xpos[entry.arm.tcp_site]
        want = np.clip(rot.T @ (u.task.target - tcp) / step, -10, 10)
        np.testing.assert_allclose(obs[28:31], want, atol=1e-12)
        np.testing.assert_allclose(obs[31:34], rot.T @ obs[22:25], atol=1e-12)
        assert abs(np.linalg.norm(obs[31:34]) - 1.0) < 1e-9 and obs[34] in (0.0, 1.0)
        target_moved = not np.array_equal(obs[19:22], prev[19:22])
        if prev[34] == 1.0 and obs[34] == 0.0:
            assert target_moved or info["harvest_done"]  # cleared when the next target is set
            cleared += 1
        if obs[34] == 1.0 and prev[34] == 0.0:
            assert info["cut"] is not None  # set by the step's cut at the target
            seen_awaiting += 1
        prev = obs
        obs, reward, term, trunc, info = env.step(harvester(obs, info))
        if term or trunc:
            break
    assert seen_awaiting >= 1 and cleared >= 1
    env.close()
