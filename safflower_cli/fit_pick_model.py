"""`python -m safflower_cli.fit_pick_model`: fit the learned per-head picking correction
(`perception.fit_pick_model`) and write its JSON (`make pick-model`: `assets/weights/pick_model.json`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from perception.fit_pick_model import RIDGE, collect, fit_pick_model, rates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fit the learned per-head picking correction.")
    parser.add_argument("--data", nargs="+", required=True, help="datasets with a train/ split")
    parser.add_argument("--out", required=True, help="model JSON to write")
    parser.add_argument("--limit", type=int, default=None, help="use the first N clouds of each set only")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"error: {out} exists (pass --force to replace it)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        parts = [collect(d, "train", args.limit) for d in args.data]
        x = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        model = fit_pick_model(x, y)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    report = {
        "model": model.to_json(),
        "data": args.data,
        "heads": len(x),
        "ridge": RIDGE,
        "train_rule": rates(None, x, y),
        "train_corrected": rates(model, x, y),
        "seconds": round(time.perf_counter() - t0, 1),
        "command": "python -m safflower_cli.fit_pick_model "
        + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("heads", "train_rule", "train_corrected", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
