"""RLlib backend of `safflower train-agent` (`--backend rllib`): PPO or SAC on SafflowerPick-v0 with Ray's
env runners, on this machine or a Ray cluster.

The env is registered with `ray.tune.registry.register_env` under `ENV_NAME`; every env runner makes its own
`gym.make("SafflowerPick-v0", **env_kwargs)` (the run's `TrainConfig.full_env_kwargs()`). Training stops at
the first iteration past `TrainConfig.steps` sampled env steps. The run folder gets what the SB3 path writes
for acting and evaluating: `config.json` (with `"backend": "rllib"`), `summary.json`, `progress.csv`, and the
policy's weights as plain tensors (`rllib_policy.pt`, read with `torch.load(weights_only=True)`: nothing is
unpickled to act); the full RLlib checkpoint (`rllib_checkpoint/`, pickles, for RLlib's own restore) sits
beside them. `safflower eval-agent --model RUN` then writes the same evaluation JSON as for an SB3 run.

RLlib is used from the `ray` wheel with its runtime libraries (the `rllib` extra of this project): the
`ray[rllib]` extra pins gymnasium 1.2.2 while this project runs gymnasium 1.4; RLlib's new API stack works
with it here (`tests/test_rllib.py`, slow).
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import safflower_env  # noqa: F401  (registers the env in this worker process)
from agents.train_config import TrainConfig

ENV_NAME = "SafflowerPick-v0"
"""The name the env is registered under in Ray's registry (the Gymnasium id)."""
RLLIB_ALGOS = ("ppo", "sac")
POLICY_FILE = "rllib_policy.pt"
INSTALL_HINT = "RLlib needs its runtime libraries: pip install -e '.[rllib]' (make test-slow installs them)"


def make_env(env_config: dict[str, Any]) -> Any:
    """The env creator every env runner calls: `gym.make("SafflowerPick-v0", **env_config)`, its action
    space shown as a plain `gymnasium.spaces.Box` (RLlib's SAC checks the exact type; the env's own
    `BoundedBox` only samples faster)."""

    env = gym.make(ENV_NAME, **dict(env_config))
    space = env.action_space
    if isinstance(space, gym.spaces.Box) and type(space) is not gym.spaces.Box:
        env.action_space = gym.spaces.Box(space.low, space.high, space.shape, space.dtype)
    return env


def _require_rllib() -> None:
    try:
        import ray.rllib  # noqa: F401
        import tree  # noqa: F401  (dm-tree, one of RLlib's runtime libraries)
    except ImportError as exc:
        raise ValueError(f"{INSTALL_HINT} ({exc})") from None


def check_config(cfg: Any) -> None:
    """One-line ValueError for what the RLlib path does not do: other algorithms, HER, dict observations."""
    if cfg.algo not in RLLIB_ALGOS:
        raise ValueError(f"--backend rllib trains {', '.join(RLLIB_ALGOS)}, not {cfg.algo!r}")
    if cfg.obs_mode != "state":
        raise ValueError(
            f"--backend rllib takes --obs-mode state (got {cfg.obs_mode!r}): RLlib has no HER for goal "
            "observations; train those with the SB3 backend"
        )


def algo_config(cfg: Any, env_runners: int, envs_per_runner: int) -> Any:
    """The RLlib `AlgorithmConfig` of a run (PPO or SAC, torch, the run's network widths and seed)."""
    from ray.rllib.algorithms.ppo import PPOConfig  # optional: Ray scale-out only
    from ray.rllib.algorithms.sac import SACConfig  # optional: Ray scale-out only

    base = PPOConfig() if cfg.algo == "ppo" else SACConfig()
    conf = (
        base.environment(ENV_NAME, env_config=cfg.full_env_kwargs())
        .framework("torch")
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner)
        .debugging(seed=cfg.seed)
    )
    widths = [int(w) for w in cfg.net_arch]
    if cfg.algo == "ppo":
        conf = conf.training(
            lr=cfg.learning_rate,
            gamma=cfg.gamma,
            train_batch_size=max(cfg.batch_size * 4, 256),
            minibatch_size=cfg.batch_size,
            num_epochs=4,
        ).rl_module(model_config={"fcnet_hiddens": widths, "vf_share_layers": False})
    else:
        conf = conf.training(
            actor_lr=cfg.learning_rate,
            critic_lr=cfg.learning_rate,
            gamma=cfg.gamma,
            train_batch_size_per_learner=cfg.batch_size,
            num_steps_sampled_before_learning_starts=cfg.learning_starts,
        ).rl_module(model_config={"fcnet_hiddens": widths})
    return conf


