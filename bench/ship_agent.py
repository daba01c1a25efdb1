"""Copy a `safflower train-agent` run folder into `assets/agents/<name>` as a shipped policy.

Keeps what `safflower eval-agent --model assets/agents/<name>` needs and what says how the policy was made:
`config.json`, `summary.json`, `learning_curve.png`, `demonstrations.json` (if any) and `model.zip` without
its optimiser state (the policy weights and SB3's plain-JSON `data`)::

    python bench/ship_agent.py runs/harvest_ppo_demos harvest_ppo_demos [--force]
"""

from __future__ import annotations

import argparse
import shutil
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KEEP_FILES = ("config.json", "summary.json", "learning_curve.png", "demonstrations.json")
DROP_FROM_ZIP = (
    "policy.optimizer.pth",
    "actor.optimizer.pth",
    "critic.optimizer.pth",
    "ent_coef_optimizer.pth",
)


def ship(run: Path, name: str, force: bool = False) -> Path:
    """`run` -> `assets/agents/<name>`; returns the folder."""
    if not (run / "config.json").is_file() or not (run / "model.zip").is_file():
        raise SystemExit(f"ship_agent: {run} is not a finished train-agent run (config.json, model.zip)")
    out = ROOT / "assets" / "agents" / name
    if out.exists():
        if not force:
            raise SystemExit(f"ship_agent: {out} exists; pass --force to replace it")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for f in KEEP_FILES:
        if (run / f).is_file():
            shutil.copy2(run / f, out / f)
    with (
        zipfile.ZipFile(run / "model.zip") as src,
        zipfile.ZipFile(out / "model.zip", "w", zipfile.ZIP_DEFLATED) as dst,
    ):
        for item in src.namelist():
            if item not in DROP_FROM_ZIP:
                dst.writestr(item, src.read(item))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("name")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    print(ship(args.run, args.name, args.force))


if __name__ == "__main__":
    main()
