"""Shipped -> candidate tables of this folder's JSONs and the adoption rule of its README (markdown).

    python docs/results/organ_light_dev/compare.py [--candidate organ_s8]

Reads beside this file `e2e4_big_NAME.json`, `e2e4_big2_NAME.json` (`bench/rule_dev.py --votes 4` on
dev_shifted_big / dev_shifted_big2), `e2e_NAME.json` (`bench/rule_dev.py`, 1 vote, the six development sets)
and `seg_NAME_SET.json` (`safflower eval-seg`); the shipped weights' from the same commands: dev_shifted_big
`../shifted_big_dev/e2e_shipped_votes4.json`, dev_shifted_big2 `e2e4_big2_shipped.json` here, the rest
`../finetune_cam_dev/e2e_base.json` and `seg_base_SET.json` there.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
CAM = HERE.parent / "finetune_cam_dev"
SEG_SETS = ("dev_shifted", "dev_overcast", "dev_close2", "dev_cultivars", "dev_far", "dev_real", "seg_train")
MAX_LOSS = 0.005  # mIoU (0.5 points)


def _rows(path: Path) -> dict[str, dict]:
    return {k: v for k, v in json.loads(path.read_text()).items() if isinstance(v, dict) and "heads" in v}


def _hits(row: dict) -> int:
    return round(row["heads"] * row["within_5mm"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidate", default="organ_s8")
    args = parser.parse_args(argv)
    c = args.candidate
    big = (
        _rows(HERE.parent / "shifted_big_dev" / "e2e_shipped_votes4.json"),
        _rows(HERE / f"e2e4_big_{c}.json"),
    )
    big2 = (_rows(HERE / "e2e4_big2_shipped.json"), _rows(HERE / f"e2e4_big2_{c}.json"))
    dev = (_rows(CAM / "e2e_base.json"), _rows(HERE / f"e2e_{c}.json"))
    seg = {s: (json.loads((CAM / f"seg_base_{s}.json").read_text())["miou"],
               json.loads((HERE / f"seg_{c}_{s}.json").read_text())["miou"]) for s in SEG_SETS}  # fmt: skip
    print(f"| end to end, heads within 5 mm (false picks) | heads | shipped | {c} |\n|---|---:|---:|---:|")
    for name, (b, k) in (("4 votes", big), ("4 votes", big2), ("1 vote", dev)):
        for s, row in b.items():
            print(
                f"| {s} ({name}) | {row['heads']} | {_hits(row)} ({row['false_picks']}) "
                f"| {_hits(k[s])} ({k[s]['false_picks']}) |"
            )
    sums = [sum(_hits(r) for r in side.values()) for side in dev]
    heads = sum(r["heads"] for r in dev[0].values())
    print(f"| six development sets, sum (1 vote) | {heads} | {sums[0]} | {sums[1]} |")
    print(f"\n| set (test split; seg_train: val) | mIoU shipped | mIoU {c} | change |\n|---|---:|---:|---:|")
    for s, (b, k) in seg.items():
        print(f"| {s} | {100 * b:.2f} | {100 * k:.2f} | {100 * (k - b):+.2f} |")
    (b1,), (k1,) = big[0].values(), big[1].values()
    (b2,), (k2,) = big2[0].values(), big2[1].values()
    checks = {
        "a. dev_shifted_big: >= 492 heads, false picks <= the shipped weights'": _hits(k1) >= 492
        and k1["false_picks"] <= b1["false_picks"],
        "b. dev_shifted_big2: >= the shipped weights' + 7 heads": _hits(k2) >= _hits(b2) + 7,
        "c. six development sets (1 vote): >= the shipped weights' sum": sums[1] >= sums[0],
        "d. no set loses more than 0.5 mIoU": all(k - b >= -MAX_LOSS for b, k in seg.values()),
    }
    print()
    for what, ok in checks.items():
        print(f"- {what}: {'yes' if ok else 'NO'}")
    print(f"- adopted: {'yes' if all(checks.values()) else 'no'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
