"""`SafflowerHarvest-v0`: cut every harvestable head of a safflower plant, one after another.

The reach env's loop (`safflower_env.env.SafflowerPickEnv`: robot, controller, physics, sensors) with the
harvest task (`safflower_env.tasks.harvest.HarvestTask`) and a cutter command in the action. See
`SafflowerHarvestEnv`.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle

from safflower_env.action_space import BoundedBox
from safflower_env.env import SafflowerPickEnv
from safflower_env.env_config import EnvConfig
from safflower_env.observation import observation_space
from safflower_env.tasks.harvest import CUT_TERMS, CUTTER_OBS_BOUNDS, HarvestConfig, HarvestTask
from safflower_env.tasks.reach import NO_CONTACTS, TERM_ORDER

__all__ = ["CUT_THRESHOLD", "DEFAULT_CAMERAS", "SafflowerHarvestEnv"]

DEFAULT_CAMERAS = "single_wrist"
"""The harvest env's sensor rig unless `cameras` is given: the fixed camera and the wrist camera (from the
harvester's retreat pose it sees the plant from a second side; heads hidden from the fixed camera are
found). `SafflowerPick-v0` keeps the fixed camera alone."""
CUT_THRESHOLD = 0.0
"""The blades close on a step whose cutter command (the action's last component) exceeds this and whose
previous command did not (one cut per closing)."""


class SafflowerHarvestEnv(SafflowerPickEnv):
    r"""Harvest the plant: reach each harvestable head's neck, close the cutter there, go to the next head.

    ## Description
    The scene, arm, sensors and perception of `SafflowerPick-v0`, with each head's filament tuft a body of
    its own, welded to the head until a cut releases it (it then falls under gravity; the plant loses it).
    A cut takes a head off only with its neck (the picking point) between the blades (inside the 20 mm jaw,
    within `neck_band_m` of the blades' mid-plane, along the blade length) and the blades across the head
    axis (within `max_axis_angle_deg`); whatever else the closing blades meet is cut too: another head's
    florets or fruit ball (a damaged head), a stem or peduncle, a leaf (false cuts)
    (`safflower_env.tasks.harvest.evaluate_cut`). `settle_steps` after each cut the task re-runs
    perception on the current sensor frames (the arm where it is, the cut tuft gone or falling) and chooses
    the next target without the ground truth (as the reach env does at reset, skipping picks within
    `tried_radius_m` of a point already cut at); with `target_source="oracle"` the next reachable
    harvestable head still on the plant. The episode terminates when no target is left.

    ## Action Space
    `Box(-1, 1, (4,), float32)`: the reach env's `ee_delta` TCP translation (3, scaled to `max_ee_step_m`)
    and the cutter command: the blades close (one cut) on a step where it rises above `CUT_THRESHOLD` (0).
    Only `control="ee_delta"`.

    ## Observation Space
    The reach env's (`obs_mode` "state", "goal", "pointcloud", "rgb", "depth" or "rgbd"), the target being
    the current head's.

    ## Rewards
    The reach env's distance and contact terms to the current target (its success bonus replaced by the
    harvest terms), plus per cut `harvest` (+`harvest_bonus` per harvestable head taken off), `damage`
    (-`damage_penalty` per head hit but not taken off), `false_cut` (-`false_cut_penalty` for a cut through
    a stem, a leaf or a non-harvestable head), `empty_cut` (-`empty_cut_penalty`), and at termination
    `missed` (-`missed_head_penalty` per harvestable head left). Terms in `info["reward_terms"]`;
    `compute_reward` (goal mode) reproduces the step reward from the goals and the info.

    ## Info
    The reach env's keys for the current target, and the harvest metrics (ground truth, scoring only):
    `heads_harvested`, `harvestable_heads`, `harvested_fraction`, `damaged_heads`, `cuts`, `false_cuts`,
    `empty_cuts`, `sim_time_s`, `time_per_head_s` (simulated seconds per harvested head, None before the
    first), `harvest_done`, `cut` (the step's `CutOutcome` as a dict, None without a cut); `is_success`:
    every harvestable head harvested.

    ## Arguments
    Every `EnvConfig` field (`cameras` defaults to `DEFAULT_CAMERAS`, "single_wrist"), and the
    `safflower_env.tasks.harvest.HarvestConfig` fields (`gym.make("SafflowerHarvest-v0", settle_steps=5)`),
    or `harvest=HarvestConfig(...)`. `wind=True` is not supported.

    ## Version History
    * v0: initial version.
    """

    _scene_overrides = {"detachable_tufts": True}

    def __init__(
        self,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        harvest: HarvestConfig | None = None,
        **kwargs: Any,
    ) -> None:
        split, rest = HarvestConfig.split_kwargs(kwargs)
        if harvest is not None and split != HarvestConfig():
            raise ValueError("give either harvest=HarvestConfig(...) or its fields as keywords, not both")
        hcfg = harvest if harvest is not None else split
        if config is None:
            rest.setdefault("cameras", DEFAULT_CAMERAS)
        super().__init__(render_mode=render_mode, config=config, **rest)
        EzPickle.__init__(self, render_mode=render_mode, config=config, harvest=hcfg, **rest)
        cfg = self.config
        if cfg.control != "ee_delta":
            raise ValueError(f"SafflowerHarvest-v0 supports control='ee_delta' only, got {cfg.control!r}")
        if cfg.wind:
            raise ValueError("SafflowerHarvest-v0 does not support wind=True (detachable tufts have no sway)")
        self.harvest_config = hcfg
        self.task = HarvestTask(cfg, self.robot, hcfg)
        self.sensors.keep_renderers = True  # perception re-runs on the current frames after every cut
        self.action_space = BoundedBox(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.observation_space = observation_space(
            cfg.obs_mode, self.layout, cfg.pointcloud_points, self.images, CUTTER_OBS_BOUNDS
        )
        self.state_dim = self.layout.size + len(CUTTER_OBS_BOUNDS)
        self._obs_state = False  # every observation passes `_wrap_obs` (the cutter entries)
        self._cut_prev = False
        self._level = hcfg.cut_trigger == "level"
        self._dt = 1.0 / cfg.control_hz

    def _start_episode(self, entry: Any, wanted: Any, timing: dict[str, float]) -> tuple[Any, dict[str, Any]]:
        self._cut_prev = False
        obs, info = super()._start_episode(entry, wanted, timing)
        self.task.start_potential(info["distance"])
        info["cut"] = None
        info["reward_terms"].update(dict.fromkeys(CUT_TERMS, 0.0))
        return obs, self.task.harvest_info(info, self._steps * self._dt)

    def _wrap_obs(self, state: np.ndarray) -> Any:
        """The reach env's observation with the harvest task's cutter entries appended to the state."""
        entry = self._entry
        if entry is not None:
            d = entry.data
            tcp, tcp_mat = d.site_xpos[entry.tcp_site], d.site_xmat[entry.tcp_site].reshape(3, 3)
            state = np.concatenate([state, self.task.cutter_obs(tcp, tcp_mat, self._cut_prev)])
        else:
            state = np.concatenate([state, np.zeros(len(CUTTER_OBS_BOUNDS))])
        return super()._wrap_obs(state)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """One control step: controller -> physics -> sensors -> the harvest task (cut, re-target)."""
        entry = self._entry
        if entry is None:
            return super().step(action)  # raises the reach env's "no episode" error
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action has shape {a.shape}; expected (4,) (TCP translation x, y, z, cutter)")
        if not all(map(math.isfinite, a.tolist())):
            raise ValueError(f"action contains NaN or inf: {a.tolist()}; the policy output is invalid")
        closing = bool(a[3] > CUT_THRESHOLD)
        cut = closing and (self._level or not self._cut_prev)
        self._cut_prev = closing
        self._control(entry, a[:3])
        mujoco.mj_step(entry.model, entry.data, entry.frame_skip)
        self._steps += 1
        bad = self._bad_warn_v
        unstable = bool(bad[0] or bad[1] or bad[2]) and self._recover(entry)
        if entry.scene.sensing_masks is not None:  # plant_contact="sensed": the arm-plant contacts, once
            entry.scene.sense_contacts(entry.data)
        d = entry.data
        tcp = d.site_xpos[entry.tcp_site].copy()
        tcp_mat = d.site_xmat[entry.tcp_site].reshape(3, 3).copy()
        task = self.task
        cut_terms, outcome = task.harvest_step(self, entry, cut, tcp, tcp_mat)
        self._hold_quat = task.hold_quat
        self._observer.retarget(task.target, task.axis, task.true_point)
        if self._pc and self._steps % self.config.pointcloud_every_k == 0:
            self._cloud = self.sensors.observe_cloud(entry, self.np_random)
        contacts = self._contacts(entry) if d.ncon else NO_CONTACTS.copy()
        state, dist, true_dist = self._observer.read()
        _, info = task.evaluate(dist, true_dist, contacts, unstable)
        terms = info["reward_terms"]
        if task.shaped:
            terms["distance"] = task.shaping_term(dist)
        terms.update(cut_terms)
        reward = 0.0
        for k in (*TERM_ORDER, *CUT_TERMS):  # the terms' sum, in their order
            reward += terms[k]
        reward = float(reward)
        info["cut"] = None if outcome is None else _outcome_dict(outcome)
        info = task.harvest_info(info, self._steps * self._dt)
        if self.render_mode == "human":
            self.render()
        return self._wrap_obs(state), reward, bool(task.done), unstable, info


def _outcome_dict(outcome: Any) -> dict[str, Any]:
    return {
        "harvested": list(outcome.harvested),
        "cut_non_harvestable": list(outcome.cut_non_harvestable),
        "damaged": list(outcome.damaged),
        "stem": outcome.stem,
        "leaf": outcome.leaf,
        "false_cut": outcome.false_cut,
        "empty": outcome.empty,
    }
