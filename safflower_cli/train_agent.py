"""`safflower train-agent`: train an SB3 agent (`agents.train.train`), or with `--backend rllib` an RLlib one
(`agents.rllib_backend.train_rllib`), into a run folder."""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from agents.rllib_backend import check_config, train_rllib
from agents.train import ALGOS, RUN_DIRS, RUN_FILES, TrainConfig, latest_checkpoint, train
from perception.cli_common import print_report
from perception.validate import check_output
from safflower_env.env_config import OBS_MODES
from safflower_env.registration import TASK_ENV_IDS


# ------------------------------------------------------------------------------------------ CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower train-agent`."""
    d = TrainConfig()
    parser.add_argument(
        "--task", choices=tuple(TASK_ENV_IDS), default=d.task,
        help="reach (SafflowerPick-v0, default) or harvest (SafflowerHarvest-v0)",
    )  # fmt: skip
    parser.add_argument("--algo", choices=ALGOS, default=d.algo, help="RL algorithm (default sac)")
    parser.add_argument(
        "--her",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="hindsight experience replay (default: on for sac/td3 with --obs-mode goal)",
    )
    parser.add_argument("--steps", type=int, default=d.steps, help=f"total env steps (default {d.steps})")
    parser.add_argument("--n-envs", type=int, default=d.n_envs, help="parallel envs (SubprocVecEnv if > 1)")
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--resume", action="store_true", help="continue from the run's latest checkpoint")
    parser.add_argument(
        "--force", action="store_true", help="replace the run of a non-empty --out (its files and folders)"
    )
    parser.add_argument("--obs-mode", choices=OBS_MODES, default=d.obs_mode)
    parser.add_argument("--target-source", choices=("oracle", "perception"), default=d.target_source)
    parser.add_argument(
        "--reward-type",
        choices=("dense", "sparse"),
        default=None,
        help="default: sparse with HER, else dense",
    )
    parser.add_argument("--env-kwargs", default=None, help="JSON dict of extra SafflowerPick-v0 kwargs")
    parser.add_argument("--eval-freq", type=int, default=d.eval_freq, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    parser.add_argument("--checkpoint-freq", type=int, default=d.checkpoint_freq)
    parser.add_argument("--learning-rate", type=float, default=d.learning_rate)
    parser.add_argument("--gamma", type=float, default=d.gamma)
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--buffer-size", type=int, default=None)
    parser.add_argument("--learning-starts", type=int, default=d.learning_starts)
    parser.add_argument(
        "--net-arch", default=",".join(map(str, d.net_arch)), help="hidden widths, e.g. 128,128"
    )
    parser.add_argument("--threads", type=int, default=d.torch_threads, help="torch threads (default 1)")
    parser.add_argument(
        "--her-tolerance-start",
        type=float,
        default=d.her_tolerance_start_m,
        help="HER success-radius curriculum start, metres (sparse reward; default %(default)s; 0 disables)",
    )
    parser.add_argument("--her-anneal-fraction", type=float, default=d.her_anneal_fraction)
    parser.add_argument("--tau", type=float, default=d.tau, help="target-critic Polyak coefficient")
    parser.add_argument("--ent-coef", default=d.ent_coef, help="SAC entropy coefficient")
    parser.add_argument(
        "--demo-episodes", type=int, default=d.demo_episodes,
        help="scripted-policy episodes that start the run: replay buffer, behaviour cloning, critic warm-up, "
        "then SAC with Q-filtered cloning (sac, --obs-mode state; they count towards --steps)",
    )  # fmt: skip
    parser.add_argument("--bc-iterations", type=int, default=d.bc_iterations)
    parser.add_argument("--critic-warmup", type=int, default=d.critic_warmup)
    parser.add_argument("--bc-weight", type=float, default=d.bc_weight)
    parser.add_argument("--n-steps", type=int, default=None, help="PPO rollout steps per env")
    parser.add_argument("--n-epochs", type=int, default=d.n_epochs, help="PPO epochs per rollout")
    parser.add_argument("--clip-range", type=float, default=d.clip_range, help="PPO clip range")
    parser.add_argument(
        "--backend", choices=("sb3", "rllib"), default="sb3",
        help="stable-baselines3 (default) or RLlib (ppo / sac, --obs-mode state; its env runners on Ray)",
    )  # fmt: skip
    parser.add_argument(
        "--env-runners",
        type=int,
        default=1,
        help="RLlib env-runner actors (0: sample in the driver); --n-envs is then the envs per runner",
    )
    parser.add_argument(
        "--ray-address", default=None, metavar="ADDRESS",
        help="RLlib on a Ray cluster (auto, HOST:PORT); default a local Ray on this machine",
    )  # fmt: skip


def _progress_callback(total: int, start: int) -> Any:
    class _Tqdm(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=start, desc="train-agent", unit="step", smoothing=0.05)

        def _on_step(self) -> bool:
            self.bar.update(min(total, self.num_timesteps) - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.n = min(total, self.num_timesteps)
            self.bar.close()

    return _Tqdm()


def _run_rllib(args: argparse.Namespace, cfg: TrainConfig) -> int:
    """`safflower train-agent --backend rllib`: RLlib's PPO / SAC with a progress bar; prints the summary."""
    check_config(cfg)
    if args.resume:
        raise ValueError("--resume is for SB3 runs; an RLlib run restores from OUT/rllib_checkpoint")
    if args.env_runners < 0:
        raise ValueError(f"--env-runners must be >= 0, got {args.env_runners}")
    out = Path(args.out)
    bar = tqdm(total=cfg.steps, desc="train-agent rllib", unit="step", disable=args.no_progress)

    def progress(done: int, total: int) -> None:
        bar.update(min(done, total) - bar.n)

    try:
        summary = train_rllib(cfg, out, args.env_runners, cfg.n_envs, args.ray_address, progress)
    finally:
        bar.close()
    print_report(summary)
    return 0


def _check_run_dir(args: argparse.Namespace) -> None:
    """Refuse a non-empty --out unless --resume (continue it) or --force (replace the run: its files and
    folders are removed first, so no stale checkpoint is resumed later)."""
    if args.resume and args.force:
        raise ValueError("--resume continues the run in --out; --force would replace it: give one of them")
    if args.resume:
        return
    out = check_output(args.out, args.force, what="--out", folder=True, outputs=RUN_FILES)
    for name in RUN_DIRS:
        if args.force and (out / name).is_dir():
            shutil.rmtree(out / name)


def run(args: argparse.Namespace) -> int:
    """`safflower train-agent`: train, then print where the run folder and curve are."""
    try:
        net_arch = tuple(int(w) for w in str(args.net_arch).split(",") if w.strip())
    except ValueError:
        raise ValueError(f"--net-arch must be comma-separated integers, got {args.net_arch!r}") from None
    env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    cfg = TrainConfig(
        task=args.task,
        algo=args.algo,
        her=args.her,
        steps=args.steps,
        n_envs=args.n_envs,
        seed=args.seed,
        obs_mode=args.obs_mode,
        target_source=args.target_source,
        reward_type=args.reward_type,
        env_kwargs=env_kwargs,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        learning_rate=args.learning_rate,
        gamma=args.gamma,
        batch_size=args.batch_size,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        net_arch=net_arch,
        torch_threads=args.threads,
        her_tolerance_start_m=args.her_tolerance_start or None,
        her_anneal_fraction=args.her_anneal_fraction,
        tau=args.tau,
        ent_coef=args.ent_coef,
        demo_episodes=args.demo_episodes,
        bc_iterations=args.bc_iterations,
        critic_warmup=args.critic_warmup,
        bc_weight=args.bc_weight,
        n_steps=args.n_steps,
        n_epochs=args.n_epochs,
        clip_range=args.clip_range,
    )
    _check_run_dir(args)
    if args.backend == "rllib":
        return _run_rllib(args, cfg)
    start = 0
    if args.resume:
        latest = latest_checkpoint(Path(args.out))
        start = latest[1] if latest else 0
    cbs = [] if args.no_progress else [_progress_callback(cfg.steps, start)]
    summary = train(cfg, args.out, resume=args.resume, callbacks=cbs)
    report = {k: v for k, v in summary.items() if not k.startswith("eval_")}
    report.update(model=str(Path(args.out) / "model.zip"), curve=str(Path(args.out) / "learning_curve.png"))
    print_report(report)
    return 0
