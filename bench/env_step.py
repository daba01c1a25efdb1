"""Benchmark SafflowerPick-v0 ... -v3: step and init rates next to Gymnasium's Pusher-v5 (random actions,
presampled actions, and the scripted picker's recorded motion replayed; v2 is v1 with `controller="site"`,
MuJoCo's TCP site servos in place of the Python IK; v3 is v2 at three physics substeps of 1/60 s per control
step), the raw physics limit, whole episodes with their resets
(perception targets fresh and cached, oracle targets; v0 ... v3), the reset time per stage (oracle and
perception), head reachability, and random / straight-line baselines.

    python bench/env_step.py [--json OUT [--force]] [--duration 3] [--rounds 3] [--bank 4] [--episodes 20]
        [--step-only]

Prints one JSON object (and writes it to OUT). Step rates come from Gymnasium's `benchmark_step` (which
samples actions and resets inside the timed loop) with the env made by `gym.make`, so both envs pay the same
wrappers; Pusher and SafflowerPick alternate for `--rounds` rounds and the medians are compared. The raw
physics limit is `mj_step(model, data, nstep=frame_skip)` on the same compiled scene, in control steps per
second. The perception reset runs with the shipped weights when they exist, else with an untrained PointSafNet
of the same architecture (timing only; its targets fall back to the oracle).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import safflower_env  # noqa: E402,F401  (registers the env, headless GL before mujoco loads)

# isort: split
import gymnasium as gym
import mujoco
from gymnasium.utils.performance import benchmark_init, benchmark_step

from safflower_env.env import shipped_weights_path
from safflower_env.registration import ENV_ID, ENV_ID_V1, ENV_ID_V2, ENV_ID_V3, env_id

CACHE_SLOTS = 4
"""`perception_cache` of the cached-perception episode rows."""


def _stats(values: list[float], scale: float = 1e3) -> dict[str, float]:
    """Median / p90 / mean of `values` times `scale` (ms for seconds by default)."""
    arr = np.asarray(values, dtype=np.float64) * scale
    return {
        "median": round(float(np.median(arr)), 3),
        "p90": round(float(np.percentile(arr, 90)), 3),
        "mean": round(float(arr.mean()), 3),
        "n": int(arr.size),
    }


def raw_physics_rate(model: mujoco.MjModel, key: int, frame_skip: int, duration: float) -> float:
    """Control steps per second of bare `mj_step(nstep=frame_skip)` with the arm holding its home pose."""
    data = mujoco.MjData(model)
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < duration:
        for _ in range(100):
            mujoco.mj_step(model, data, nstep=frame_skip)
        steps += 100
    return steps / (time.perf_counter() - t0)


def presampled_rate(env: gym.Env, duration: float, seed: int) -> float:
    """Like `benchmark_step` but with actions sampled before timing (the env's own cost only)."""
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(256)]
    env.reset(seed=seed)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < duration:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        steps += len(actions)
    return steps / (time.perf_counter() - t0)


def record_scripted(env: gym.Env, episodes: int, seed: int = 0) -> list[tuple[int, list[np.ndarray]]]:
    """(reset seed, actions) of `episodes` scripted-picker episodes (the policy's motion across the
    workspace, replayed by `replay_rate` so that the policy's own cost is not timed)."""
    from agents.scripted import ScriptedPicker

    picker = ScriptedPicker.from_env(env)
    out = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        picker.reset(obs, info)
        actions, done = [], False
        while not done:
            a = picker(obs)
            actions.append(a)
            obs, _, term, trunc, _ = env.step(a)
            done = term or trunc
        out.append((seed + i, actions))
    return out


def replay_rate(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], duration: float) -> float:
    """Steps per second of `env.step` alone (resets untimed) replaying recorded (seed, actions) episodes."""
    steps, busy = 0, 0.0
    while busy < duration:
        for seed, actions in episodes:
            env.reset(seed=seed)
            t0 = time.perf_counter()
            for a in actions:
                env.step(a)
            busy += time.perf_counter() - t0
            steps += len(actions)
    return steps / busy


def _bank_models(env: gym.Env) -> list[mujoco.MjModel]:
    return [env.unwrapped.bank_entry(i).model for i in range(env.unwrapped.config.plant_bank_size)]


def contacts_off_rate(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], duration: float) -> float:
    """`replay_rate` with `mjDSBL_CONTACT` set on every bank scene (restored after): the headroom that
    collision detection and contact solving take under the policy's motion (a measurement only)."""
    models = _bank_models(env)
    flag = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    saved = [m.opt.disableflags for m in models]
    try:
        for m in models:
            m.opt.disableflags |= flag
        return replay_rate(env, episodes, duration)
    finally:
        for m, f in zip(models, saved):
            m.opt.disableflags = f


