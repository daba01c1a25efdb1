"""Base -> candidate tables of this folder's JSONs and the adoption rule fixed before the run (markdown).

    python docs/results/finetune_cam_dev/compare.py [--base base] [--candidate cam]

Reads `seg_NAME_SET.json` (`safflower eval-seg`) and `e2e_NAME.json` (`bench/rule_dev.py`) beside this file.
The rule: the candidate wins if its mIoU is higher on dev_shifted, dev_overcast and dev_close2, its heads
within 5 mm summed over the end-to-end dev sets are not fewer, and no set (val included) loses more than 0.5
mIoU.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
SEG_SETS = ("dev_shifted", "dev_overcast", "dev_close2", "dev_cultivars", "dev_far", "dev_real", "seg_train")
MUST_GAIN = ("dev_shifted", "dev_overcast", "dev_close2")
MAX_LOSS = 0.005  # mIoU (0.5 points)


def _load(name: str) -> tuple[dict[str, dict], dict[str, dict]]:
    """(eval-seg JSON per set, end-to-end row per set) of the weights `name`."""
    seg = {s: json.loads((HERE / f"seg_{name}_{s}.json").read_text()) for s in SEG_SETS}
    e2e = json.loads((HERE / f"e2e_{name}.json").read_text())
    return seg, {k: v for k, v in e2e.items() if isinstance(v, dict) and "heads" in v}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", default="base")
    parser.add_argument("--candidate", default="cam")
    args = parser.parse_args(argv)
    (bs, be), (cs, ce) = _load(args.base), _load(args.candidate)
    print(f"| set (test split; seg_train: val) | mIoU {args.base} | mIoU {args.candidate} | change |")
    print("|---|---:|---:|---:|")
    delta = {}
    for s in SEG_SETS:
        b, c = bs[s]["miou"], cs[s]["miou"]
        delta[s] = c - b
        print(f"| {s} | {100 * b:.2f} | {100 * c:.2f} | {100 * (c - b):+.2f} |")
    print(f"\n| dev_shifted class | IoU {args.base} | IoU {args.candidate} |\n|---|---:|---:|")
    for k, b in bs["dev_shifted"]["iou"].items():
        print(f"| {k} | {100 * b:.2f} | {100 * cs['dev_shifted']['iou'][k]:.2f} |")
    print(f"\n| end to end | heads | within 5 mm {args.base} | within 5 mm {args.candidate} |")
    print("|---|---:|---:|---:|")
    nb = nc = 0
    for s, row in be.items():
        hb = round(row["heads"] * row["within_5mm"])
        hc = round(ce[s]["heads"] * ce[s]["within_5mm"])
        nb, nc = nb + hb, nc + hc
        pb, pc = 100 * row["within_5mm"], 100 * ce[s]["within_5mm"]
        print(f"| {s} | {row['heads']} | {hb} ({pb:.2f} %) | {hc} ({pc:.2f} %) |")
    print(f"| sum | {sum(r['heads'] for r in be.values())} | {nb} | {nc} |")
    checks = {
        "higher mIoU on " + ", ".join(MUST_GAIN): all(delta[s] > 0 for s in MUST_GAIN),
        "heads within 5 mm summed not fewer": nc >= nb,
        "no set loses more than 0.5 mIoU": all(d >= -MAX_LOSS for d in delta.values()),
    }
    print()
    for what, ok in checks.items():
        print(f"- {what}: {'yes' if ok else 'NO'}")
    print(f"- passes the adoption rule: {'yes' if all(checks.values()) else 'no'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
