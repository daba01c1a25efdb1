"""Error analysis of the picking misses on development sets (true labels); prints JSON.

For every visible harvestable head of each dataset's test split, the corrected rule alone and with a pick
model (`PickingConfig.pick_model`, default the shipped one) through `perception.picking_eval.evaluate_clouds`
(the env's perception call, the cloud's camera centre): whether each is within 5 mm, and the head's
categories: tilt from vertical (true axis), stage, visible points, the nearest other head's true picking
point, how the rule's head separation treated it (`split`: its points in two or more of the rule's heads,
each >= 20 % of them; `merged`: the rule's head holding most of its points is >= 20 % another head's points),
the error along the true axis vs across it (axial / lateral), and the ball's visible extent across the axis
(a size proxy). Counts of misses per category, against all heads of that category. Development seeds only:

    .venv/bin/python bench/pick_misses_dev.py data/dev_cultivars data/dev_cultivars2 [--model MODEL]
        [--json docs/results/pick_misses_dev.json --force]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from dataclasses import replace

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402

from perception.labels import FILAMENT, FRUIT_BALL  # noqa: E402
from perception.picking import PickingConfig, _is_clean, _separate  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split  # noqa: E402
from perception.validate import read_npz  # noqa: E402

TOL_MM = 5.0


def _bin(v: float, edges: tuple[float, ...], unit: str) -> str:
    for lo, hi in zip(edges[:-1], edges[1:]):
        if lo <= v < hi:
            return f"{lo:g}-{hi:g}{unit}"
    return f">={edges[-1]:g}{unit}" if v >= edges[-1] else f"<{edges[0]:g}{unit}"


def _separation(rec, inst: np.ndarray, cfg: PickingConfig) -> dict[int, str]:
    """Per head id: 'split', 'merged' or 'one' as the rule's separation treats its points (on a dense cloud,
    which the rule thins first, `perception.heads.thin_dense`, judged on the unthinned points: the thinned
    ones carry no instance ids)."""
    lab = rec.labels
    xyz = rec.points[:, :3].astype(np.float64)
    fm, bm = lab == FILAMENT, lab == FRUIT_BALL
    out: dict[int, str] = {}
    if not fm.any() or not bm.any():
        return out
    _, owner, ball_lab = _separate(xyz[fm], xyz[bm], cfg, _is_clean(xyz, cfg))
    rule_head = np.full(len(xyz), -1, np.int64)
    rule_head[np.flatnonzero(fm)] = owner
    rule_head[np.flatnonzero(bm)] = ball_lab
    organ = fm | bm
    for h in np.unique(inst[organ]):
        if h < 0:
            continue
        own = organ & (inst == h)
        groups = Counter(int(g) for g in rule_head[own] if g >= 0)
        if not groups:
            out[int(h)] = "unassigned"
            continue
        big = [g for g, n in groups.items() if n >= 0.2 * own.sum()]
        if len(big) >= 2:
            out[int(h)] = "split"
            continue
        g = groups.most_common(1)[0][0]
        in_g = organ & (rule_head == g)
        other = int((in_g & (inst != h)).sum())
        out[int(h)] = "merged" if other >= 0.2 * in_g.sum() else "one"
    return out


def analyse(data: str, model: str) -> list[dict]:
    files = list_split(data, "test")
    base = PickingConfig(variant="corrected")
    rule = evaluate_clouds(files, replace(base, pick_model=None))
    learned = evaluate_clouds(files, replace(base, pick_model=model))
    rows = []
    for path, r0, r1 in zip(files, rule, learned):
        d = read_npz(path)
        inst = np.asarray(d["instance"], np.int64)[r0.kept_index]
        ids = np.asarray(d["head_ids"], np.int64)
        sep = _separation(r0, inst, base)
        for k in np.flatnonzero(r0.visible & r0.harvestable):
            true_axis = r0.gt_axes[k] / max(float(np.linalg.norm(r0.gt_axes[k])), 1e-12)
            own = inst == ids[k]
            ball = r0.points[own & (r0.labels == FRUIT_BALL), :3].astype(np.float64)
            across = ball - ball.mean(axis=0) if len(ball) else np.zeros((0, 3))
            across = across - np.outer(across @ true_axis, true_axis)
            others = np.delete(r0.gt_points, k, axis=0)
            row = {
                "cloud": r0.name,
                "tilt_deg": float(np.degrees(np.arccos(np.clip(true_axis[2], -1, 1)))),
                "stage": int(r0.stages[k]),
                "points": int(own.sum()),
                "ball_points": int(len(ball)),
                "ball_extent_mm": float(2000 * np.quantile(np.linalg.norm(across, axis=1), 0.9))
                if len(ball) >= 3
                else 0.0,
                "neighbour_mm": float(np.linalg.norm(others - r0.gt_points[k], axis=1).min() * 1000)
                if len(others)
                else 1e9,
                "separation": sep.get(int(ids[k]), "unassigned"),
            }
            for tag, r in (("rule", r0), ("model", r1)):
                if r.match[k] < 0:
                    row[f"{tag}_mm"] = None
                    continue
                e = r.error[k] * 1000.0
                ax = float(e @ true_axis)
                row[f"{tag}_mm"] = float(np.linalg.norm(e))
                row[f"{tag}_axial_mm"] = abs(ax)
                row[f"{tag}_lateral_mm"] = float(np.linalg.norm(e - ax * true_axis))
                row[f"{tag}_expected_mm"] = r.usable[r.match[k]].expected_error_mm
            rows.append(row)
    return rows


def _hit(v: float | None) -> bool:
    return v is not None and v <= TOL_MM


def categories(rows: list[dict]) -> dict[str, object]:
    """Misses of the model (and of the rule) per category: {category: {value: [misses, heads]}}."""
    cats = {
        "tilt": lambda r: _bin(r["tilt_deg"], (0, 15, 30, 45, 60, 90), "deg"),
        "stage": lambda r: str(r["stage"]),
        "points": lambda r: _bin(r["points"], (0, 50, 100, 200, 400), ""),
        "ball_extent_mm": lambda r: _bin(r["ball_extent_mm"], (0, 15, 20, 25, 30), "mm"),
        "neighbour_mm": lambda r: _bin(r["neighbour_mm"], (0, 45, 60, 80, 120), "mm"),
        "separation": lambda r: r["separation"],
        "rule_vs_model": lambda r: f"rule_{'hit' if _hit(r['rule_mm']) else 'miss'}",
        "error_kind": lambda r: (
            "unmatched"
            if r["model_mm"] is None
            else ("lateral" if r["model_lateral_mm"] >= r["model_axial_mm"] else "axial")
        ),
    }
    out: dict[str, object] = {}
    for name, fn in cats.items():
        table: dict[str, list[int]] = {}
        for r in rows:
            t = table.setdefault(fn(r), [0, 0, 0])
            t[0] += not _hit(r["model_mm"])
            t[1] += not _hit(r["rule_mm"])
            t[2] += 1
        out[name] = {
            k: {"model_misses": v[0], "rule_misses": v[1], "heads": v[2]} for k, v in sorted(table.items())
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data", nargs="+", help="dataset folders (test split)")
    parser.add_argument("--model", default="shipped", help="pick model (shipped or a JSON)")
    parser.add_argument("--json", default=None, help="also write the result here")
    parser.add_argument("--force", action="store_true", help="replace an existing --json")
    args = parser.parse_args(argv)
    if args.json is not None and os.path.exists(args.json) and not args.force:
        print(f"error: {args.json} exists (pass --force to replace it)", file=sys.stderr)
        return 2
    rows = [dict(r, data=d) for d in args.data for r in analyse(d, args.model)]
    misses = [r for r in rows if not _hit(r["model_mm"])]
    exp_all = [r["model_expected_mm"] for r in rows if r.get("model_expected_mm") is not None]
    out = {
        "command": "python bench/pick_misses_dev.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "model": args.model,
        "heads": len(rows),
        "model_misses": len(misses),
        "rule_misses": sum(not _hit(r["rule_mm"]) for r in rows),
        "categories": categories(rows),
        "median_expected_mm_all": round(float(np.median(exp_all)), 2) if exp_all else None,
        "misses": [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()} for r in misses],
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.json is not None:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
