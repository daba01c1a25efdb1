"""`python -m safflower_cli.stage`: fit the decayed-tuft stage model (`perception.stage_fit`) and write its
JSON (`make stage-model` writes `assets/weights/stage.json`)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from perception.stage import MAX_FALSE_FLAG
from perception.stage_fit import collect, fit_stage_model, rates
from perception.validate import check_output


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fit the decayed-tuft stage model (perception.stage).")
    parser.add_argument("--data", default="data/seg_train", help="dataset with train/ and val/ splits")
    parser.add_argument("--out", required=True, help="model JSON to write")
    parser.add_argument("--limit", type=int, default=None, help="use the first N training clouds only")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    try:
        out = check_output(args.out, args.force, what="--out")
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        x_tr, y_tr = collect(args.data, "train", args.limit)
        x_va, y_va = collect(args.data, "val")
        model = fit_stage_model(x_tr, y_tr, x_va, y_va)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    report = {
        "model": model.to_json(),
        "data": args.data,
        "train_clouds_limit": args.limit,
        "rule": f"threshold: most decayed flagged with <= {MAX_FALSE_FLAG} of the other val tufts flagged",
        "train": rates(model, x_tr, y_tr),
        "val": rates(model, x_va, y_va),
        "seconds": round(time.perf_counter() - t0, 1),
        "command": "python -m safflower_cli.stage " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("train", "val", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