def train_rllib(
    cfg: Any,
    out: str | Path,
    env_runners: int = 1,
    envs_per_runner: int = 1,
    address: str | None = None,
    progress: Any = None,
) -> dict[str, Any]:
    """Train with RLlib until `cfg.steps` env steps are sampled; write the run folder; return the summary.

    Args:
        cfg: the run's `agents.train.TrainConfig` (algo "ppo" or "sac", `obs_mode="state"`).
        out: run folder (created).
        env_runners: RLlib env-runner actors (0: sample in the driver); across a cluster's nodes with
            `address`.
        envs_per_runner: envs stepped by each runner.
        address: a Ray cluster (`"auto"`, `"HOST:PORT"`); None starts a local Ray on this machine's cores.
        progress: optional callback `(sampled_steps, total_steps)` after every iteration.
    """
    _require_rllib()
    check_config(cfg)
    import ray  # optional: Ray scale-out only
    import torch  # heavy: torch only on this path
    from ray.tune.registry import register_env  # optional: Ray scale-out only

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address is None:
            kw["num_cpus"] = max(os.cpu_count() or 1, env_runners + 1)
        ray.init(address=address, **kw)
    t0 = time.perf_counter()
    rows: list[dict[str, float]] = []
    try:
        register_env(ENV_NAME, make_env)
        algo = algo_config(cfg, env_runners, envs_per_runner).build_algo()
        try:
            sampled = 0
            while sampled < cfg.steps:
                result = algo.train()
                sampled = int(result.get("num_env_steps_sampled_lifetime", 0))
                runners = result.get("env_runners", {})
                rows.append(
                    {
                        "timesteps": sampled,
                        "episode_return_mean": float(runners.get("episode_return_mean", float("nan"))),
                        "episode_len_mean": float(runners.get("episode_len_mean", float("nan"))),
                        "time_s": time.perf_counter() - t0,
                    }
                )
                if progress is not None:
                    progress(sampled, cfg.steps)
            algo.save(str((out / "rllib_checkpoint").resolve()))
            module = algo.get_module()
            torch.save({k: v.detach().cpu() for k, v in module.state_dict().items()}, out / POLICY_FILE)
        finally:
            algo.stop()
    finally:
        if started:
            ray.shutdown()
    wall = time.perf_counter() - t0
    config = {
        **cfg.to_json(),
        "backend": "rllib",
        "env_runners": env_runners,
        "envs_per_runner": envs_per_runner,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2))
    with open(out / "progress.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else ["timesteps"])
        writer.writeheader()
        writer.writerows(rows)
    summary = {
        "backend": "rllib",
        "algo": cfg.algo,
        "timesteps": rows[-1]["timesteps"] if rows else 0,
        "iterations": len(rows),
        "wall_s": wall,
        "final_episode_return_mean": rows[-1]["episode_return_mean"] if rows else None,
        "env_runners": env_runners,
        "ray_address": address or "local",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


class RLlibPolicy:
    """A trained RLlib policy as an SB3-style `predict(obs, deterministic)`, rebuilt from the run's config
    and loaded from its plain-tensor weights (`rllib_policy.pt`; nothing unpickled)."""

    def __init__(self, run_dir: str | Path, config: dict[str, Any], env: Any = None) -> None:
        _require_rllib()
        import torch  # heavy: torch only on this path

        cfg = TrainConfig.from_json(config)
        own = env is None
        env = make_env(config.get("env_kwargs", {})) if own else env
        try:
            conf = algo_config(cfg, 0, 1).environment(
                observation_space=env.observation_space, action_space=env.action_space
            )
            spec = conf.get_rl_module_spec()
            spec.inference_only = True  # the acting part the env runners hold (no critic)
            self.module = spec.build()
        finally:
            if own:
                env.close()
        weights = torch.load(Path(run_dir) / POLICY_FILE, map_location="cpu", weights_only=True)
        self.module.load_state_dict(weights)
        self.module.eval()
        self._dist = self.module.get_inference_action_dist_cls()

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """(action (3,) float32 in [-1, 1], None) for one observation."""
        import torch  # heavy: torch only on this path

        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)[None])
        with torch.no_grad():
            out = self.module.forward_inference({"obs": x})
            dist = self._dist.from_logits(out["action_dist_inputs"])
            action = (dist.to_deterministic() if deterministic else dist).sample()[0].numpy()
        return np.clip(action, -1.0, 1.0).astype(np.float32), None