def no_plant_collision_rate(
    env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], duration: float
) -> float:
    """`replay_rate` under the physics masks of `plant_contact="sensed"` (`SensingMasks`: no arm-plant pair
    enters collision detection, the plant's colliders leave the broadphase) and no sensing pass (restored
    after); the arm still meets the floor and the pot. The ceiling of any plant collision model: a scene
    whose plant costs nothing in collision detection (not a valid task: the contact terms of the reward
    read zero)."""
    from safflower_env.scene.builder import SensingMasks

    models = _bank_models(env)
    saved = [
        tuple(a.copy() for a in (m.geom_contype, m.geom_conaffinity, m.body_contype, m.body_conaffinity))
        for m in models
    ]
    try:
        for m in models:
            SensingMasks.install(m)
        return replay_rate(env, episodes, duration)
    finally:
        for m, masks in zip(models, saved):
            SensingMasks.apply(m, masks)


def analytic_colliders_rate(
    env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], duration: float
) -> float:
    """`replay_rate` on bank scenes whose collision geometry MuJoCo collides in closed form (restored after):
    every ellipsoid and colliding cylinder (plant organs, the cutter) made a box of the same half-extents,
    with the midphase on. Another physics (the episodes were recorded on the real one): an estimate of what
    cheaper colliders could win, not an env."""
    models = _bank_models(env)
    ell, cyl, box = (int(t) for t in (mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_CYLINDER,
                                      mujoco.mjtGeom.mjGEOM_BOX))  # fmt: skip
    saved = [
        (m.opt.disableflags, m.geom_type.copy(), m.geom_size.copy(), m.geom_rbound.copy()) for m in models
    ]
    try:
        for m in models:
            m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
            c = (m.geom_type == cyl) & (m.geom_contype != 0)
            m.geom_size[c] = np.column_stack([m.geom_size[c, 0], m.geom_size[c, 0], m.geom_size[c, 1]])
            sel = c | (m.geom_type == ell)
            m.geom_type[sel] = box
            m.geom_rbound[sel] = np.linalg.norm(m.geom_size[sel], axis=1)
        return replay_rate(env, episodes, duration)
    finally:
        for m, (f, t, size, rb) in zip(models, saved):
            m.opt.disableflags, m.geom_type[:], m.geom_size[:], m.geom_rbound[:] = f, t, size, rb


def sensing_pass_us(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], repeats: int = 7) -> dict:
    """The `plant_contact="sensed"` collision pass (`Scene.sense_contacts`) at the poses of `episodes`, in
    microseconds (min over `repeats` interleaved sweeps of the mean): as `env` builds it (the bench passes
    v1 with v0's fruit-ball ellipsoids), and on copies of each sensing model with cheaper plant colliders:
    the fruit balls' near-spherical ellipsoids made spheres of the same volume (v1's colliders), and every
    ellipsoid (tufts and leaves too) made a sphere of its largest radius (another plant geometry, not
    taken); with the contact points and contact steps per organ each finds."""
    import copy

    from safflower_env.labels import CLASS_NAMES, FRUIT_BALL

    u = env.unwrapped
    poses = []
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            env.step(a)
            poses.append((u._entry, u._entry.data.qpos.copy()))
    ell, sph = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID), int(mujoco.mjtGeom.mjGEOM_SPHERE)
    entries = {id(e): e for e, _ in poses}

    def spheres(entry: Any, fruit_only: bool) -> mujoco.MjModel:
        m = copy.copy(entry.scene.sensing_masks.model)
        sel = m.geom_type == ell
        if fruit_only:
            sel &= entry.scene.geom_organ == FRUIT_BALL
            m.geom_size[sel, 0] = np.cbrt(m.geom_size[sel].prod(axis=1))
        else:
            m.geom_size[sel, 0] = m.geom_size[sel].max(axis=1)
        m.geom_type[sel] = sph
        return m

    models = {
        "as_built": {k: e.scene.sensing_masks.model for k, e in entries.items()},
        "fruit_balls_as_spheres": {k: spheres(e, True) for k, e in entries.items()},
        "ellipsoids_as_spheres": {k: spheres(e, False) for k, e in entries.items()},
    }
    best = dict.fromkeys(models, float("inf"))
    found: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for _ in range(repeats):
        for key, model_of in models.items():
            busy, points, steps = 0.0, np.zeros(5, np.int64), np.zeros(5, np.int64)
            for entry, q in poses:
                d = entry.data
                d.qpos[:] = q
                mujoco.mj_kinematics(entry.model, d)
                m = model_of[id(entry)]
                t0 = time.perf_counter()
                mujoco.mj_collision(m, d)
                busy += time.perf_counter() - t0
                geom = d.contact.geom[: d.ncon]
                per = np.bincount(
                    entry.contact_organ[geom[:, 0] * entry.model.ngeom + geom[:, 1]], minlength=5
                )
                points, steps = points + per, steps + (per > 0)
            best[key] = min(best[key], busy / len(poses) * 1e6)
            found[key] = (points, steps)
    organs = [CLASS_NAMES[i] for i in range(4)]
    return {
        "poses": len(poses),
        **{f"{k}_us": round(v, 2) for k, v in best.items()},
        **{f"{k}_contact_points": dict(zip(organs, found[k][0][1:].tolist())) for k in models},
        **{f"{k}_contact_steps": dict(zip(organs, found[k][1][1:].tolist())) for k in models},
    }


