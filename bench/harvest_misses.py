"""Why harvestable heads stay on the plant: the scripted harvester on one bank, each missed head sorted by
what the robot's memory says about it (JSON on stdout). Diagnosis only; the truth is read here to score.

    .venv/bin/python bench/harvest_misses.py --bank-seed 0 --plants 50 [--cameras single_wrist]
        [--set recut_shift_m=null --set pick_model=null]   (any env keyword, value as JSON)

Categories of a harvestable head still attached at the end: `flagged_decayed` (a pick within 2 cm of its
picking point was perceived as decayed), `tried_not_cut` (the harvester cut within 2 cm of it and the head
stayed), `perceived_not_chosen` (a remembered pick lies within 2 cm), `never_perceived` (none of these);
`flagged_decayed_stages`: the true growth stages of the heads flagged as decayed (all harvestable).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402

import safflower_env  # noqa: E402,F401  (registers the envs)
from agents.demo import harvest_episode  # noqa: E402
from agents.scripted import ScriptedHarvester  # noqa: E402

NEAR_M = 0.02


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bank-seed", type=int, default=0, help="a development bank (0, 10-19), not 1 or 2")
    parser.add_argument("--plants", type=int, default=50)
    parser.add_argument("--cameras", default="single_wrist")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="env keyword, e.g. pick_model=null",
    )
    args = parser.parse_args(argv)
    extra = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item!r}: expected KEY=JSON")
        try:
            extra[key] = json.loads(value)
        except json.JSONDecodeError as err:
            parser.error(f"--set {item!r}: the value is not JSON ({err.msg})")
    env = gym.make("SafflowerHarvest-v0", target_source="perception", bank_seed=args.bank_seed,
                   plant_bank_size=args.plants, cameras=args.cameras, **extra)  # fmt: skip
    totals: collections.Counter[str] = collections.Counter()
    harvester = ScriptedHarvester.from_env(env)
    cats: collections.Counter[str] = collections.Counter()
    flagged_stages: collections.Counter[str] = collections.Counter()
    harvestable = 0
    for i in range(args.plants):
        harvest_episode(env, harvester, seed=i, bank_index=i)
        task, entry = env.unwrapped.task, env.unwrapped._entry
        stage_of = {h.id: h.stage for h in entry.scene.plants[0].heads}
        totals.update(cuts=task.cuts, false_cuts=task.false_cuts, empty_cuts=task.empty_cuts,
                      damaged_heads=len(task.damaged), harvested=len(task.harvested))  # fmt: skip
        for head in entry.true_heads:
            if not head.harvestable:
                continue
            harvestable += 1
            if head.head not in task.attached:
                continue

            def near(memory, p=head.point) -> bool:
                return any(np.linalg.norm(np.asarray(q) - p) < NEAR_M for q in memory)

            if near(task.decayed):
                cats["flagged_decayed"] += 1
                flagged_stages[stage_of[head.head]] += 1
            elif near(task.tried):
                cats["tried_not_cut"] += 1
            elif near([pick.point for pick, _ in task.memory]):
                cats["perceived_not_chosen"] += 1
            else:
                cats["never_perceived"] += 1
    env.close()
    rate = round(totals["harvested"] / max(harvestable, 1), 4)
    out = {"bank_seed": args.bank_seed, "plants": args.plants, "cameras": args.cameras, "env_kwargs": extra,
           "harvestable_heads": harvestable, "harvest_rate": rate, **dict(totals),
           "missed": dict(cats), "flagged_decayed_stages": dict(flagged_stages)}  # fmt: skip
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
