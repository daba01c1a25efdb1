"""`safflower eval-agent`: run a trained model for whole episodes (`agents.evaluate.run_episode`) on plants
it never trained on, and print / write the metrics (`agents.evaluate.summarize`)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.evaluate import TEST_BANK_SEED, run_episode, summarize
from agents.train import load_model, make_single_env
from perception.cli_common import print_report, write_json
from perception.validate import check_output
from safflower_env.env_config import MAX_PLANT_BANK
from safflower_env.registration import ENV_IDS, TASK_ENV_IDS, env_id, task_and_version


# ----------------------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower eval-agent`."""
    parser.add_argument("--model", required=True, help="model .zip, or a run folder from train-agent")
    parser.add_argument("--episodes", type=int, default=20, help="episodes to run (default 20)")
    parser.add_argument(
        "--target-source",
        choices=("perception", "oracle"),
        default=None,
        help="override the run's target source (default: as trained)",
    )
    parser.add_argument("--seed", type=int, default=10_000, help="first reset seed (episode i uses seed+i)")
    parser.add_argument(
        "--json", default=None, help="also write every metric and episode here (default: the report only)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --json file")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    parser.add_argument(
        "--env-kwargs", default=None, help="JSON dict of extra env kwargs, e.g. '{\"wind\": true}'"
    )
    parser.add_argument(
        "--bank-seed", type=int, default=None,
        help=f"bank seed of the plants (default {TEST_BANK_SEED}: plants never trained on; a run trains on "
        "bank seed 0 and selects its best model on bank seed 1)",
    )  # fmt: skip
    parser.add_argument(
        "--env-version", choices=tuple(ENV_IDS), default=None,
        help="evaluate on this version of the run's task (default: the env id it was trained on), e.g. a "
        "policy trained on v0 scored on v2",
    )  # fmt: skip
    parser.add_argument(
        "--plants", type=int, default=None,
        help="bank scenes to evaluate on; episode i on scene i mod PLANTS (default --episodes, at most 256)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """`safflower eval-agent`: run a trained model for whole episodes and print/write the metrics."""
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.json:  # never onto the model it reads (a zip, or the files of a run folder)
        model_path = Path(args.model)
        inputs = tuple(model_path.iterdir()) if model_path.is_dir() else (model_path,)
        check_output(args.json, args.force, what="--json", inputs=inputs)
    model, run_config = load_model(args.model)
    env_kwargs = dict(run_config.get("env_kwargs", {}))
    # A training run's perception cache is a training trade-off (K perception errors per plant): the
    # evaluation perceives afresh every episode, as the env does by default (`--env-kwargs` sets one).
    env_kwargs.pop("perception_cache", None)
    plants = min(args.episodes, MAX_PLANT_BANK) if args.plants is None else args.plants
    if plants < 1:
        raise ValueError(f"--plants must be >= 1, got {plants}")
    env_kwargs.update(bank_seed=TEST_BANK_SEED, plant_bank_size=plants)
    if args.env_kwargs:
        env_kwargs.update(json.loads(args.env_kwargs))
    if args.bank_seed is not None:
        env_kwargs["bank_seed"] = args.bank_seed
    if args.target_source is not None:
        env_kwargs["target_source"] = args.target_source
    trained_on = str(run_config.get("env_id", TASK_ENV_IDS["reach"]))
    env_name = trained_on
    if args.env_version is not None:
        env_name = env_id(task_and_version(trained_on)[0], args.env_version)
    env = make_single_env(env_kwargs, env_name)
    bank_size = int(env.unwrapped.config.plant_bank_size)

    def policy(obs: Any) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=not args.stochastic)
        return action

    t0 = time.perf_counter()
    results = []
    try:
        for i in tqdm(range(args.episodes), desc="eval-agent", unit="ep", disable=args.no_progress):
            options = {"bank_index": i % bank_size}
            results.append(run_episode(env, policy, seed=args.seed + i, options=options))
    finally:
        env.close()
    summary = summarize(results, wall_s=time.perf_counter() - t0)
    summary["model"] = str(args.model)
    summary["env_kwargs"] = env_kwargs
    summary["env_id"] = env_name
    summary["trained_on"] = trained_on
    keys = ("episodes", "success_once", "success_at_end", "harvest_success", "return", "episode_len")
    keys += ("harvest_rate", "false_cut_episode_rate", "plants") if "harvest_rate" in summary else ()
    brief = {k: summary[k] for k in keys}
    brief.update(bank_seed=env_kwargs["bank_seed"], contact_episode_rate=summary["contact_episode_rate"])
    if args.json:
        brief["json"] = str(write_json(summary, args.json))
    print_report(brief)
    return 0