def pusher_episodes(env: gym.Env, episodes: int, seed: int = 0) -> list[tuple[int, list[np.ndarray]]]:
    """Pusher-v5's comparison for `replay_rate`: full 100-step episodes of presampled random actions."""
    env.action_space.seed(seed)
    return [(seed + i, [env.action_space.sample() for _ in range(100)]) for i in range(episodes)]


def per_call_us(env: gym.Env, pusher: gym.Env, repeats: int = 5, n: int = 2000) -> dict[str, float]:
    """Isolated per-call costs, microseconds (min over `repeats` loops of `n` calls): action sampling, the
    unwrapped step (with presampled actions), its IK update and state assembly, and the same for Pusher."""
    u, pu = env.unwrapped, pusher.unwrapped
    u.reset(seed=0)
    pu.reset(seed=0)
    acts = [env.action_space.sample() for _ in range(256)]
    pacts = [pusher.action_space.sample() for _ in range(256)]
    entry = u.bank_entry(0)
    q, p = entry.arm.home_q.copy(), u._p_des.copy()

    def saff_step(i: int) -> None:
        if u.step(acts[i & 255])[2]:
            u.reset()

    calls = {
        "safflower_sample": lambda i: env.action_space.sample(),
        "safflower_step_unwrapped": saff_step,
        "safflower_ik_track_step": lambda i: entry.arm.ctrl.track_step(q, p, entry.arm.hold_quat, 0.02),
        "safflower_state": lambda i: u._state(),
        "pusher_sample": lambda i: pusher.action_space.sample(),
        "pusher_step_unwrapped": lambda i: pu.step(pacts[i & 255]),
    }
    best = dict.fromkeys(calls, float("inf"))
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            for i in range(n):
                fn(i)
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
    return {k: round(v * 1e6, 2) for k, v in best.items()}


