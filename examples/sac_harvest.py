"""SAC + HER on SafflowerHarvest-v0 with the one-line success-radius curriculum: learning to reach and cut.

The harvest task in goal observations (the current target is the desired goal), sparse reward, oracle
targets; `SuccessRadiusCurriculum` around the training env (its reward adds the task's cut terms, so that
HER's relabelled rewards keep them with `copy_info_dict=True`). SAC settings: `safflower train-agent`'s
(learning rate 1e-3, gamma 0.95, tau 0.05, 1000 random steps, 128 x 128 networks). Every `--eval-every` steps
the deterministic policy harvests `--curve-episodes` plants of a plain env (its own 5 mm tolerance; reset
seeds 10_000, ...); the JSON holds that curve (heads harvested / harvestable, false cuts) and the command::

    python examples/sac_harvest.py --steps 40000 --out docs/results/sac_harvest_seed0.json \
        --png docs/results/sac_harvest_curve.png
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
import stable_baselines3
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

import safflower_env  # noqa: F401  (registers the envs)
from safflower_env.wrappers import SuccessRadiusCurriculum

ENV_KWARGS = {"obs_mode": "goal", "target_source": "oracle", "reward_type": "sparse"}
EVAL_SEED = 10_000
SAC_KWARGS = {
    "learning_rate": 1e-3,
    "gamma": 0.95,
    "tau": 0.05,
    "learning_starts": 1000,
    "policy_kwargs": {"net_arch": [128, 128]},
}


def evaluate(model: SAC, episodes: int) -> dict[str, float]:
    """Harvest rate and false-cut episodes of the deterministic policy on a plain SafflowerHarvest-v0."""
    env = gym.make("SafflowerHarvest-v0", **ENV_KWARGS)
    harvested = harvestable = false_eps = cuts = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        harvested += info["heads_harvested"]
        harvestable += info["harvestable_heads"]
        false_eps += info["false_cuts"] > 0
        cuts += info["cuts"]
    env.close()
    return {
        "harvest_rate": harvested / harvestable if harvestable else 0.0,
        "false_cut_episode_rate": false_eps / episodes,
        "cuts_per_episode": cuts / episodes,
    }


class PeriodicEval(BaseCallback):
    """Evaluate every `every` steps (the learning curve)."""

    def __init__(self, every: int, episodes: int):
        super().__init__()
        self.every, self.episodes = every, episodes
        self.curve: list[dict[str, float]] = []
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps % self.every == 0:
            row = {"steps": self.num_timesteps, **evaluate(self.model, self.episodes)}
            row["radius_m"] = round(self.training_env.get_attr("radius", indices=[0])[0], 5)
            row["wall_s"] = round(time.perf_counter() - self.t0, 1)
            self.curve.append(row)
            print(json.dumps(row), flush=True)
        return True


def plot(curve: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["steps"] for r in curve]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot(steps, [100 * r["harvest_rate"] for r in curve], "o-", label="heads harvested (%)")
    ax.plot(
        steps,
        [100 * r["false_cut_episode_rate"] for r in curve],
        "s--",
        label="episodes with a false cut (%)",
    )
    ax.set_xlabel("env steps")
    ax.set_ylim(-2, 102)
    ax.set_title("SAC + HER + curriculum, SafflowerHarvest-v0 (oracle)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=5_000, help="steps between curve points")
    parser.add_argument("--curve-episodes", type=int, default=10, help="plants per curve point")
    parser.add_argument("--out", type=Path, default=None, help="JSON result file")
    parser.add_argument("--png", type=Path, default=None, help="learning-curve picture")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    env = SuccessRadiusCurriculum(gym.make("SafflowerHarvest-v0", **ENV_KWARGS))  # the one-line curriculum
    model = SAC(
        "MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"copy_info_dict": True}, seed=args.seed, verbose=0, **SAC_KWARGS,
    )  # fmt: skip
    t0 = time.perf_counter()
    callback = PeriodicEval(args.eval_every, args.curve_episodes)
    model.learn(total_timesteps=args.steps, callback=callback)
    env.close()
    result = {
        "what": "SAC + HerReplayBuffer (copy_info_dict) on SafflowerHarvest-v0, goal obs, oracle targets, "
        f"sparse reward + cut terms, SuccessRadiusCurriculum defaults; SAC settings {SAC_KWARGS}",
        "command": shlex.join(
            ["python", "examples/sac_harvest.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "env_kwargs": ENV_KWARGS,
        "steps": int(model.num_timesteps),
        "seed": args.seed,
        "curve_episodes": args.curve_episodes,
        "eval_reset_seeds": [EVAL_SEED, EVAL_SEED + args.curve_episodes - 1],
        "curve": callback.curve,
        "wall_s": round(time.perf_counter() - t0, 1),
        "torch_threads": torch.get_num_threads(),
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
            "python": platform.python_version(),
        },
    }
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    if args.png is not None and callback.curve:
        plot(callback.curve, args.png)
    print(json.dumps({"steps": result["steps"], "final": callback.curve[-1] if callback.curve else None}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
