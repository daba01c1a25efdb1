"""The configuration of one `safflower train-agent` run (`TrainConfig`), apart from the trainer: the SB3 path
(`agents.train`) and the RLlib backend (`agents.rllib_backend`) both read it, and the trainer imports the
backend, so the shared piece sits below both."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from perception.validate import check_choice, check_flag, check_number
from safflower_env.env_config import OBS_MODES, EnvConfig
from safflower_env.registration import MAX_STEPS, TASK_ENV_IDS

__all__ = ["ALGOS", "TRAIN_BANK_SIZE", "TrainConfig"]


ALGOS: tuple[str, ...] = ("sac", "ppo", "td3")


TRAIN_BANK_SIZE = 64
"""Plants in the training envs' scene bank unless `env_kwargs` sets `plant_bank_size` (the env's own default
is 8: a policy trained on 8 plants has learned 8 plants)."""


@dataclass(frozen=True)
class TrainConfig:
    """Configuration of one training run.

    Attributes:
        task: "reach" (SafflowerPick-v0) or "harvest" (SafflowerHarvest-v0).
        algo: "sac", "ppo" or "td3".
        her: use HER (SAC/TD3 on `obs_mode="goal"` only); None picks it for SAC/TD3 with goal observations.
        steps: total env steps (over all envs).
        n_envs: parallel envs (SubprocVecEnv when > 1, else DummyVecEnv).
        seed: seed of the model and of env resets (env k of the vector uses seed + k).
        obs_mode: env observation mode.
        target_source: "oracle" or "perception".
        reward_type: "dense" or "sparse"; None picks sparse with HER, dense otherwise.
        env_kwargs: extra env kwargs (JSON-serialisable); `plant_bank_size` defaults to `TRAIN_BANK_SIZE`
            and `bank_seed` to 0 for the training envs; the evaluation env uses `VALIDATION_BANK_SEED`.
        eval_freq: env steps between evaluations (0 disables the EvalCallback).
        eval_episodes: episodes per evaluation.
        checkpoint_freq: env steps between checkpoints (0 disables them).
        learning_rate: optimiser step size.
        gamma: discount factor.
        batch_size: minibatch size.
        buffer_size: replay-buffer capacity (SAC/TD3); None = min(steps, 1e6), capped at 5000 for point clouds
            (each transition stores two (N, 6) float32 clouds: ~50 kB at N = 1024). A resumed run keeps the
            capacity of its first part (the buffer is a ring: the oldest transitions are overwritten).
        learning_starts: env steps of random actions before SAC/TD3 updates.
        net_arch: hidden widths of the policy and value networks.
        torch_threads: torch intra-op threads (keep small on shared CPUs).
        her_tolerance_start_m: HER success-radius curriculum (sparse reward only;
            `safflower_env.wrappers.SuccessRadiusCurriculum` around each training env): the training reward
            counts a goal as reached within this radius, metres, shrinking geometrically to the env's
            `tolerance` over the first `her_anneal_fraction` of the steps; None = always the env's
            tolerance. Success (`is_success`), termination, the logged returns and the evaluations always use
            the env's own tolerance. In (env tolerance, 0.5].
        her_anneal_fraction: fraction of `steps` over which the HER radius shrinks, in (0, 1].
        tau: Polyak coefficient of the target critics (SAC/TD3), in (0, 1].
        ent_coef: SAC's entropy coefficient: "auto", "auto_<initial value>" or a number as a string.
        demo_episodes: SAC only, `obs_mode="state"`, one env, no HER: episodes of the task's scripted
            policy (`agents.scripted.ScriptedHarvester` / `ScriptedPicker`, oracle targets, reset seeds
            `DEMO_SEED + i` on the training bank) that start the run (`bootstrap_from_demonstrations`:
            replay buffer, behaviour cloning, critic warm-up; then `agents.demos.DemoSAC`); their env steps
            count towards `steps`. 0: no demonstrations.
        bc_iterations: behaviour-cloning batches before RL (with demonstrations).
        critic_warmup: critic updates on the demonstrations before RL (with demonstrations).
        bc_weight: weight of `DemoSAC`'s Q-filtered cloning step after each SAC update (0: plain SAC after
            the cloned start).
        n_steps: PPO's rollout length per env; None = max(64, 1024 // n_envs).
        n_epochs: PPO's epochs per rollout.
        clip_range: PPO's clip range, (0, 1].
    """

    task: str = "reach"
    algo: str = "sac"
    her: bool | None = None
    steps: int = 50_000
    n_envs: int = 1
    seed: int = 0
    obs_mode: str = "goal"
    target_source: str = "oracle"
    reward_type: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    eval_freq: int = 2_000
    eval_episodes: int = 10
    checkpoint_freq: int = 5_000
    learning_rate: float = 1e-3
    gamma: float = 0.95
    batch_size: int = 256
    buffer_size: int | None = None
    learning_starts: int = 1_000
    net_arch: tuple[int, ...] = (128, 128)
    torch_threads: int = 1
    her_tolerance_start_m: float | None = 0.05
    her_anneal_fraction: float = 0.5
    tau: float = 0.05
    ent_coef: str = "auto"
    demo_episodes: int = 0
    bc_iterations: int = 8_000
    critic_warmup: int = 2_000
    bc_weight: float = 1.0
    n_steps: int | None = None
    n_epochs: int = 10
    clip_range: float = 0.2

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> ValueError:
            return ValueError(f"TrainConfig.{name}={getattr(self, name)!r} is invalid; {allowed}")

        o = "TrainConfig"
        check_choice(o, "task", self.task, tuple(TASK_ENV_IDS))
        check_choice(o, "algo", self.algo, ALGOS)
        check_choice(o, "obs_mode", self.obs_mode, OBS_MODES)
        check_choice(o, "target_source", self.target_source, ("oracle", "perception"))
        if self.reward_type is not None:
            check_choice(o, "reward_type", self.reward_type, ("dense", "sparse"))
        if self.her is not None:
            check_flag(o, "her", self.her)
        if self.her and (self.algo == "ppo" or self.obs_mode != "goal"):
            raise bad("her", "True only with algo sac/td3 and obs_mode='goal'")
        for name, low in (("steps", 1), ("n_envs", 1), ("eval_episodes", 1), ("batch_size", 1)):
            check_number(o, name, getattr(self, name), low, 10**12, integer=True)
        for name in ("eval_freq", "checkpoint_freq", "learning_starts"):
            check_number(o, name, getattr(self, name), 0, 10**12, integer=True)
        check_number(o, "gamma", self.gamma, 0.0, 1.0, lo_open=True)
        check_number(o, "learning_rate", self.learning_rate, 0.0, 10.0, lo_open=True)
        if self.buffer_size is not None:
            check_number(o, "buffer_size", self.buffer_size, 1, 10**12, integer=True)
        if not self.net_arch or any(int(w) < 1 for w in self.net_arch):
            raise bad("net_arch", "it must be a non-empty tuple of positive widths")
        check_number(o, "torch_threads", self.torch_threads, 1, 1024, integer=True)
        max_steps = MAX_STEPS[self.task]
        if self.use_her and self.learning_starts <= max_steps * self.n_envs:
            # HER samples goals from finished episodes: every env must have ended one before the first update
            raise bad(
                "learning_starts",
                f"it must be > max_episode_steps * n_envs = {max_steps * self.n_envs} with HER",
            )
        check_number(o, "tau", self.tau, 0.0, 1.0, lo_open=True)
        _check_ent_coef(self.ent_coef)
        for name in ("demo_episodes", "bc_iterations", "critic_warmup"):
            check_number(o, name, getattr(self, name), 0, 10**9, integer=True)
        check_number(o, "bc_weight", self.bc_weight, 0.0, 1000.0)
        one_env = self.algo == "ppo" or self.n_envs == 1  # SAC's demonstrations go into a one-env buffer
        usable = self.algo != "td3" and not self.use_her and one_env and self.obs_mode == "state"
        if self.demo_episodes and not usable:
            raise bad("demo_episodes", "they need algo ppo or sac (n_envs=1), obs_mode state and no HER")
        check_number(o, "clip_range", self.clip_range, 0.0, 1.0, lo_open=True)
        check_number(o, "n_epochs", self.n_epochs, 1, 1000, integer=True)
        if self.n_steps is not None:
            check_number(o, "n_steps", self.n_steps, 2, 10**7, integer=True)
        if self.curriculum_active:
            start = float(self.her_tolerance_start_m)  # type: ignore[arg-type]
            check_number(o, "her_tolerance_start_m", start, self.env_tolerance, 0.5, lo_open=True)
        check_number(o, "her_anneal_fraction", self.her_anneal_fraction, 0.0, 1.0, lo_open=True)
        for key in ("obs_mode", "target_source", "reward_type"):
            if key in self.env_kwargs:
                raise ValueError(f"TrainConfig.env_kwargs must not set {key!r}; use the TrainConfig field")

    @property
    def use_her(self) -> bool:
        """Whether HER is used (resolves `her=None`)."""
        if self.her is None:
            return self.algo != "ppo" and self.obs_mode == "goal"
        return bool(self.her)

    @property
    def env_tolerance(self) -> float:
        """The env's success radius, metres (`env_kwargs["tolerance"]` or the env default)."""
        return float(self.env_kwargs.get("tolerance", EnvConfig().tolerance))

    @property
    def curriculum_active(self) -> bool:
        """Whether the HER success-radius curriculum runs (HER, sparse reward, a start radius given)."""
        return (
            self.use_her and self.resolved_reward_type == "sparse" and self.her_tolerance_start_m is not None
        )

    @property
    def resolved_reward_type(self) -> str:
        """The reward type actually used (resolves `reward_type=None`)."""
        return self.reward_type or ("sparse" if self.use_her else "dense")

    @property
    def env_id(self) -> str:
        """The Gymnasium id of the task's env."""
        return TASK_ENV_IDS[self.task]

    def full_env_kwargs(self) -> dict[str, Any]:
        """All env kwargs of the run's training envs."""
        kw = {"plant_bank_size": TRAIN_BANK_SIZE, **self.env_kwargs}
        kw.update(
            obs_mode=self.obs_mode, target_source=self.target_source, reward_type=self.resolved_reward_type
        )
        return kw

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        d["her"] = self.use_her
        d["reward_type"] = self.resolved_reward_type
        d["env_kwargs"] = self.full_env_kwargs()
        d["env_id"] = self.env_id
        return d

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        d = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        if "task" not in data:  # a run of an earlier release: it trained on the env's own 8-plant bank
            d.setdefault("env_kwargs", {})
            d["env_kwargs"] = {"plant_bank_size": 8, **d["env_kwargs"]}
        env_kwargs = dict(d.get("env_kwargs", {}))
        for key in ("obs_mode", "target_source", "reward_type"):
            if key in env_kwargs:
                d[key] = env_kwargs.pop(key)
        d["env_kwargs"] = env_kwargs
        d["net_arch"] = tuple(d.get("net_arch", cls.net_arch))
        return cls(**d)


def _check_ent_coef(value: str) -> None:
    """SB3's entropy-coefficient forms: "auto", "auto_<float > 0>", or a float >= 0 (as a string)."""
    text = str(value)
    try:
        number = float(text[5:]) if text.startswith("auto_") else (None if text == "auto" else float(text))
    except ValueError:
        number = -1.0
    bad = number is not None and (not np.isfinite(number) or number < 0)
    if bad or (text.startswith("auto_") and not number):
        raise ValueError(f"TrainConfig.ent_coef={value!r} is invalid; give auto, auto_0.1 or a number >= 0")