def step_rates(bank: int, duration: float, rounds: int) -> dict[str, object]:
    """Interleaved short runs (`duration / 4` s each, `rounds` x 4 of them) so that every env sees the same
    machine load; rates are medians over the runs and ratios medians of the per-run ratios."""
    saff = gym.make(ENV_ID, target_source="oracle", plant_bank_size=bank)
    saff.reset(seed=0)
    saff.unwrapped.warm_bank()  # steady state: every scene of the bank compiled
    joint = gym.make(ENV_ID, target_source="oracle", plant_bank_size=bank, control="joint_delta")
    joint.reset(seed=0)
    joint.unwrapped.warm_bank()
    sensed = gym.make(ENV_ID_V1, target_source="oracle", plant_bank_size=bank)  # plant_contact="sensed"
    sensed.reset(seed=0)
    sensed.unwrapped.warm_bank()
    # v2: v1 with MuJoCo's TCP site servos instead of the Python IK (`controller="site"`).
    site = gym.make(ENV_ID_V2, target_source="oracle", plant_bank_size=bank)
    site.reset(seed=0)
    site.unwrapped.warm_bank()
    # v3: v2 at three physics substeps of 1/60 s per control step (`frame_skip=3`) instead of five of 0.01 s.
    coarse = gym.make(ENV_ID_V3, target_source="oracle", plant_bank_size=bank)
    coarse.reset(seed=0)
    coarse.unwrapped.warm_bank()
    pusher = gym.make("Pusher-v5")
    pusher.reset(seed=0)
    entry = saff.unwrapped.bank_entry(0)
    pu = pusher.unwrapped
    runs: dict[str, list[float]] = {
        k: []
        for k in (
            "saff", "pusher", "raw", "pusher_raw", "joint", "saff_pre", "pusher_pre", "saff_policy",
            "pusher_policy", "saff_policy_nocontact", "saff_policy_analytic", "saff_policy_noplant",
            "sensed_pre", "sensed_policy", "site_pre", "site_policy", "coarse_pre", "coarse_policy",
        )
    }  # fmt: skip
    scripted = record_scripted(saff, 16)
    scripted_sensed = record_scripted(sensed, 16)  # its own motion (the same policy, another contact model)
    scripted_site = record_scripted(site, 16)  # its own motion (the same policy, another controller)
    scripted_coarse = record_scripted(coarse, 16)  # its own motion (the same policy, coarser physics steps)
    pusher_eps = pusher_episodes(pusher, 8)
    chunk = duration / 4
    for r in range(4 * rounds):
        runs["saff"].append(benchmark_step(saff, target_duration=chunk, seed=r))  # type: ignore[arg-type]
        runs["pusher"].append(benchmark_step(pusher, target_duration=chunk, seed=r))  # type: ignore[arg-type]
        runs["raw"].append(raw_physics_rate(entry.model, entry.arm.key_id, entry.frame_skip, chunk))
        runs["pusher_raw"].append(raw_physics_rate(pu.model, -1, pu.frame_skip, chunk))
        runs["joint"].append(benchmark_step(joint, target_duration=chunk, seed=r))  # type: ignore[arg-type]
        runs["saff_pre"].append(presampled_rate(saff, chunk, r))
        runs["pusher_pre"].append(presampled_rate(pusher, chunk, r))
        runs["saff_policy"].append(replay_rate(saff, scripted, chunk))
        runs["pusher_policy"].append(replay_rate(pusher, pusher_eps, chunk))
        runs["saff_policy_nocontact"].append(contacts_off_rate(saff, scripted, chunk))
        runs["saff_policy_analytic"].append(analytic_colliders_rate(saff, scripted, chunk))
        runs["saff_policy_noplant"].append(no_plant_collision_rate(saff, scripted, chunk))
        runs["sensed_pre"].append(presampled_rate(sensed, chunk, r))
        runs["sensed_policy"].append(replay_rate(sensed, scripted_sensed, chunk))
        runs["site_pre"].append(presampled_rate(site, chunk, r))
        runs["site_policy"].append(replay_rate(site, scripted_site, chunk))
        runs["coarse_pre"].append(presampled_rate(coarse, chunk, r))
        runs["coarse_policy"].append(replay_rate(coarse, scripted_coarse, chunk))
    calls = per_call_us(saff, pusher)
    # v1's sensing pass with v0's fruit-ball ellipsoids (the same motion: the sensed plant exerts no force).
    ellipsoids = gym.make(
        ENV_ID_V1, target_source="oracle", plant_bank_size=bank, fruit_ball_collider="ellipsoid"
    )
    sensing = sensing_pass_us(ellipsoids, scripted_sensed)
    ellipsoids.close()
    coarse_entry = coarse.unwrapped.bank_entry(0)
    for env in (saff, joint, sensed, site, coarse, pusher):
        env.close()
    med = {k: statistics.median(v) for k, v in runs.items()}

    def ratio(a: str, b: str) -> float:
        return round(statistics.median(x / y for x, y in zip(runs[a], runs[b])), 3)

    return {
        "safflower_state_oracle_steps_per_s": round(med["saff"], 1),
        "pusher_v5_steps_per_s": round(med["pusher"], 1),
        "raw_mj_step_control_steps_per_s": round(med["raw"], 1),
        "pusher_raw_mj_step_control_steps_per_s": round(med["pusher_raw"], 1),
        "ratio_vs_pusher": ratio("saff", "pusher"),
        "ratio_vs_raw_physics": ratio("saff", "raw"),
        "joint_delta_steps_per_s": round(med["joint"], 1),
        "joint_delta_ratio_vs_pusher": ratio("joint", "pusher"),
        "presampled_actions": {
            "safflower_steps_per_s": round(med["saff_pre"], 1),
            "pusher_v5_steps_per_s": round(med["pusher_pre"], 1),
            "ratio_vs_pusher": ratio("saff_pre", "pusher_pre"),
            "ratio_vs_raw_physics": ratio("saff_pre", "raw"),
        },
        "scripted_policy_replay": {
            "what": "env.step alone (resets untimed) replaying 16 recorded scripted-picker episodes (its "
            "motion across the workspace; the policy's own cost not timed) against Pusher-v5 replaying "
            "100-step episodes of presampled random actions",
            "safflower_steps_per_s": round(med["saff_policy"], 1),
            "pusher_v5_steps_per_s": round(med["pusher_policy"], 1),
            "ratio_vs_pusher": ratio("saff_policy", "pusher_policy"),
            "ratio_vs_raw_physics": ratio("saff_policy", "raw"),
            "contacts_off_steps_per_s": round(med["saff_policy_nocontact"], 1),
            "contacts_off_ratio_vs_pusher": ratio("saff_policy_nocontact", "pusher_policy"),
            "contacts_off_what": "the same replay with MuJoCo's contact pipeline disabled (not a valid "
            "simulation: the arm passes through the plant): what collision detection and contact cost",
            "no_plant_collision_steps_per_s": round(med["saff_policy_noplant"], 1),
            "no_plant_collision_ratio_vs_pusher": ratio("saff_policy_noplant", "pusher_policy"),
            "no_plant_collision_what": "the same replay with no arm-plant pair ever tested (the arm still "
            "meets the floor and the pot): the ceiling of any plant collision model, not a valid task (the "
            "reward's contact terms read zero)",
            "analytic_colliders_steps_per_s": round(med["saff_policy_analytic"], 1),
            "analytic_colliders_ratio_vs_pusher": ratio("saff_policy_analytic", "pusher_policy"),
            "analytic_colliders_what": "the same replay with every ellipsoid and colliding cylinder made a "
            "box of its half-extents (closed-form collisions with the arm's capsules and boxes) and the "
            "midphase on: another physics, an estimate of what cheaper colliders could win",
        },
        "plant_contact_sensed": {
            "what": "SafflowerPick-v1 (v0 with plant_contact='sensed' by default: the plant yields freely, "
            "arm-plant pairs never enter the physics and are found once per control step), presampled "
            "actions and its own recorded scripted-picker episodes, against the same Pusher-v5 runs",
            "env": ENV_ID_V1,
            "presampled_steps_per_s": round(med["sensed_pre"], 1),
            "presampled_ratio_vs_pusher": ratio("sensed_pre", "pusher_pre"),
            "scripted_replay_steps_per_s": round(med["sensed_policy"], 1),
            "scripted_replay_ratio_vs_pusher": ratio("sensed_policy", "pusher_policy"),
            "scripted_replay_vs_compliant": ratio("sensed_policy", "saff_policy"),
            "sensing_pass": sensing,
        },
        "controller_site": {
            "what": "SafflowerPick-v2 (v1 with controller='site' by default: MuJoCo position servos on the "
            "TCP site, referred to a world site turned to the held orientation, in place of the Python IK), "
            "presampled actions and its own recorded scripted-picker episodes, against the same Pusher-v5 "
            "runs",
            "env": ENV_ID_V2,
            "presampled_steps_per_s": round(med["site_pre"], 1),
            "presampled_ratio_vs_pusher": ratio("site_pre", "pusher_pre"),
            "scripted_replay_steps_per_s": round(med["site_policy"], 1),
            "scripted_replay_ratio_vs_pusher": ratio("site_policy", "pusher_policy"),
            "scripted_replay_vs_ik": ratio("site_policy", "sensed_policy"),
            "mean_episode_steps": round(float(np.mean([len(a) for _, a in scripted_site])), 2),
            "ik_mean_episode_steps": round(float(np.mean([len(a) for _, a in scripted_sensed])), 2),
        },
        "coarse_step": {
            "what": "SafflowerPick-v3 (v2 with frame_skip=3 by default: three physics substeps of 1/60 s per "
            "20 Hz control step instead of five of 0.01 s), presampled actions and its own recorded "
            "scripted-picker episodes, against the same Pusher-v5 runs (Pusher-v5 takes five substeps of "
            "0.01 s per step)",
            "env": ENV_ID_V3,
            "frame_skip": coarse_entry.frame_skip,
            "timestep_s": float(coarse_entry.model.opt.timestep),
            "presampled_steps_per_s": round(med["coarse_pre"], 1),
            "presampled_ratio_vs_pusher": ratio("coarse_pre", "pusher_pre"),
            "scripted_replay_steps_per_s": round(med["coarse_policy"], 1),
            "scripted_replay_ratio_vs_pusher": ratio("coarse_policy", "pusher_policy"),
            "scripted_replay_vs_v2": ratio("coarse_policy", "site_policy"),
            "mean_episode_steps": round(float(np.mean([len(a) for _, a in scripted_coarse])), 2),
        },
        "per_call_us_min": calls,
        "raw_mj_step_us_per_control_step": round(1e6 / med["raw"], 2),
        "pusher_raw_mj_step_us_per_control_step": round(1e6 / med["pusher_raw"], 2),
        "runs": 4 * rounds,
        "run_s": chunk,
        "frame_skip": entry.frame_skip,
        "timestep_s": float(entry.model.opt.timestep),
        "model": {"nq": entry.model.nq, "nv": entry.model.nv, "ngeom": entry.model.ngeom},
        "acceptance": {
            "vs_pusher_ge_1.0": ratio("saff", "pusher") >= 1.0,
            "vs_raw_ge_0.5": ratio("saff", "raw") >= 0.5,
            "v1_scripted_replay_ge_0.9": ratio("sensed_policy", "pusher_policy") >= 0.9,
            "v1_presampled_ge_1.0": ratio("sensed_pre", "pusher_pre") >= 1.0,
            "v2_scripted_replay_ge_0.9": ratio("site_policy", "pusher_policy") >= 0.9,
            "v2_presampled_ge_1.0": ratio("site_pre", "pusher_pre") >= 1.0,
            "v3_scripted_replay_ge_0.9": ratio("coarse_policy", "pusher_policy") >= 0.9,
            "v3_presampled_ge_1.0": ratio("coarse_pre", "pusher_pre") >= 1.0,
        },
    }


