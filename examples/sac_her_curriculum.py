"""SAC + HER on SafflowerPick-v0 with stable-baselines3's defaults and the one-line success-radius curriculum.

A plain outside script, written from the README only: the one project-specific line is
`SuccessRadiusCurriculum(...)` around the training env. `--recipe sb3-defaults` (default) leaves every SAC and
`HerReplayBuffer` setting at SB3's default; `--recipe train-agent` sets the five SAC settings of `safflower
train-agent` (learning rate 1e-3, gamma 0.95, tau 0.05, 1000 random steps, 128 x 128 networks; the rl-zoo's
HER settings). It trains, evaluates the deterministic policy on a plain (unwrapped) env with the env's own
5 mm success radius, and writes a JSON with the success rate, the steps, the wall time and the command::

    python examples/sac_her_curriculum.py --steps 60000 --out docs/results/sac_her_curriculum_seed0.json

Evaluation episodes use reset seeds 10_000, 10_001, ... (training resets are seeded once with `--seed`); the
env's default scene bank (8 plants, `bank_seed=0`) is shared by training and evaluation, with a new target
head and arm-noise draw per episode.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

import safflower_env  # noqa: F401  (registers SafflowerPick-v0)
from safflower_env.wrappers import SuccessRadiusCurriculum

ENV_KWARGS = {"obs_mode": "goal", "target_source": "oracle", "reward_type": "sparse"}
EVAL_SEED = 10_000
RECIPES = {
    "sb3-defaults": {},
    "train-agent": {
        "learning_rate": 1e-3,
        "gamma": 0.95,
        "tau": 0.05,
        "learning_starts": 1000,
        "policy_kwargs": {"net_arch": [128, 128]},
    },
}


def evaluate(model: SAC, episodes: int) -> float:
    """Success rate of the deterministic policy over `episodes` episodes of a plain SafflowerPick-v0."""
    env = gym.make("SafflowerPick-v0", **ENV_KWARGS)
    successes = []
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
    env.close()
    return float(np.mean(successes))


class PeriodicEval(BaseCallback):
    """Evaluate every `every` steps (success rate against steps, for the learning curve)."""

    def __init__(self, every: int, episodes: int):
        super().__init__()
        self.every, self.episodes = every, episodes
        self.curve: list[dict[str, float]] = []
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps % self.every == 0:
            rate = evaluate(self.model, self.episodes)
            try:
                radius = self.training_env.get_attr("radius", indices=[0])[0]
            except AttributeError:  # --reward dense: no curriculum wrapper
                radius = float("nan")
            row = {
                "steps": self.num_timesteps,
                "success_rate": rate,
                "radius_m": round(radius, 5),
                "wall_s": round(time.perf_counter() - self.t0, 1),
            }
            self.curve.append(row)
            print(json.dumps(row), flush=True)
        return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=50, help="final evaluation episodes")
    parser.add_argument("--eval-every", type=int, default=10_000, help="steps between curve points (0: none)")
    parser.add_argument("--curve-episodes", type=int, default=20, help="episodes per curve point")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="sb3-defaults", help="SAC settings")
    parser.add_argument("--out", type=Path, default=None, help="JSON result file")
    parser.add_argument(
        "--reward",
        choices=("curriculum", "dense"),
        default="curriculum",
        help="training reward: the sparse reward with the one-line curriculum (default), or, for comparison, "
        "the env's own dense reward without a curriculum",
    )
    parser.add_argument(
        "--schedule",
        choices=("steps", "success"),
        default="steps",
        help="the curriculum's schedule: over 25 000 steps (default) or gated by the episodes' success",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    if args.reward == "dense":
        env = gym.make("SafflowerPick-v0", **{**ENV_KWARGS, "reward_type": "dense"})
    else:
        schedule = {} if args.schedule == "steps" else {"schedule": args.schedule}
        env = SuccessRadiusCurriculum(gym.make("SafflowerPick-v0", **ENV_KWARGS), **schedule)  # one line
    sac_kwargs = RECIPES[args.recipe]
    model = SAC(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, seed=args.seed, verbose=0, **sac_kwargs
    )

    t0 = time.perf_counter()
    callback = PeriodicEval(args.eval_every, args.curve_episodes)
    model.learn(total_timesteps=args.steps, callback=callback)
    train_s = time.perf_counter() - t0
    success = evaluate(model, args.eval_episodes)
    wall_s = time.perf_counter() - t0
    env.close()

    result = {
        "what": f"SAC + HerReplayBuffer ({args.recipe}: SB3 defaults except {sac_kwargs or 'none'}), "
        "SafflowerPick-v0 goal obs, oracle targets, "
        + (
            "the env's dense reward, no curriculum"
            if args.reward == "dense"
            else "sparse reward, SuccessRadiusCurriculum "
            + (
                "with its defaults (5 cm -> the env's 5 mm over 25 000 steps)"
                if args.schedule == "steps"
                else "(schedule='success': 5 cm shrinking by 0.8 whenever 12 of the last 20 episodes ended "
                "within it, down to the env's 5 mm)"
            )
        ),
        "reward": args.reward,
        "schedule": args.schedule,
        "recipe": args.recipe,
        "command": shlex.join(
            ["python", "examples/sac_her_curriculum.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "env_kwargs": ENV_KWARGS,
        "steps": int(model.num_timesteps),
        "seed": args.seed,
        "eval_episodes": args.eval_episodes,
        "eval_reset_seeds": [EVAL_SEED, EVAL_SEED + args.eval_episodes - 1],
        "success_rate": success,
        "curve": callback.curve,
        "train_wall_s": round(train_s, 1),
        "wall_s": round(wall_s, 1),
        "torch_threads": torch.get_num_threads(),
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
            "python": platform.python_version(),
        },
    }
    print(json.dumps({k: result[k] for k in ("steps", "success_rate", "wall_s")}))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
