"""`python -m safflower_cli.fit_pick_model`: fit the learned per-head picking correction
(`perception.fit_pick_model`) and write its JSON (`make pick-model`: `assets/weights/pick_model.json`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from perception.fit_pick_model import (
    RIDGE,
    MlpConfig,
    collect_heads,
    fit_mlp_pick_model,
    fit_pick_model,
    mlp_xy,
    rates,
    ridge_xy,
)


def dumps_report(report: dict) -> str:
    """The JSON text of a fit report: one line per key, the model's numbers without spaces (the MLP has
    ~180k of them)."""
    lines = [f" {json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in report.items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fit the learned per-head picking correction.")
    parser.add_argument("--data", nargs="+", required=True, help="datasets with a train/ split")
    parser.add_argument("--out", required=True, help="model JSON to write")
    parser.add_argument(
        "--kind", choices=("mlp", "ridge"), default="mlp", help="model (default mlp; ridge: the linear one)"
    )
    parser.add_argument("--limit", type=int, default=None, help="use the first N clouds of each set only")
    parser.add_argument("--epochs", type=int, default=None, help="MLP training epochs (default MlpConfig's)")
    parser.add_argument(
        "--members", type=int, default=None, help="point nets of the MLP seed ensemble (default MlpConfig's)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"error: {out} exists (pass --force to replace it)", file=sys.stderr)
        return 2
    if args.epochs is not None and not args.epochs >= 1:
        print(f"error: --epochs must be >= 1, got {args.epochs}", file=sys.stderr)
        return 2
    if args.members is not None and not args.members >= 1:
        print(f"error: --members must be >= 1, got {args.members}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    cfg = MlpConfig()
    if args.epochs is not None:
        cfg = dataclasses.replace(cfg, epochs=args.epochs)
    if args.members is not None:
        cfg = dataclasses.replace(cfg, members=args.members)
    try:
        heads = [h for d in args.data for h in collect_heads(d, "train", args.limit)]
        if args.kind == "ridge":
            x, y = ridge_xy(heads)
            model = fit_pick_model(x, y)
            settings: dict[str, object] = {"ridge": RIDGE}
        else:
            model = fit_mlp_pick_model(heads, cfg)
            x, y = mlp_xy(heads)
            settings = {"mlp": dataclasses.asdict(cfg)}
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    report = {
        "model": model.to_json(),
        "kind": args.kind,
        "data": args.data,
        "heads": len(x),
        **settings,
        "train_rule": rates(None, x, y),
        "train_corrected": rates(model, x, y),
        "seconds": round(time.perf_counter() - t0, 1),
        "command": "python -m safflower_cli.fit_pick_model "
        + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(dumps_report(report))
    print(json.dumps({k: report[k] for k in ("kind", "heads", "train_rule", "train_corrected", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