def episode_rate(env: gym.Env, episodes: list[tuple[int, list[np.ndarray]]], duration: float) -> float:
    """Steps per second of whole episodes, reset included: `env.reset(seed)` then the recorded actions, timed
    together, over `episodes` (at least once) until `duration` seconds of them have run."""
    steps, busy = 0, 0.0
    while True:
        for seed, actions in episodes:
            t0 = time.perf_counter()
            env.reset(seed=seed)
            for a in actions:
                env.step(a)
            busy += time.perf_counter() - t0
            steps += len(actions)
        if busy >= duration:
            return steps / busy


def episode_rates(bank: int, duration: float, rounds: int, weights: str | None) -> dict[str, object]:
    """Whole `SafflowerPick` episodes, reset included, for v0 ... v3 with perception targets (fresh
    sensing every reset), perception targets from `perception_cache=CACHE_SLOTS` and oracle targets: the
    scripted picker's actions on each env recorded (its own targets), then replayed from the same seeds,
    interleaved with Pusher-v5's 100-step episodes of presampled random actions (reset included) for `rounds`
    x 2 runs of `duration / 2` s; ratios are medians of the per-run ratios. Every bank scene is built (and,
    for the cached rows, every slot the seeds draw computed) before timing: the steady state of a training
    run."""
    perception = {"target_source": "perception", "weights": weights}
    targets = {
        "perception": perception,
        "perception_cached": {**perception, "perception_cache": CACHE_SLOTS},
        "oracle": {"target_source": "oracle"},
    }
    envs, eps = {}, {}
    for version in ("v0", "v1", "v2", "v3"):
        for name, kw in targets.items():
            key = f"{version}_{name}"
            env = gym.make(env_id("reach", version), plant_bank_size=bank, **kw)
            env.reset(seed=0)
            env.unwrapped.warm_bank()
            eps[key] = record_scripted(env, 12)
            episode_rate(env, eps[key], 0.0)  # one pass: renderers, network and cached slots ready
            envs[key] = env
    pusher = gym.make("Pusher-v5")
    pusher.reset(seed=0)
    pusher_eps = pusher_episodes(pusher, 8)
    chunk = duration / 2
    runs: dict[str, list[float]] = {k: [] for k in [*envs, "pusher"]}
    for _ in range(2 * rounds):
        runs["pusher"].append(episode_rate(pusher, pusher_eps, chunk))
        for key, env in envs.items():
            runs[key].append(episode_rate(env, eps[key], chunk))
    fallbacks = {}
    for key, env in envs.items():
        fallbacks[key] = sum(
            bool(env.reset(seed=seed)[1]["perception_fallback"]) for seed, _ in eps[key]
        )  # fmt: skip
        env.close()
    pusher.close()

    def ratio(a: str, b: str = "pusher") -> float:
        return round(statistics.median(x / y for x, y in zip(runs[a], runs[b])), 3)

    rows: dict[str, object] = {}
    for key in envs:
        rows[key] = {
            "steps_per_s": round(statistics.median(runs[key]), 1),
            "ratio_vs_pusher": ratio(key),
            "mean_episode_steps": round(float(np.mean([len(a) for _, a in eps[key]])), 1),
            "perception_fallbacks": fallbacks[key],
        }
        if key.endswith("_cached"):
            rows[key]["vs_oracle"] = ratio(key, key.replace("perception_cached", "oracle"))
    return {
        "what": "whole SafflowerPick episodes, reset included (the scripted picker's actions recorded on "
        "each env, then replayed from the same 12 seeds), against Pusher-v5's 100-step episodes of "
        "presampled random actions, reset included, in the same runs; perception: fresh sensing every reset; "
        f"perception_cached: perception_cache={CACHE_SLOTS}; oracle: ground-truth targets",
        "pusher_v5_steps_per_s": round(statistics.median(runs["pusher"]), 1),
        **rows,
        "cache_slots": CACHE_SLOTS,
        "runs": 2 * rounds,
        "run_s": chunk,
        "bank": bank,
        "acceptance": {
            "v2_perception_ge_0.1": ratio("v2_perception") >= 0.1,
            "v2_cached_ge_0.8_oracle": ratio("v2_perception_cached", "v2_oracle") >= 0.8,
            "v2_oracle_ge_0.9": ratio("v2_oracle") >= 0.9,
            "v1_oracle_ge_0.9": ratio("v1_oracle") >= 0.9,
            "v3_perception_ge_0.1": ratio("v3_perception") >= 0.1,
            "v3_cached_ge_0.8_oracle": ratio("v3_perception_cached", "v3_oracle") >= 0.8,
            "v3_oracle_ge_0.9": ratio("v3_oracle") >= 0.9,
        },
    }


