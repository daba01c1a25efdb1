"""The pick-model candidate against the shipped one on the development sets, by the rule of RULE.md.

    python docs/results/pick_model_cam_dev/compare.py [--candidate cam]

Reads `e2e_shipped.json`, `e2e_<candidate>.json` and `true_labels.json` of this folder (written by the
`bench/pick_model_dev.py` commands of README.md) and prints a Markdown table and the rule's verdict.
"""

from __future__ import annotations

import argparse
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))


def _load(name: str) -> dict:
    with open(os.path.join(HERE, name)) as f:
        return json.load(f)


def _sets(result: dict) -> list[str]:
    return [k for k in result if k.startswith("data/")]


def _count(row: dict, key: str = "within_5mm", heads: str = "heads") -> int:
    return round(row[key] * row[heads])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidate", default="cam")
    args = parser.parse_args()
    cand = args.candidate
    base, new, tl = _load("e2e_shipped.json"), _load(f"e2e_{cand}.json"), _load("true_labels.json")
    print(
        f"| set (end to end, PointSafNet) | heads | within 5 mm shipped | within 5 mm {cand} | "
        f"misses in least confident 10 % shipped | {cand} |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    total_b = total_c = cal_b = cal_c = 0
    loses = []
    for s in _sets(base):
        b, c = base[s]["shipped"], new[s][cand]
        nb, nc = _count(b), _count(c)
        cb, cc = b["confidence_calibration"], c["confidence_calibration"]
        total_b, total_c = total_b + nb, total_c + nc
        cal_b += cb["misses_in_least_confident_10pct"]
        cal_c += cc["misses_in_least_confident_10pct"]
        if nb - nc > max(1, 0.01 * b["heads"]):
            loses.append(s)
        print(
            f"| {s[5:]} | {b['heads']} | {nb} | {nc} | {cb['misses_in_least_confident_10pct']} of "
            f"{cb['n_misses']} | {cc['misses_in_least_confident_10pct']} of {cc['n_misses']} |"
        )
    print(f"| sum | | {total_b} | {total_c} | {cal_b} | {cal_c} |")
    print()
    print(f"| set (true labels) | heads | within 5 mm shipped | {cand} | tilted 30-60 shipped | {cand} |")
    print("|---|---:|---:|---:|---:|---:|")
    tilt_ok = True
    for s in _sets(tl):
        b, c = tl[s]["shipped"], tl[s][cand]
        print(
            f"| {s[5:]} | {b['heads']} | {100 * b['within_5mm']:.2f} | {100 * c['within_5mm']:.2f} | "
            f"{100 * b['tilted_30_60_within_5mm']:.2f} | {100 * c['tilted_30_60_within_5mm']:.2f} |"
        )
        if s.startswith("data/dev_cultivars"):
            for key in ("within_5mm", "tilted_30_60_within_5mm"):
                tilt_ok &= c[key] >= b[key] - 0.005
    checks = {
        "1 more heads within 5 mm end to end": total_c > total_b,
        "2 no set loses more than max(1, 1 %)": not loses,
        "3 cultivar sets, true labels, within 0.5 points": tilt_ok,
        "4 calibration misses not fewer": cal_c >= cal_b,
    }
    print()
    for k, v in checks.items():
        print(f"- {k}: {'yes' if v else 'no'}")
    lost = f" (loses: {', '.join(loses)})" if loses else ""
    print(f"- adopted: {'yes' if all(checks.values()) else 'no'}{lost}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
