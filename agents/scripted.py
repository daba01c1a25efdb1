"""Scripted reach-to-pick policy for SafflowerPick-v0 (`control="ee_delta"`).

`ScriptedPicker` reads only the observation: the TCP position and orientation, the target picking point and
the target's approach axis (the head axis, fruit ball -> filaments). It never touches the simulator.

The state layout is the env's own (`safflower_env.observation.ObsLayout`, re-exported here), for the env's
robot (`env.unwrapped.robot`, a `safflower_env.robot.RobotDescription`; the geometry below is its cutter's).

Approach geometry (why from below the neck, steeply, in the blade plane):
    The cutter's two blades lie in the tool's y-z plane, `blade_gap_m` (24 mm) apart along the tool x axis,
    are `blade_width_m` (10 mm) wide along the tool y axis and reach `blade_reach_m` (10 mm) beyond the
    cutting point (`tcp`). The filament tuft sits on the
    neck and opens upwards along the head axis (its colliders: a thin capsule over the floret bases, then an
    ellipsoid fan whose radius, 20-27 mm at bloom, is wider than the jaw). Coming down along the axis would
    drive the cutter through the whole tuft, so the picker comes in from below: it moves *only within the
    blade plane* of the orientation the env holds this episode (`info["tool_quat"]`; the thin blades slice
    edge-on and never sweep broadside through anything), along a direction `approach_elevation_rad` above
    the plane perpendicular to the head axis. By default (`tool_orientation="head"`) the env turns the
    cutter so that tool y is the observed head axis: the blades' upper edges are then parallel to the
    neck plane whatever the head's tilt, the picker comes up steeply (1.3 rad) beside the fruit ball, with
    the peduncle between the blades, and its last straight stretch stays under the tuft. It stops at a
    standoff point 8 mm before the neck, waits until the TCP has settled there (within 1 mm), and closes
    the remaining distance in one stroke (the way a harvester positions and then cuts): the arm's servos lag
    about 15 % of a commanded move within one 50 ms control step, so a short final stroke ends much closer to
    the target than a long one (`standoff_m=0` lands directly).
    With the home orientation held (`tool_orientation="home"`, blades level) `from_env` uses the flatter
    `HOME_TOOL_APPROACH` (0.9 rad, tilt from the tool axis at most 1.0 rad), tuned for level blades.
    When the head axis lies along the blade-closing axis (a head leaning sideways with level blades), every
    direction in the blade plane is perpendicular to it and the picker comes in straight along the tool axis.
    Measured (chosen on reset seeds 1000-1059 and 2000-2149, checked on seeds 0-99, the `make results`
    benchmark, see the README): with level blades the target head's tuft was touched before the neck in
    11 % (oracle) / 16 % (perception) of episodes, all on heads tilted 34-40 degrees (the blades' upper
    edges met the fan's lower side). Blade-aligned, on the tuning seeds 2000-2149: no such contact with
    oracle targets, 3 % with perception targets (heads tilted 36-40 degrees whose perceived axis is 6-17
    degrees off), at the price of more peduncle (stem) contacts (53 % of episodes at 1.3 rad against 36 %
    at 0.9 rad).

Phases:
    1. transit: to the pre-pick point `target - approach_distance_m * d` at full speed, where `d` is the unit
       approach direction described above;
    2. approach (only with `standoff_m` > 0): along `d` to the standoff point `target - standoff_m * d`,
       slowing down near it;
    3. strike: straight along `d` to the picking point (at most one full step per control step), then hold
       it (the env ends the episode on success).

Control is feedback on the measured TCP only (no internal model of the env's command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from safflower_env.observation import ObsLayout

__all__ = ["ObsLayout", "PickerConfig", "ScriptedPicker", "approach_direction", "quat_to_mat"]


@dataclass(frozen=True)
class PickerConfig:
    """Settings of `ScriptedPicker`.

    Attributes:
        approach_elevation_rad: angle of the final approach above the plane perpendicular to the head axis
            (coming from below the neck), radians, in [0, 1.4]; 0 = perpendicular at neck height.
        approach_distance_m: length of the straight final approach (pre-pick point to picking point), metres,
            in (0, 0.3].
        max_tilt_rad: largest angle between the approach direction and the tool axis, radians, in [0, 1.4]
            (the arm cannot come in steeply across its own tool axis).
        gain: fraction of the measured TCP error commanded per step, in (0, 1].
        approach_speed: speed of the last `slow_radius_m` of the approach, fraction of a full step, in (0, 1].
        slow_radius_m: distance to the standoff point below which the approach slows down, metres,
            in [0, 0.3].
        standoff_m: the approach stops this far before the picking point (open jaw just outside the tuft),
            metres, in [0, 0.02]; 0 = no standoff (land directly).
        settle_tol_m: the TCP counts as settled at the standoff point within this distance, metres,
            in (0, 0.01].
        strike_gain: fraction of the remaining way commanded per step in the final stroke, in (0, 1.5].
        max_approach_steps: steps of the approach after which the stroke starts even if the TCP has not
            settled at the standoff point, in (0, 100].
        waypoint_tol_m: the TCP counts as at the pre-pick point within this distance, metres, in (0, 0.05].
        max_ee_step_m: the env's TCP translation per full action (`EnvConfig.max_ee_step_m`), metres,
            in (0, 0.05].
    """

    approach_elevation_rad: float = 1.3
    approach_distance_m: float = 0.12
    max_tilt_rad: float = 1.4
    gain: float = 0.7
    approach_speed: float = 0.5
    slow_radius_m: float = 0.03
    standoff_m: float = 0.008
    settle_tol_m: float = 0.001
    strike_gain: float = 1.2
    max_approach_steps: int = 20
    waypoint_tol_m: float = 0.006
    max_ee_step_m: float = 0.02

    def __post_init__(self) -> None:
        ranges = {
            "approach_elevation_rad": (0.0, 1.4, False),
            "approach_distance_m": (0.0, 0.3, True),
            "max_tilt_rad": (0.0, 1.4, False),
            "gain": (0.0, 1.0, True),
            "approach_speed": (0.0, 1.0, True),
            "slow_radius_m": (0.0, 0.3, False),
            "standoff_m": (0.0, 0.02, False),
            "settle_tol_m": (0.0, 0.01, True),
            "strike_gain": (0.0, 1.5, True),
            "max_approach_steps": (0, 100, True),
            "waypoint_tol_m": (0.0, 0.05, True),
            "max_ee_step_m": (0.0, 0.05, True),
        }
        for name, (lo, hi, lo_open) in ranges.items():
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or (v <= lo if lo_open else v < lo) or v > hi:
                bracket = "(" if lo_open else "["
                raise ValueError(f"PickerConfig.{name}={v!r} is invalid; valid range: {bracket}{lo}, {hi}]")


HOME_TOOL_APPROACH: dict[str, float] = {"approach_elevation_rad": 0.9, "max_tilt_rad": 1.0}
"""`PickerConfig` settings that `ScriptedPicker.from_env` uses with `tool_orientation="home"` (tuned for level
blades, see the module docstring)."""


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z); columns are the frame's axes in world."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / max(float(np.linalg.norm(quat)), 1e-12)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def approach_direction(
    tool_rot: np.ndarray, head_axis: np.ndarray, elevation_rad: float, max_tilt_rad: float
) -> np.ndarray:
    """Unit direction of travel of the final approach, in the tool's y-z (blade) plane.

    Solves `d = cos(t) z_tool + sin(t) y_tool` with `d . axis = sin(elevation)` (coming from below the neck
    plane), taking the solution with the smallest tilt `|t|` from the tool axis, clamped to `max_tilt_rad`.
    If no direction reaches the wanted elevation, the one closest to it is used.

    Args:
        tool_rot: (3, 3) TCP rotation, columns x (blade-closing axis), y, z (tool/approach axis).
        head_axis: (3,) head axis (fruit ball -> filaments), any length > 0.
        elevation_rad: wanted angle above the plane perpendicular to the axis, radians.
        max_tilt_rad: bound on |t|, radians.

    Returns:
        (3,) float64 unit vector.
    """
    y_t, z_t = tool_rot[:, 1], tool_rot[:, 2]
    a = np.asarray(head_axis, dtype=np.float64)
    a = a / max(float(np.linalg.norm(a)), 1e-12)
    ay, az = float(a @ y_t), float(a @ z_t)
    amp = math.hypot(ay, az)  # d . a = amp * cos(t - phi)
    want = math.sin(elevation_rad)
    if amp < 1e-6:
        t = 0.0
    else:
        phi = math.atan2(ay, az)
        if amp <= want:
            candidates = [phi]
        else:
            delta = math.acos(want / amp)
            candidates = [phi + delta, phi - delta]
        wrapped = [math.atan2(math.sin(c), math.cos(c)) for c in candidates]
        t = min(wrapped, key=abs)
    t = max(-max_tilt_rad, min(max_tilt_rad, t))
    d = math.cos(t) * z_t + math.sin(t) * y_t
    return d / np.linalg.norm(d)


class ScriptedPicker:
    """Pre-pick -> straight approach -> stop at the picking point (see the module docstring).

    Call `reset(obs)` at the start of every episode (`agents.evaluate.run_episode` does), then
    `action = picker(obs)`.

    Args:
        config: picker settings.
        layout: state-vector layout of the env's robot (`from_env` takes the env's; else
            `ObsLayout.for_robot(robot)`).
    """

    def __init__(self, config: PickerConfig | None = None, layout: ObsLayout | None = None):
        if not isinstance(layout, ObsLayout):
            raise ValueError(
                f"ScriptedPicker needs the env's state layout, got layout={layout!r}; use "
                "ScriptedPicker.from_env(env) or layout=ObsLayout.for_robot(robot)"
            )
        self.config = config or PickerConfig()
        self.layout = layout
        self.phase = "transit"
        self._direction = np.zeros(3)
        self._approach_steps = 0
        self._hold_rot: np.ndarray | None = None

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> ScriptedPicker:
        """A picker matching an env's step size, arm and state layout (reads its config, not its state)."""
        base = env.unwrapped
        cfg = getattr(base, "config", None)
        if cfg is not None and getattr(cfg, "control", "ee_delta") != "ee_delta":
            raise ValueError(f"ScriptedPicker needs control='ee_delta', the env uses {cfg.control!r}")
        kwargs: dict[str, Any] = {}
        if cfg is not None and hasattr(cfg, "max_ee_step_m"):
            kwargs["max_ee_step_m"] = float(cfg.max_ee_step_m)
        if cfg is not None and getattr(cfg, "tool_orientation", "head") == "home":
            kwargs.update(HOME_TOOL_APPROACH)  # blades level: a flatter approach (see the module docstring)
        kwargs.update(overrides)
        layout = getattr(base, "layout", None)  # the env's own, with its task's state entries
        if not isinstance(layout, ObsLayout):
            layout = ObsLayout.for_robot(base.robot)
        return cls(PickerConfig(**kwargs), layout)

    @property
    def approach_dir(self) -> np.ndarray:
        """(3,) unit approach direction of the latest step (zeros before the first call)."""
        return self._direction.copy()

    def reset(self, obs: Any, info: dict[str, Any] | None = None) -> None:
        """Start a new episode (call with its first observation and reset info).

        When the info carries `tool_quat` (the orientation the env holds this episode, which the TCP turns
        to over the first steps), the approach is planned in that frame; otherwise in the measured TCP frame
        of each observation.
        """
        self.layout.state(obs)  # validates the layout
        self.phase = "transit"
        self._direction = np.zeros(3)
        self._approach_steps = 0
        quat = None if info is None else info.get("tool_quat")
        self._hold_rot = None if quat is None else quat_to_mat(np.asarray(quat, dtype=np.float64))

    def plan(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """Pre-pick point (3,) and approach direction (3,) for an observation, metres / unit."""
        state = self.layout.state(obs)
        rot = self._hold_rot if self._hold_rot is not None else quat_to_mat(state[self.layout.tcp_quat])
        d = approach_direction(
            rot, state[self.layout.axis], self.config.approach_elevation_rad, self.config.max_tilt_rad
        )
        return state[self.layout.target] - self.config.approach_distance_m * d, d

    def __call__(self, obs: Any) -> np.ndarray:
        """(3,) float32 `ee_delta` action in [-1, 1] for one observation.

        Feedback on the measured TCP: the env integrates actions into its desired TCP position, so commanding
        `gain` times the remaining error per step is an integral controller that lands without offset.
        """
        cfg = self.config
        state = self.layout.state(obs)
        tcp, target = state[self.layout.tcp], state[self.layout.target]
        pre, d = self.plan(state)
        self._direction = d
        step = cfg.max_ee_step_m
        if self.phase == "transit" and np.linalg.norm(pre - tcp) <= cfg.waypoint_tol_m:
            self.phase = "approach" if cfg.standoff_m > 0 else "strike"
        stand = target - cfg.standoff_m * d
        if self.phase == "approach":
            self._approach_steps += 1
            settled = np.linalg.norm(stand - tcp) <= cfg.settle_tol_m
            if (
                settled or self._approach_steps > cfg.max_approach_steps
            ):  # contact may hold it off the standoff
                self.phase = "strike"
        if self.phase == "transit":
            move = _limit(cfg.gain * (pre - tcp), step)
        elif self.phase == "approach":
            err = stand - tcp
            speed = step if np.linalg.norm(err) > cfg.slow_radius_m else cfg.approach_speed * step
            move = _limit(cfg.gain * err, speed)
        else:  # strike: the whole remaining way in one command, then hold
            move = _limit(cfg.strike_gain * (target - tcp), step)
        return np.clip(move / step, -1.0, 1.0).astype(np.float32)


def _limit(v: np.ndarray, max_norm: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (max_norm / n) if n > max_norm else v


class ScriptedHarvester:
    """Harvest every head of a `SafflowerHarvest-v0` plant: `ScriptedPicker` to each target, cut, retreat.

    Reads only the observation and the step info's `tool_quat` (the orientation the env holds for the
    current target). A new target (the observed target point moves by more than 1 mm) restarts the picker;
    once the picker strikes and the measured TCP is within `cut_radius_m` of the target and has come to
    rest (moved at most `still_m` since the last step; or the strike has lasted `max_strike_steps`), the
    cutter closes for one step with the TCP held; then the harvester backs off along the
    approach direction by `retreat_m` and on to the episode's first TCP position (near home, out of the
    sensor cameras' view of the plant) until the env gives the next target.

    Args:
        picker: the reach policy (`ScriptedPicker.from_env(env)`).
        cut_radius_m: close the blades when the TCP is this close to the target, metres.
        max_strike_steps: close anyway after this many strike steps (contact may hold the TCP off).
        retreat_m: how far to back off after a cut, metres.
        still_m: the TCP counts as at rest when it moved at most this far in the last step, metres.
        max_retries: approaches started again when a strike times out away from the target, before the
            harvester cuts where it is.
        correct_gain: after the picker's stroke, the fraction of the remaining TCP error commanded per step.
    """

    def __init__(
        self, picker: ScriptedPicker, cut_radius_m: float = 0.003, max_strike_steps: int = 20,
        retreat_m: float = 0.08, still_m: float = 0.001, max_retries: int = 1, correct_gain: float = 0.3,
    ) -> None:  # fmt: skip
        self.picker = picker
        self.correct_gain = float(correct_gain)
        self.max_retries = int(max_retries)
        self._retries = 0
        self._info: dict[str, Any] | None = None
        self.still_m = float(still_m)
        self._prev_tcp: np.ndarray | None = None
        self.cut_radius_m = float(cut_radius_m)
        self.max_strike_steps = int(max_strike_steps)
        self.retreat_m = float(retreat_m)
        self._target: np.ndarray | None = None
        self._strike = 0
        self._retreat_from: np.ndarray | None = None
        self._dir = np.zeros(3)
        self._home: np.ndarray | None = None

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> ScriptedHarvester:
        """A harvester for an env (its picker from `ScriptedPicker.from_env`)."""
        return cls(ScriptedPicker.from_env(env), **overrides)

    def reset(self, obs: Any, info: dict[str, Any] | None = None) -> None:
        """Start an episode (its first observation and reset info)."""
        self._start(obs, info)
        self._home = self.picker.layout.state(obs)[self.picker.layout.tcp].copy()

    def _start(self, obs: Any, info: dict[str, Any] | None) -> None:
        self.picker.reset(obs, info)
        self._info = info
        self._retries = 0
        state = self.picker.layout.state(obs)
        self._target = state[self.picker.layout.target].copy()
        self._strike = 0
        self._retreat_from = None
        self._prev_tcp = None

    def __call__(self, obs: Any, info: dict[str, Any] | None = None) -> np.ndarray:
        """(4,) float32 action: the TCP translation and the cutter command (1 closes, -1 open)."""
        layout = self.picker.layout
        state = layout.state(obs)
        target, tcp = state[layout.target], state[layout.tcp]
        if self._target is None or float(np.linalg.norm(target - self._target)) > 1e-3:
            self._start(obs, info)  # the env gave a new target
        if self._retreat_from is not None:
            step = self.picker.config.max_ee_step_m
            goal = self._retreat_from - self.retreat_m * self._dir
            if float(np.linalg.norm(goal - tcp)) <= self.picker.config.waypoint_tol_m:
                self._retreat_from = self._home if self._home is not None else tcp.copy()
                self._dir = np.zeros(3)
            move = _limit(self.picker.config.gain * (goal - tcp), step)
            return np.append(np.clip(move / step, -1.0, 1.0), -1.0).astype(np.float32)
        move = self.picker(obs)
        cut = -1.0
        if self.picker.phase == "strike":
            self._strike += 1
            if self._strike > 1:
                # After the stroke: small proportional corrections (the picker's strike keeps integrating
                # its full-gain command, which overshoots and drifts while the servos lag).
                step = self.picker.config.max_ee_step_m
                move = np.clip(_limit(self.correct_gain * (target - tcp), step) / step, -1.0, 1.0)
            near = float(np.linalg.norm(target - tcp)) <= self.cut_radius_m
            still = self._prev_tcp is not None and float(np.linalg.norm(tcp - self._prev_tcp)) <= self.still_m
            if not near and self._strike > self.max_strike_steps and self._retries < self.max_retries:
                # Contact holds the TCP off the neck: come in again from the pre-pick point.
                self._retries += 1
                self.picker.reset(obs, self._info)
                self._strike = 0
            elif (near and still) or self._strike > self.max_strike_steps:
                # Hold where the TCP is (the blades close during this step) and cut.
                move = np.zeros(3, dtype=np.float32)
                cut = 1.0
                self._retreat_from = tcp.copy()
                self._dir = self.picker.approach_dir
        self._prev_tcp = tcp.copy()
        return np.append(move, cut).astype(np.float32)