def pointcloud_rates(bank: int, duration: float, rounds: int) -> dict[str, object]:
    """`obs_mode="pointcloud"` (defaults: 1024 points re-sensed every 5 steps, realistic noise) with and
    without `pointcloud_reuse_static`, interleaved like `step_rates`: presampled random actions, and the
    scripted picker's recorded episodes replayed (its motion; the arm crosses the camera's view)."""
    kwargs = {"obs_mode": "pointcloud", "target_source": "oracle", "plant_bank_size": bank}
    envs = {
        "reuse": gym.make(ENV_ID, **kwargs),
        "full": gym.make(ENV_ID, pointcloud_reuse_static=False, **kwargs),
        "v3_reuse": gym.make(ENV_ID_V3, **kwargs),
    }
    for env in envs.values():
        env.reset(seed=0)
        env.unwrapped.warm_bank()
    scripted = {}
    for eid in (ENV_ID, ENV_ID_V3):  # each version's own episodes (the same bank; v3's physics differs)
        state = gym.make(eid, target_source="oracle", plant_bank_size=bank)
        scripted[eid] = record_scripted(state, 8)
        state.close()
    chunk = duration / 2
    runs: dict[str, list[float]] = {f"{k}_{w}": [] for k in envs for w in ("pre", "policy")}
    for r in range(2 * rounds):
        for k, env in envs.items():
            runs[f"{k}_pre"].append(presampled_rate(env, chunk, r))
            runs[f"{k}_policy"].append(replay_rate(env, scripted[env.spec.id], chunk))
    for env in envs.values():
        env.close()

    def ratio(a: str, b: str) -> float:
        return round(statistics.median(x / y for x, y in zip(runs[a], runs[b])), 3)

    return {
        "what": "SafflowerPick-v0 obs_mode=pointcloud, 1024 points every 5 steps, realistic depth noise, one "
        "fixed camera; reuse: the static scene's frames + one depth pass of the arm per re-sense, full: "
        "three passes of the whole scene; v3_reuse: SafflowerPick-v3 (reuse), its own scripted episodes",
        **{f"{k}_steps_per_s": round(statistics.median(v), 1) for k, v in runs.items()},
        "reuse_vs_full_presampled": ratio("reuse_pre", "full_pre"),
        "reuse_vs_full_policy": ratio("reuse_policy", "full_policy"),
        "v3_vs_v0_reuse_policy": ratio("v3_reuse_policy", "reuse_policy"),
        "runs": 2 * rounds,
        "run_s": chunk,
        "acceptance": {"pointcloud_policy_ge_200": statistics.median(runs["reuse_policy"]) >= 200},
    }


