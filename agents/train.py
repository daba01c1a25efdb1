"""SB3 training on SafflowerPick-v0 (`safflower train-agent`).

Default recipe (`safflower train-agent --out RUN`): SAC with hindsight experience replay (HER, `future`
strategy, 4 sampled goals) on `obs_mode="goal"` with the sparse reward and oracle targets, 50 000 env steps,
and a HER success-radius curriculum (5 cm shrinking to the env's 5 mm over the first half; the shipped
`safflower_env.wrappers.SuccessRadiusCurriculum`, which any other training script can use in one line):
without it the 5 mm sparse reward gives HER almost no positive relabelled goals (0 % success after 20 000
steps), with it the evaluation success passed 90 % at 35 000 steps (issue 7 report). PPO and TD3 are
available; `obs_mode="pointcloud"` uses `agents.extractors.PointCloudExtractor`.

A run folder holds::

    config.json           the TrainConfig and env kwargs (eval-agent rebuilds the env from it)
    model.zip             the final model            best_model.zip   the best by evaluation success
    checkpoints/          rl_model_<steps>_steps.zip (+ replay buffer for SAC/TD3), used by --resume
    logs/part<k>/         SB3 CSV logs (progress.csv; TensorBoard events when tensorboard is installed)
    monitor/              per-env Monitor CSVs (return, length, is_success per training episode)
    evaluations.npz       EvalCallback: timesteps, returns, successes
    learning_curve.png    success rate and return against env steps
    summary.json          steps, wall time, final evaluation
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import json
import logging
import re
import time
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import safflower_env  # noqa: F401  (registers the envs)
from agents.demos import DemoSAC, behaviour_clone, collect_demonstrations, warm_critic
from agents.extractors import PointCloudExtractor
from agents.rllib_backend import RLlibPolicy
from agents.scripted import ScriptedHarvester, ScriptedPicker
from agents.train_config import ALGOS, TrainConfig
from safflower_env.registration import TASK_ENV_IDS
from safflower_env.wrappers import SuccessRadiusCurriculum, curriculum_radius

__all__ = [
    "ALGOS",
    "TrainConfig",
    "curriculum_kwargs",
    "her_tolerance",
    "ToleranceSchedule",
    "train",
    "load_model",
    "make_single_env",
    "plot_learning_curve",
]

logger = logging.getLogger(__name__)

VALIDATION_BANK_SEED = 1
"""Bank seed of the evaluation env that picks `best_model.zip` during training (never the training bank, nor
a bank seed that results are reported on: the README's held-out figures use bank seeds >= 1000)."""
RUN_FILES: tuple[str, ...] = (
    "config.json", "model.zip", "best_model.zip", "evaluations.npz", "learning_curve.png", "summary.json",
    "progress.csv", "rllib_policy.pt", "demonstrations.json",
)  # fmt: skip
"""Files a train-agent run writes in its folder (SB3 or RLlib; removed by --force)."""
RUN_DIRS: tuple[str, ...] = ("checkpoints", "logs", "monitor", "rllib_checkpoint")
"""Folders a train-agent run writes in its folder (removed by --force)."""


# ------------------------------------------------------------------------------------------ envs
def _make_env(env_id: str = TASK_ENV_IDS["reach"], **env_kwargs: Any) -> Any:
    """Env factory run inside SubprocVecEnv workers (imports the package so the ids are registered)."""

    return gym.make(env_id, **env_kwargs)


def her_tolerance(cfg: TrainConfig, num_timesteps: int) -> float:
    """The HER success radius of the curriculum after `num_timesteps` env steps (over all envs), metres."""
    start, end = float(cfg.her_tolerance_start_m or cfg.env_tolerance), cfg.env_tolerance
    return curriculum_radius(num_timesteps, start, end, cfg.her_anneal_fraction * cfg.steps)


def curriculum_kwargs(cfg: TrainConfig, start_steps: int = 0) -> dict[str, Any] | None:
    """`SuccessRadiusCurriculum` kwargs of each of the run's `n_envs` training envs (None: no curriculum).

    Each env counts its own steps, `1 / n_envs` of the run's, so the anneal length and the steps already
    taken (`start_steps`, on resume) are divided by `n_envs`: every env follows `her_tolerance(cfg, ...)`.
    """
    if not cfg.curriculum_active:
        return None
    return {
        "start_m": float(cfg.her_tolerance_start_m),  # type: ignore[arg-type]
        "end_m": cfg.env_tolerance,
        "anneal_steps": max(1, round(cfg.her_anneal_fraction * cfg.steps / cfg.n_envs)),
        "start_step": int(start_steps) // cfg.n_envs,
    }


def make_single_env(env_kwargs: dict[str, Any], env_id: str = TASK_ENV_IDS["reach"]) -> Any:
    """One env of `env_id` (with its TimeLimit) for evaluation and demos."""
    return _make_env(env_id, **env_kwargs)


def _make_vec_env(
    cfg: TrainConfig,
    n_envs: int,
    seed: int,
    monitor_dir: Path | None,
    append: bool = False,
    curriculum: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> Any:

    return make_vec_env(
        _make_env,
        wrapper_class=SuccessRadiusCurriculum if curriculum is not None else None,
        wrapper_kwargs=curriculum,
        n_envs=n_envs,
        seed=seed,
        monitor_dir=str(monitor_dir) if monitor_dir is not None else None,
        env_kwargs={"env_id": cfg.env_id, **(env_kwargs or cfg.full_env_kwargs())},
        vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
        monitor_kwargs={"info_keywords": _monitor_keys(cfg), "override_existing": not append},
    )


def _monitor_keys(cfg: TrainConfig) -> tuple[str, ...]:
    """Info keys each training episode's Monitor row records (the harvest adds its head counts)."""
    if cfg.task == "harvest":
        return ("is_success", "heads_harvested", "harvestable_heads", "false_cuts")
    return ("is_success",)


def validation_env_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """Env kwargs of the evaluation env that selects `best_model.zip`: the training envs' with the
    validation bank (`VALIDATION_BANK_SEED`, never trained on)."""
    return {**cfg.full_env_kwargs(), "bank_seed": VALIDATION_BANK_SEED}


DEMO_SEED = 500_000
"""First reset seed of the scripted demonstrations (`TrainConfig.demo_episodes`)."""
BC_LEARNING_RATE = 1e-3
"""Adam step size of the behaviour-cloning start (the RL updates use `TrainConfig.learning_rate`)."""
BC_INIT_STD = 0.1
"""The cloned policy's exploration noise (Gaussian standard deviation, before SAC's tanh) when RL starts."""


def bootstrap_from_demonstrations(model: Any, cfg: TrainConfig) -> dict[str, Any]:
    """The demonstration start of a `DemoSAC` run (`agents.demos`): `cfg.demo_episodes` episodes of the
    task's scripted policy (`ScriptedHarvester` / `ScriptedPicker`) on a plain env of the run's kwargs (the
    training bank, oracle targets: the demonstrations show the motion; reset seeds `DEMO_SEED + i`) go into
    the replay buffer, the actor is cloned from them (`bc_iterations`), the critics evaluate the clone
    (`critic_warmup`), and the demonstrations stay with the model for its Q-filtered cloning steps.

    Returns:
        What was done, JSON-ready (`demo_steps`, the scripted policy's own scores, the last losses).
    """

    # Oracle targets, so no perception cache (it caches perception targets only).
    demo_kwargs = {**cfg.full_env_kwargs(), "target_source": "oracle", "perception_cache": 0}
    env = make_single_env(demo_kwargs, cfg.env_id)
    harvest = cfg.task == "harvest"
    ppo = cfg.algo == "ppo"
    try:
        policy = (ScriptedHarvester if harvest else ScriptedPicker).from_env(env.unwrapped)
        buffer = None if ppo else model.replay_buffer
        demos = collect_demonstrations(env, policy, cfg.demo_episodes, DEMO_SEED, buffer, harvest)
    finally:
        env.close()
    rng = np.random.default_rng(cfg.seed)
    bc_loss = behaviour_clone(model, demos, cfg.bc_iterations, rng, init_std=BC_INIT_STD, lr=BC_LEARNING_RATE)
    critic_loss = None
    if not ppo:
        critic_loss = warm_critic(model, cfg.critic_warmup)
        model.set_demonstrations(demos)
    return {
        "demo_steps": int(demos.stats["steps"]),
        "demo_episodes": demos.episodes,
        "demo_seeds": [DEMO_SEED, DEMO_SEED + demos.episodes - 1],
        "demo_scores": {k: v for k, v in demos.stats.items() if k not in ("steps", "episodes")},
        "bc_iterations": cfg.bc_iterations,
        "bc_final_loss": bc_loss,
        "bc_init_std": BC_INIT_STD,
        "critic_warmup": 0 if ppo else cfg.critic_warmup,
        "critic_warmup_final_loss": critic_loss,
    }


# ------------------------------------------------------------------------------------------ models
def _algo_class(name: str) -> Any:

    return {"sac": SAC, "ppo": PPO, "td3": TD3}[name]


def _build_model(cfg: TrainConfig, env: Any) -> Any:
    """A fresh SB3 model for `cfg` on the vectorised training env (HER, action noise, extractor)."""

    obs_space = env.observation_space
    policy = "MultiInputPolicy" if isinstance(obs_space, spaces.Dict) else "MlpPolicy"
    policy_kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    if cfg.obs_mode == "pointcloud":
        policy_kwargs.update(features_extractor_class=PointCloudExtractor, features_extractor_kwargs={})
    common: dict[str, Any] = dict(
        policy=policy,
        env=env,
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        verbose=0,
        device="cpu",
        policy_kwargs=policy_kwargs,
        tensorboard_log=None,
    )
    if cfg.algo == "ppo":
        n_steps = cfg.n_steps or max(64, 1024 // cfg.n_envs)
        batch = min(cfg.batch_size, n_steps * cfg.n_envs)
        common["batch_size"] = batch
        ent = 0.0 if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
        return _algo_class("ppo")(
            n_steps=n_steps, n_epochs=cfg.n_epochs, clip_range=cfg.clip_range, ent_coef=ent, **common
        )
    buffer_size = cfg.buffer_size
    if buffer_size is None:
        buffer_size = min(cfg.steps, 5_000 if cfg.obs_mode == "pointcloud" else 1_000_000)
    off: dict[str, Any] = dict(buffer_size=buffer_size, learning_starts=cfg.learning_starts, tau=cfg.tau)
    if cfg.use_her:
        off.update(
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        )
    if cfg.algo == "td3":
        n_act = env.action_space.shape[0]
        off["action_noise"] = NormalActionNoise(np.zeros(n_act), 0.1 * np.ones(n_act))
        return _algo_class(cfg.algo)(**off, **common)
    ent = cfg.ent_coef if cfg.ent_coef.startswith("auto") else float(cfg.ent_coef)
    if cfg.demo_episodes:
        return DemoSAC(bc_weight=cfg.bc_weight, ent_coef=ent, **off, **common)
    return _algo_class(cfg.algo)(ent_coef=ent, **off, **common)


_CKPT_RE = re.compile(r"rl_model_(\d+)_steps\.zip$")


def latest_checkpoint(run_dir: Path) -> tuple[Path, int] | None:
    found = []
    for p in (run_dir / "checkpoints").glob("rl_model_*_steps.zip"):
        m = _CKPT_RE.search(p.name)
        if m:
            found.append((int(m.group(1)), p))
    if not found:
        return None
    steps, path = max(found)
    return path, steps


def _resolve_model_path(path: Path) -> Path:
    """`path`, or for a run folder its `model.zip`, else `best_model.zip`, else the latest checkpoint."""
    if path.is_dir():
        for name in ("model.zip", "best_model.zip"):
            if (path / name).is_file():
                return path / name
        latest = latest_checkpoint(path)
        if latest is None:
            raise FileNotFoundError(f"no model.zip, best_model.zip or checkpoint in {path}")
        return latest[0]
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    return path


def _read_policy_weights(path: Path) -> tuple[dict[str, Any], int]:
    """The `policy.pth` state dict (tensors only) and the plain-JSON `num_timesteps` of an SB3 zip.

    Nothing in the zip is unpickled: the cloudpickled entries of its `data` JSON are never decoded.
    """

    try:
        with zipfile.ZipFile(path) as zf:
            raw, data = zf.read("policy.pth"), zf.read("data") if "data" in zf.namelist() else b"{}"
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        steps = json.loads(data).get("num_timesteps", 0)
    except (zipfile.BadZipFile, KeyError, OSError, RuntimeError, ValueError, EOFError) as exc:
        raise ValueError(f"{path} is not a readable SB3 model zip ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # torch's weights-only unpickler refuses code with pickle.UnpicklingError
        raise ValueError(f"{path}: policy.pth holds more than tensors; refusing to load it ({exc})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{path}: policy.pth is not a state dict")
    return state, steps if isinstance(steps, int) else 0


def load_model(path: str | Path, env: Any = None) -> tuple[Any, dict[str, Any]]:
    """Load a trained model safely: rebuild it from the run's `config.json`, then load only its weights.

    The policy is built by this project's own `_build_model` from the run config and its weights are read
    from the zip's `policy.pth` with `torch.load(weights_only=True)`; SB3's cloudpickled `data` entries,
    which can run code, are never unpickled. Optimiser and replay-buffer states are not restored (acting
    only; `train --resume` reads its own checkpoints).

    Args:
        path: a model `.zip`, or a run folder (its `model.zip`, else `best_model.zip`, else the latest
            checkpoint); the run's `config.json` must sit beside the zip or one folder up. An RLlib run
            folder (`--backend rllib`) gives an `agents.rllib_backend.RLlibPolicy` (the same `predict`).
        env: optional env to build the policy on (default: one made from the run's env kwargs).

    Returns:
        `(model, config_json)`.

    Raises:
        FileNotFoundError: if no model is found.
        ValueError: no `config.json` to rebuild it from, or weights that are not this run's policy.
    """
    run_dir = Path(path)
    if run_dir.is_dir() and (run_dir / "config.json").is_file():
        config = json.loads((run_dir / "config.json").read_text())
        if config.get("backend") == "rllib":  # an RLlib run: its policy from plain-tensor weights
            return RLlibPolicy(run_dir, config, env), config
    path = _resolve_model_path(Path(path))
    cands = [path.parent / "config.json", path.parent.parent / "config.json"]
    cfg_path = next((c for c in cands if c.is_file()), None)
    if cfg_path is None:
        raise ValueError(
            f"no config.json beside {path}: refusing to load it (an SB3 zip can run code when unpickled; "
            "this project rebuilds the policy from the run's config.json and loads only its weights)"
        )
    config = json.loads(cfg_path.read_text())
    cfg = dataclasses.replace(TrainConfig.from_json(config), her=False, buffer_size=1, learning_starts=0)
    state, steps = _read_policy_weights(path)
    own_env = env is None
    env = make_single_env(dict(config.get("env_kwargs", {})), cfg.env_id) if own_env else env
    try:
        model = _build_model(cfg, env)
    finally:
        if own_env:
            env.close()
    try:
        model.policy.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the {cfg.algo} policy of {cfg_path} ({exc})") from None
    model.num_timesteps = steps
    return model, config


# ------------------------------------------------------------------------------------------ curves
def _read_progress(run_dir: Path) -> Any:
    import pandas as pd  # heavy: pandas only on this path

    frames = []
    for csv in sorted((run_dir / "logs").glob("part*/progress.csv")):
        try:
            frames.append(pd.read_csv(csv))
        except (pd.errors.EmptyDataError, pd.errors.ParserError):
            continue
    if not frames:
        return None
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values("time/total_timesteps") if "time/total_timesteps" in df else df


def plot_learning_curve(run_dir: str | Path) -> Path:
    """Plot success rate and return against env steps (evaluations + training rollouts) to PNG.

    Returns:
        The path of `run_dir/learning_curve.png`.
    """
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: figures only

    run_dir = Path(run_dir)
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(9, 3.4))
    evals = run_dir / "evaluations.npz"
    if evals.is_file():
        data = np.load(evals)
        t = data["timesteps"]
        if len(t):
            res = np.asarray(data["results"], dtype=float)
            ax_r.plot(t, res.mean(axis=1), "o-", label="eval")
            ax_r.fill_between(
                t, res.mean(axis=1) - res.std(axis=1), res.mean(axis=1) + res.std(axis=1), alpha=0.2
            )
            if "successes" in data and len(data["successes"]):
                ax_s.plot(t, np.asarray(data["successes"], dtype=float).mean(axis=1), "o-", label="eval")
    df = _read_progress(run_dir)
    if df is not None and "time/total_timesteps" in df:
        for ax, col in ((ax_s, "rollout/success_rate"), (ax_r, "rollout/ep_rew_mean")):
            if col in df:
                rows = df[["time/total_timesteps", col]].dropna()  # eval rows leave rollout columns empty
                ax.plot(rows["time/total_timesteps"], rows[col], alpha=0.7, label="train (last 100 ep)")
    ax_s.set(xlabel="env steps", ylabel="success rate", ylim=(-0.05, 1.05), title="success")
    ax_r.set(xlabel="env steps", ylabel="episode return", title="return")
    for ax in (ax_s, ax_r):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    out = run_dir / "learning_curve.png"
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


# ------------------------------------------------------------------------------------------ training
def train(
    cfg: TrainConfig, out_dir: str | Path, resume: bool = False, callbacks: list[Any] | None = None
) -> dict:
    """Train (or resume) an agent; writes the run folder described in the module docstring.

    Args:
        cfg: the run configuration (on resume, must match the run's `config.json` except `steps`,
            `eval_freq`, `checkpoint_freq` and `torch_threads`).
        out_dir: run folder.
        resume: continue from the latest checkpoint in `out_dir/checkpoints` up to `cfg.steps` total steps.
        callbacks: extra SB3 callbacks (e.g. a progress bar).

    Returns:
        The run summary (also written to `summary.json`).

    Raises:
        FileNotFoundError: on resume without a checkpoint.
        ValueError: on resume with a different configuration.
    """

    torch.set_num_threads(cfg.torch_threads)
    run_dir = Path(out_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    config_path = run_dir / "config.json"
    start_steps = 0
    if resume:
        if not config_path.is_file():
            raise FileNotFoundError(f"--resume: no config.json in {run_dir}; train without --resume first")
        old = TrainConfig.from_json(json.loads(config_path.read_text()))
        new_json, old_json = cfg.to_json(), old.to_json()
        free = ("steps", "eval_freq", "checkpoint_freq", "torch_threads")  # may change between parts
        mismatch = [k for k in new_json if k not in free and old_json.get(k) != new_json[k]]
        if mismatch:
            raise ValueError(f"--resume: options differ from the run's config.json: {', '.join(mismatch)}")
        latest = latest_checkpoint(run_dir)
        if latest is None:
            raise FileNotFoundError(f"--resume: no checkpoint in {run_dir / 'checkpoints'}")
    config_path.write_text(json.dumps(cfg.to_json(), indent=2) + "\n")

    curriculum = curriculum_kwargs(cfg, latest_checkpoint(run_dir)[1] if resume else 0)
    env = _make_vec_env(cfg, cfg.n_envs, cfg.seed, run_dir / "monitor", append=resume, curriculum=curriculum)
    eval_env = None
    if cfg.eval_freq:
        eval_env = _make_vec_env(cfg, 1, cfg.seed + 100_000, None, env_kwargs=validation_env_kwargs(cfg))
    part = len(list((run_dir / "logs").glob("part*"))) if resume else 0
    log_formats = ["csv"] + (["tensorboard"] if importlib.util.find_spec("tensorboard") else [])
    sb3_logger = configure(str(run_dir / "logs" / f"part{part}"), log_formats)
    try:
        if resume:
            ckpt, start_steps = latest  # type: ignore[misc]
            model = _algo_class(cfg.algo).load(ckpt, env=env, device="cpu")
            buf = ckpt.with_name(f"rl_model_replay_buffer_{start_steps}_steps.pkl")
            if cfg.algo != "ppo" and buf.is_file():
                model.load_replay_buffer(buf)
            logger.info("resumed %s at %d steps", ckpt, start_steps)
        else:
            model = _build_model(cfg, env)
            if cfg.demo_episodes:
                demos = bootstrap_from_demonstrations(model, cfg)
                model.num_timesteps = int(demos["demo_steps"])  # the demonstrations' steps count
                (run_dir / "demonstrations.json").write_text(json.dumps(demos, indent=2) + "\n")
        model.set_logger(sb3_logger)
        cbs: list[Any] = list(callbacks or [])
        if cfg.curriculum_active:
            cbs.append(ToleranceSchedule(cfg))
        if cfg.checkpoint_freq:
            cbs.append(
                CheckpointCallback(
                    save_freq=max(1, cfg.checkpoint_freq // cfg.n_envs),
                    save_path=str(run_dir / "checkpoints"),
                    save_replay_buffer=cfg.algo != "ppo",
                )
            )
        eval_cb = None
        if eval_env is not None:
            eval_cb = EvalCallback(
                eval_env,
                n_eval_episodes=cfg.eval_episodes,
                eval_freq=max(1, cfg.eval_freq // cfg.n_envs),
                log_path=str(run_dir),
                best_model_save_path=str(run_dir),
                deterministic=True,
                verbose=0,
            )
            _restore_evaluations(eval_cb, run_dir / "evaluations.npz", resume)
            cbs.append(eval_cb)
        remaining = max(0, cfg.steps - model.num_timesteps)
        t0 = time.perf_counter()
        if remaining:
            first = not resume and not cfg.demo_episodes
            model.learn(total_timesteps=remaining, callback=CallbackList(cbs), reset_num_timesteps=first)
        wall = time.perf_counter() - t0
        model.save(run_dir / "model.zip")
        if cfg.checkpoint_freq and cfg.algo != "ppo":
            # a final checkpoint so that --resume continues from exactly here
            model.save(run_dir / "checkpoints" / f"rl_model_{model.num_timesteps}_steps.zip")
            model.save_replay_buffer(
                run_dir / "checkpoints" / f"rl_model_replay_buffer_{model.num_timesteps}_steps.pkl"
            )
        elif cfg.checkpoint_freq:
            model.save(run_dir / "checkpoints" / f"rl_model_{model.num_timesteps}_steps.zip")
    finally:
        env.close()
        if eval_env is not None:
            eval_env.close()
    summary = _run_summary(run_dir, cfg, model.num_timesteps, start_steps, wall)
    plot_learning_curve(run_dir)
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


class ToleranceSchedule(BaseCallback):
    """SB3 callback that logs the HER success radius (`train/her_tolerance_m`) of the training envs.

    The `SuccessRadiusCurriculum` wrappers shrink their radius themselves (see `curriculum_kwargs`).

    Args:
        cfg: the run configuration.
        every: env-step calls between log records.
    """

    def __init__(self, cfg: TrainConfig, every: int = 100):
        super().__init__()
        self.cfg = cfg
        self.every = int(every)

    def _on_step(self) -> bool:
        if self.n_calls == 1 or self.n_calls % self.every == 0:
            radius = self.training_env.get_attr("radius", indices=[0])[0]
            self.logger.record("train/her_tolerance_m", float(radius))
        return True


def _restore_evaluations(eval_cb: Any, path: Path, resume: bool) -> None:
    """On resume, prepend the earlier evaluations so that evaluations.npz keeps the whole curve."""
    if not (resume and path.is_file()):
        return
    data = np.load(path)
    eval_cb.evaluations_timesteps = [int(t) for t in data["timesteps"]]
    eval_cb.evaluations_results = [list(r) for r in data["results"]]
    eval_cb.evaluations_length = [list(r) for r in data["ep_lengths"]]
    if "successes" in data:
        eval_cb.evaluations_successes = [list(r) for r in data["successes"]]


def _run_summary(
    run_dir: Path, cfg: TrainConfig, steps: int, start_steps: int, wall: float
) -> dict[str, Any]:
    summary: dict[str, Any] = {
        "algo": cfg.algo,
        "her": cfg.use_her,
        "obs_mode": cfg.obs_mode,
        "steps": int(steps),
        "resumed_from": int(start_steps),
        "wall_s_this_part": round(wall, 2),
        "steps_per_s_this_part": round((steps - start_steps) / wall, 2) if wall > 0 else None,
    }
    prev = run_dir / "summary.json"
    if start_steps and prev.is_file():
        summary["wall_s_total"] = round(json.loads(prev.read_text()).get("wall_s_total", 0.0) + wall, 2)
    else:
        summary["wall_s_total"] = round(wall, 2)
    demos = run_dir / "demonstrations.json"
    if demos.is_file():
        summary.update(json.loads(demos.read_text()))
    evals = run_dir / "evaluations.npz"
    if evals.is_file():
        data = np.load(evals)
        if len(data["timesteps"]):
            summary["eval_timesteps"] = [int(t) for t in data["timesteps"]]
            summary["eval_return"] = [round(float(np.mean(r)), 3) for r in data["results"]]
            if "successes" in data and len(data["successes"]):
                rates = [float(np.mean(s)) for s in data["successes"]]
                summary["eval_success_rate"] = rates
                summary["final_eval_success_rate"] = rates[-1]
                first = [int(t) for t, r in zip(data["timesteps"], rates) if r >= 0.9]
                summary["first_step_eval_success_ge_0.9"] = first[0] if first else None
    return summary