def init_rate(bank: int, duration: float) -> dict[str, float]:
    def make() -> gym.Env:
        return gym.make(ENV_ID, target_source="oracle", plant_bank_size=bank)

    saff = benchmark_init(make, target_duration=duration, seed=0)
    pusher = benchmark_init(lambda: gym.make("Pusher-v5"), target_duration=duration, seed=0)
    return {"safflower_inits_per_s": round(saff, 2), "pusher_v5_inits_per_s": round(pusher, 2)}


def reset_times(bank: int, resets: int, **kwargs: object) -> dict[str, object]:
    """Bank build cost per entry, then steady-state reset wall time and per-stage breakdown (ms)."""
    env = gym.make(ENV_ID, plant_bank_size=bank, **kwargs)
    first: dict[str, list[float]] = {}
    for i in range(bank):  # first reset of every bank entry: plant + scene (+ render)
        _, info = env.reset(seed=1000 + i, options={"bank_index": i})
        for k, v in info["reset_time_s"].items():
            first.setdefault(k, []).append(v)
    walls, stages = [], {}
    fallbacks = 0
    errors = []
    for i in range(resets):
        t0 = time.perf_counter()
        _, info = env.reset(seed=i)
        walls.append(time.perf_counter() - t0)
        fallbacks += bool(info["perception_fallback"])
        if info["target_source"] == "perception":
            errors.append(info["perception_error"])
        for k, v in info["reset_time_s"].items():
            stages.setdefault(k, []).append(v)
    env.close()
    return {
        "reset_wall_ms": _stats(walls),
        "stages_ms_median": {k: round(float(np.median(v)) * 1e3, 3) for k, v in stages.items()},
        "first_reset_per_entry_ms_median": {k: round(float(np.median(v)) * 1e3, 3) for k, v in first.items()},
        "perception_fallbacks": fallbacks,
        "perception_error_mm": _stats(errors, 1e3) if errors else None,
    }


def reachability(n_plants: int) -> dict[str, object]:
    env = gym.make(ENV_ID, target_source="oracle", plant_bank_size=n_plants, bank_seed=7)
    env.unwrapped.warm_bank()
    out = env.unwrapped.reachability()
    env.close()
    return {"plants": n_plants, **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}}


def baselines(episodes: int, bank: int) -> dict[str, object]:
    """A uniform random policy and a straight-line controller (full-speed steps towards the target)."""
    env = gym.make(ENV_ID, target_source="oracle", plant_bank_size=bank)
    step = env.unwrapped.config.max_ee_step_m
    out = {}
    for name in ("random", "straight_line"):
        env.action_space.seed(0)
        succ, harvest, fil, ret, final_d, lengths = [], [], [], [], [], []
        for ep in range(episodes):
            obs, info = env.reset(seed=10_000 + ep)
            total, touched = 0.0, False
            t = 0
            for t in range(1000):  # noqa: B007  (t is the episode length after the loop)
                if name == "random":
                    action = env.action_space.sample()
                else:
                    action = np.clip((obs[19:22] - obs[12:15]) / step, -1, 1).astype(np.float32)
                obs, reward, term, trunc, info = env.step(action)
                total += reward
                touched |= info["contacts"]["filament"] > 0
                if term or trunc:
                    break
            succ.append(info["is_success"])
            harvest.append(info["harvest_success"])
            fil.append(touched)
            ret.append(total)
            final_d.append(info["distance"])
            lengths.append(t + 1)
        out[name] = {
            "episodes": episodes,
            "success_rate": float(np.mean(succ)),
            "harvest_success_rate": float(np.mean(harvest)),
            "filament_contact_episodes": float(np.mean(fil)),
            "mean_return": round(float(np.mean(ret)), 3),
            "median_final_distance_mm": round(float(np.median(final_d)) * 1e3, 1),
            "mean_length": round(float(np.mean(lengths)), 1),
        }
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--duration", type=float, default=3.0, help="seconds per benchmark_step/init run")
    parser.add_argument("--rounds", type=int, default=3, help="alternating Pusher/SafflowerPick rounds")
    parser.add_argument("--bank", type=int, default=4, help="plant_bank_size of the timed envs")
    parser.add_argument("--resets", type=int, default=30, help="timed resets per target source")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per baseline policy")
    parser.add_argument("--reach-plants", type=int, default=32, help="plants for the reachability count")
    parser.add_argument("--torch-threads", type=int, default=1, help="torch threads for the network")
    parser.add_argument("--skip-perception", action="store_true")
    parser.add_argument("--step-only", action="store_true", help="only the step rates (30-70 s with load)")
    parser.add_argument("--force", action="store_true", help="replace an existing --json")
    args = parser.parse_args(argv)
    if args.json is not None and args.json.exists() and not args.force:
        parser.error(f"--json {args.json} exists; pass --force to replace it")

    import torch

    torch.set_num_threads(args.torch_threads)
    t0 = time.perf_counter()
    result: dict[str, object] = {"env": ENV_ID, "machine_note": "2-core shared CPU; rates vary with load"}
    result["step"] = step_rates(args.bank, args.duration, args.rounds)
    if args.step_only:
        return _emit(result, t0, args.json)
    result["pointcloud"] = pointcloud_rates(args.bank, args.duration, args.rounds)
    result["init"] = init_rate(args.bank, args.duration)
    result["reset_oracle"] = reset_times(args.bank, args.resets, target_source="oracle")
    if not args.skip_perception:
        shipped = Path(shipped_weights_path())
        with tempfile.TemporaryDirectory() as tmp:
            if shipped.is_file():
                weights, note = str(shipped), "shipped weights"
            else:
                from perception.models import build_model, save_checkpoint

                torch.manual_seed(0)
                weights = str(Path(tmp) / "untrained_pointsafnet.pt")
                save_checkpoint(weights, build_model("pointsafnet", profile="cpu"), meta={"num_points": 1024})
                note = "untrained PointSafNet (no shipped weights yet): timing only, targets fall back"
            for noise in ("off", "realistic"):
                res = reset_times(
                    args.bank, args.resets, target_source="perception", weights=weights, noise=noise
                )
                res["weights"] = note
                result[f"reset_perception_noise_{noise}"] = res
            res = reset_times(
                args.bank,
                args.resets,
                target_source="perception",
                weights=weights,
                noise="realistic",
                picking_variant="corrected",
            )
            res["weights"] = note + "; picking_variant corrected"
            result["reset_perception_noise_realistic_corrected"] = res
            res = reset_times(
                args.bank, args.resets, target_source="perception", weights="ground_truth", noise="realistic"
            )
            res["weights"] = "ground_truth labels (sensing + picking rule error only)"
            result["reset_perception_gt_labels_noise_realistic"] = res
            result["episodes"] = episode_rates(args.bank, args.duration, args.rounds, weights)
            result["episodes"]["weights"] = note
    result["reachability"] = reachability(args.reach_plants)
    result["baselines"] = baselines(args.episodes, args.bank)
    return _emit(result, t0, args.json)


def _emit(result: dict[str, object], t0: float, path: Path | None) -> int:
    """Print the result as JSON (and write it to `path`)."""
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(result, indent=2)
    print(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
