"""Write the README's result tables from the JSON files under docs/results/ (made by `make results`).

Every number in README.md between `<!-- BEGIN generated:NAME -->` and `<!-- END generated:NAME -->` comes from
here; run `python bench/readme_tables.py` (or `make results`) to regenerate them. A missing JSON leaves a
line saying which command makes it.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
CLASSES = ("filament", "fruit_ball", "leaf", "stem")
MODEL_NAMES = {
    "pointnet": "PointNet",
    "pointnet2": "PointNet++",
    "pointnet2_msg": "PointNet++-MSG",
    "pointsafnet": "PointSafNet",
}

TRAINING_RUNS = {
    "pointsafnet_stage1": "PointSafNet, first run",
    "pointsafnet_stage2": "PointSafNet, warm restart from the first run",
    "pointsafnet_stage3": "PointSafNet, second warm restart, from the first restart",
    "pointsafnet_stage4": "PointSafNet, fine-tune from the second restart on the training split plus 3200 "
    "random-cultivar views",
    **MODEL_NAMES,
    "pointnet2_xyz": "PointNet++ (xyz only)",
    "pointsafnet_xyz": "PointSafNet (xyz only)",
}
TRAINING_RUNS["pointsafnet"] = (
    "PointSafNet, fine-tune of the fourth stage on the same data with each organ's own light (shipped)"
)


def _load(name: str):
    path = RESULTS / name
    return json.loads(path.read_text()) if path.exists() else None


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.2f}"


def _ms(x, nd: int = 1) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def segmentation() -> str | None:
    res = _load("segmentation.json")
    if res is None:
        return None
    res = res if isinstance(res, list) else [res]
    head = ["Model", "Accuracy", *(f"IoU {c}" for c in CLASSES), "mIoU", "mIoU per cloud", "Params"]
    rows = [
        [
            _model_title(r),
            _pct(r["accuracy"]),
            *(_pct(r["iou"].get(c)) for c in CLASSES),
            f"**{_pct(r['miou'])}**",
            _pct(r["miou_per_cloud"]),
            f"{r['params']:,}",
        ]
        for r in res
    ]
    n = res[0].get("n_clouds")
    return (
        _table(head, rows)
        + f"\n\nPercent, on {n} held-out test clouds (`data/heldout_realistic`, seed 7000, realistic noise; "
        f"trained on the seed-1000 mix; {_votes(res)}). mIoU = class mean of IoUs from one confusion matrix "
        "over the split; "
        "mIoU per cloud = mean over clouds of each cloud's class-mean IoU (the paper's likely definition)."
    )


def density_matching() -> str | None:
    """Validation mIoU of every model with N points per cloud against density-matched samples."""
    fixed, matched = _load("segmentation_val_fixed.json"), _load("segmentation_val_matched.json")
    if fixed is None or matched is None:
        return None
    fixed = fixed if isinstance(fixed, list) else [fixed]
    matched = matched if isinstance(matched, list) else [matched]
    head = ["Model", "Val mIoU, N = 1024 always", "Val mIoU, density-matched", "Clouds given more points"]
    rows = [
        [
            _model_title(a),
            _pct(a["miou"]),
            f"**{_pct(b['miou'])}**",
            f"{b.get('density_matched_clouds', '–')} / {b['n_clouds']}",
        ]
        for a, b in zip(fixed, matched)
    ]
    spacing = next((r["reference_spacing_m"] for r in matched if r.get("reference_spacing_m")), None)
    ref = "–" if spacing is None else f"{1e3 * spacing:.2f} mm"
    return (
        _table(head, rows)
        + f"\n\nPercent, the {matched[0]['n_clouds']} clouds of the training data's own validation split "
        f"(`data/seg_train`, val), scored at the network's points; median training-sample spacing {ref}."
    )


def voting() -> str | None:
    """PointSafNet with 1, 2, 4, 8 votes on the validation split (`bench/voting.py`) and end-to-end picking
    on it with one vote and with the default."""
    res = _load("voting_val.json")
    if res is None:
        return None
    head = ["Votes", "mIoU, every point", "Accuracy, every point", "mIoU, network points", "s per cloud"]
    rows = [
        [
            f"**{r['votes']}**" if r["votes"] == res["default_votes"] else str(r["votes"]),
            _pct(r["every_point"]["miou"]),
            _pct(r["every_point"]["accuracy"]),
            _pct(r["network_points"]["miou"]),
            f"{r['every_point_s_per_cloud']:.3f}",
        ]
        for r in res["rows"]
    ]
    picks = []
    for name in ("picking_val_one_vote.json", "picking_val.json"):
        r = _load(name)
        if r is not None:
            k = r["votes"]
            picks.append(f"{k} vote{'s' if k > 1 else ''}: {_pct(r['success_rate'])} % of {r['n_gt']} heads "
                         f"within 5 mm, {_pct(r['false_pick_rate'])} % false picks")  # fmt: skip
    note = " End to end (`eval-picking --variant corrected`) on the same split: " + "; ".join(picks) + "."
    shifted = ""
    one = [_load(f) for f in ("one_vote_shifted.json", "one_vote_per_point_shifted.json",
                              "one_vote_picking_shifted_e2e.json")]  # fmt: skip
    full = [_load("segmentation_shifted.json"), _load("per_point_shifted_realistic.json"),
            _load("picking_shifted_e2e_corrected.json")]  # fmt: skip
    if all(r is not None for r in one + full):
        seg = next(r for r in full[0] if r["model"] == "pointsafnet" and r.get("channels") != "xyz")
        shifted = (
            f" On the shifted test set (`data/shifted_realistic`; reported, never used to choose), 1 → "
            f"{full[2]['votes']} votes: mIoU {_pct(one[0]['miou'])} → {_pct(seg['miou'])} at the network's "
            f"points, {_pct(one[1]['miou'])} → {_pct(full[1]['miou'])} at every point; heads within 5 mm "
            f"{_pct(one[2]['success_rate'])} → {_pct(full[2]['success_rate'])} %, false picks "
            f"{_pct(one[2]['false_pick_rate'])} → {_pct(full[2]['false_pick_rate'])} %."
        )
    return (
        _table(head, rows)
        + f"\n\nPercent, PointSafNet on the {res['n_clouds']} clouds of the training data's validation split "
        "(`data/seg_train`, val; the default, bold, was chosen here, never on a test set); seconds per cloud "
        "on one torch thread, cloud loading included." + (note if picks else "") + shifted
    )


def _votes(results: list[dict]) -> str:
    """How many votes (`--votes`) the evaluations in `results` labelled each cloud with."""
    k = sorted({r.get("votes", 1) for r in results})
    return " / ".join(map(str, k)) + (" vote" if k == [1] else " votes") + " per cloud"


def _model_title(r: dict) -> str:
    name = MODEL_NAMES.get(r["model"], r["model"])
    return f"{name} (xyz only)" if r.get("channels") == "xyz" else name


def cross_domain() -> str | None:
    """In-domain against shifted-domain segmentation per model, dense all-round clouds, picking end to end."""
    sets = {
        key: _load(f"segmentation{suffix}.json")
        for key, suffix in (
            ("in", ""),
            ("shift", "_shifted"),
            ("prim", "_primitives"),
            ("over", "_overcast"),
            ("ray", "_raycast"),
            ("dense", "_dense"),
            ("surface", "_surface"),
        )
    }
    if sets["in"] is None or sets["shift"] is None:
        return None
    head = ["Model", "In-domain mIoU", "min class IoU", "Shifted mIoU", *(f"shifted {c}" for c in CLASSES)]
    head += ["Overcast mIoU", "min class IoU", "Primitives mIoU", "min class IoU"]
    head += ["Ray-cast mIoU", "min class IoU"]
    head += ["Dense 12-view acc.", "Surface-sample acc."]
    by_key = {k: {(_model_title(r)): r for r in (v or [])} for k, v in sets.items()}
    rows = []
    for title, r in by_key["in"].items():
        s = by_key["shift"].get(title)
        d, f, p = by_key["dense"].get(title), by_key["surface"].get(title), by_key["prim"].get(title)
        o, c = by_key["over"].get(title), by_key["ray"].get(title)
        rows.append(
            [
                title,
                f"**{_pct(r['miou'])}**",
                _pct(min(r["iou"].values())),
                f"**{_pct(s['miou'])}**" if s else "–",
                *(_pct(s["iou"].get(c)) if s else "–" for c in CLASSES),
                f"**{_pct(o['miou'])}**" if o else "–",
                _pct(min(o["iou"].values())) if o else "–",
                f"**{_pct(p['miou'])}**" if p else "–",
                _pct(min(p["iou"].values())) if p else "–",
                f"**{_pct(c['miou'])}**" if c else "–",
                _pct(min(c["iou"].values())) if c else "–",
                _pct(d["accuracy"]) if d else "–",
                _pct(f["accuracy"]) if f else "–",
            ]
        )
    votes = _votes([r for v in sets.values() for r in (v or [])])
    pick = []
    for title, stem in (
        ("in-domain (seed 7000)", "picking_e2e_realistic"),
        ("shifted (seed 7100)", "picking_shifted_e2e"),
        ("overcast (seed 7500)", "picking_overcast_e2e"),
        ("primitives (seed 7300)", "picking_primitives_e2e"),
        ("ray-cast (seed 7600)", "picking_raycast_e2e"),
        ("dense (seed 7200)", "picking_dense_e2e"),
    ):
        r = _load(f"{stem}_corrected.json")
        g = _load(stem.replace("e2e", "gt") + "_corrected.json")
        if r is not None:
            gt = f", true labels {_pct(g['success_rate_at']['5mm'])} %" if g else ""
            pick.append(f"{title}: {_pct(r['success_rate_at']['5mm'])} % of {r['n_gt']} heads{gt}")
    n = {k: (v[0]["n_clouds"] if v else 0) for k, v in sets.items()}
    return _table(head, rows) + (
        f"\n\nPercent. In-domain: {n['in']} clouds of `data/heldout_realistic` (seed 7000, potted, single "
        f"view, randomised palette). Shifted: {n['shift']} clouds of `data/shifted_realistic` (seed 7100): "
        "the held-out variety `tall_spineless`, the held-out `glaucous` palette, `low_sun` light, the "
        "`shifted` camera response and another camera (848 × 480, 70° HFOV, 0.6–1.2 m); since the random "
        "cultivars and the wider training light came in, its plants' traits and its light lie (nearly) "
        "inside the training ranges (only the combination, palette, response and camera stay held out). "
        "Overcast: "
        f"{n['over']} clouds of `data/shifted_overcast` (seed 7500), defined after the training ranges were "
        "last changed: fresh random cultivars, the `glaucous` palette, an `overcast` sky outside the "
        "training light range, the `shifted` response and a close camera (1280 × 720, 0.35–0.5 m). "
        f"Primitives: {n['prim']} single-view clouds of another generator "
        "(`perception.data.synthetic_plant`: cylinder stems, flat elliptic leaves, sphere fruit balls, a "
        "point tuft from the ball's top, the picking point; Open3D hidden-point removal and Z² depth "
        "noise), never used in training. Ray-cast: "
        f"{n['ray']} clouds of `data/shifted_raycast` (seed 7600): random cultivars of the training ranges "
        "seen through another sensing path (`bench/raycast_source.py`: Open3D ray casting of the plant "
        "meshes by an ideal pinhole camera, Lambertian shading under a random sun, Z² depth noise; no "
        "MuJoCo, no camera response). Dense: "
        f"{n['dense']} photogrammetry-like 12-view clouds (`data/heldout_dense`); surface: {n['surface']} "
        "whole-surface samples (`data/heldout_surface`). Scored at the network's points (1024, more for a "
        f"sparse cloud: density matching; labelled with {votes}); mIoU from one confusion matrix per "
        "split. PointSafNet end to end "
        "(corrected rule, heads within 5 mm): " + ("; ".join(pick) or "–") + "." + _per_point_note()
    )


def _per_point_note() -> str:
    """PointSafNet scored at every point (`eval-seg --per-point`: as `safflower segment` labels them)."""
    sets = (("heldout_realistic", "in-domain"), ("shifted_realistic", "shifted"), ("heldout_dense", "dense"))
    parts = []
    for key, title in sets:
        r = _load(f"per_point_{key}.json")
        if r is not None:
            parts.append(f"{title} mIoU {_pct(r['miou'])}, accuracy {_pct(r['accuracy'])}")
    if not parts:
        return ""
    return (
        " PointSafNet at every point of each cloud (`eval-seg --per-point`: each point labelled as "
        "`safflower segment` labels it, from its nearest network point): " + "; ".join(parts) + "."
    )


SHIFT_FACTORS: tuple[tuple[str, str], ...] = (
    ("none", "none (in-domain settings)"),
    ("variety", "variety `tall_spineless`"),
    ("palette", "palette `glaucous`"),
    ("light", "light `low_sun`"),
    ("response", "camera response `shifted`"),
    ("camera", "camera 848 × 480, 70°, 0.6–1.2 m"),
)


def shift_factors() -> str | None:
    """PointSafNet on the shifted domain one factor at a time (`data/factor_*`), beside the whole shift."""
    rows = []
    for key, title in SHIFT_FACTORS:
        r = _load(f"factor_{key}.json")
        r = r[0] if isinstance(r, list) else r
        if r is not None:
            rows.append([title, f"**{_pct(r['miou'])}**", *(_pct(r["iou"].get(c)) for c in CLASSES)])
    whole = [r for r in (_load("segmentation_shifted.json") or []) if r["model"] == "pointsafnet"]
    if not rows:
        return None
    if whole:
        w = whole[0]
        rows.append(["all of them (`data/shifted_realistic`)", f"**{_pct(w['miou'])}**"])
        rows[-1] += [_pct(w["iou"].get(c)) for c in CLASSES]
    head = ["Shifted factor", "mIoU", *(f"IoU {c}" for c in CLASSES)]
    return _table(head, rows) + (
        "\n\nPercent, PointSafNet, 20 single-view clouds of 20 plants (seed 7400; potted unless the variety "
        "changes) per row, realistic depth noise; only the named setting of the shifted domain differs from "
        "the in-domain one; the last row is the whole shift (40 clouds of seed 7100). Diagnosis only: "
        "none of these sets is used for training or tuning."
    )


def training() -> str | None:
    runs = [(m, _load(f"training/{m}.json")) for m in TRAINING_RUNS]
    runs = [(m, r) for m, r in runs if r is not None]
    if not runs:
        return None
    head = [
        "Model",
        "Epochs run / planned",
        "Augment",
        "Train / val clouds",
        "Best epoch",
        "Val mIoU",
        "Wall time",
        "Threads",
        "Params",
    ]
    rows = []
    for m, r in runs:
        lr = r["config"].get("lr", 1e-3)
        rows.append(
            [
                TRAINING_RUNS[m],
                f"{r['epochs_run']} / {r['config']['epochs']}"
                + (" (time cap)" if r["stopped_by_max_minutes"] else "")
                + ("" if lr == 1e-3 else f", lr {lr:g}"),
                str(r["config"].get("augment", "basic")),
                f"{r['n_train']} / {r['n_val']}",
                str(r["best_epoch"]),
                _pct(r["best_val_miou"]),
                f"{r['wall_time_s'] / 60:.1f} min",
                str(r["machine"]["torch_threads"]),
                f"{r['params']:,}",
            ]
        )
    mach = runs[0][1]["machine"]
    return _table(head, rows) + (
        f"\n\nMachine: {mach['cpu_count']} CPU cores, torch {mach['torch']} (CPU), two trainings at a time "
        "(one per core), profile `cpu`, batch 8 × 1024 points, Adam lr 1e-3 unless shown (cosine over the "
        "planned epochs), weight decay 1e-4. The shipped PointSafNet is the fifth of the stages `make "
        "weights-pointsafnet` runs: the fourth, a fine-tune on `data/seg_train_plus` (the training split "
        "and the four random-cultivar sets of the pick model, linked by `python -m "
        "safflower_cli.merge_data`; validated on the same 216 clouds), then four epochs more on it with "
        "each organ's own brightness and saturation (`--augment transfer_organ`). Each of the first four "
        "stages had a higher validation mIoU than the one before it; the fifth was kept by the "
        "development-set rule of `docs/results/organ_light_dev` (its validation mIoU within 0.5 points)."
    )


PICKING_SETS = (
    ("40 plants, seed 7000", "picking", True),
    ("400 plants, seed 7001", "picking7001", True),
    ("40 plants, seed 7002, 3 cameras fused", "picking_fused3", False),
)
"""The picking held-out sets: (README label, results-file prefix, counted in the pooled single-view line)."""


def picking() -> str | None:
    runs = [
        ("GT labels, noise off", "gt_off"),
        ("GT labels, realistic noise", "gt_realistic"),
        ("PointSafNet, realistic noise (end to end)", "e2e_realistic"),
    ]
    head = ["Held-out set", "Labels, clouds", "Rule", "Heads", "≤ 3 mm", "≤ 5 mm", "≤ 10 mm"]
    head += ["Mean abs err x / y / z (mm)", "Median (mm)", "p90 (mm)", "False picks", "Not visible"]
    rows = []
    pooled: dict[str, list[int]] = {}
    for set_title, prefix, pool in PICKING_SETS:
        for title, stem in runs:
            for variant in ("paper", "corrected"):
                r = _load(f"{prefix}_{stem}_{variant}.json")
                if r is None:
                    continue
                at = r["success_rate_at"]
                e = r["mean_abs_error_mm"]
                if variant == "corrected" and pool:
                    hit, n = pooled.setdefault(title, [0, 0])
                    pooled[title] = [hit + round(at["5mm"] * r["n_gt"]), n + r["n_gt"]]
                rows.append(
                    [
                        set_title,
                        title,
                        variant,
                        str(r["n_gt"]),
                        _pct(at["3mm"]),
                        f"**{_pct(at['5mm'])}**",
                        _pct(at["10mm"]),
                        f"{e['x']:.2f} / {e['y']:.2f} / {e['z']:.2f}",
                        _ms(r["median_error_mm"], 2),
                        _ms(r["p90_error_mm"], 2),
                        str(r["false_picks"]),
                        str(r["not_visible"]),
                    ]
                )
    if not rows:
        return None
    both = "; ".join(f"{t}: {_pct(h / n)} % ({h} / {n})" for t, (h, n) in pooled.items() if n)
    small = _load("picking_gt_off_corrected.json")
    step = (
        f" One head of seed 7000's {small['n_gt']} (GT labels, noise off) is {100 / small['n_gt']:.2f} "
        "points of its rate."
        if small and small["n_gt"]
        else ""
    )
    return _table(head, rows) + (
        "\n\nPercent of the visible harvestable heads (≥ 20 filament and ≥ 20 fruit-ball points of the head "
        "in the cloud) whose picking point is matched (Hungarian) within the radius; no held-out seed was "
        "used for tuning. Seeds 7000 and 7001: one camera per cloud, as in the env. Seed 7002: three cameras "
        "around the plant fused into one cloud, the paper's multi-view capture (the corrected rule shifts "
        "along the mean view direction of the three cameras; 15 % of PointSafNet's training clouds are "
        "fused three-camera clouds). `paper` is the paper's rule exactly; `corrected` removes its view bias "
        f"(see Picking points). Seeds 7000 and 7001 together, corrected rule, ≤ 5 mm: {both}.{step}"
    )


PICK_MODEL_SETS = (
    ("in-domain, seed 7000", "picking_e2e_realistic_corrected", "heldout"),
    ("in-domain, seed 7001", "picking7001_e2e_realistic_corrected", "heldout7001"),
    ("shifted, seed 7100", "picking_shifted_e2e_corrected", "shifted"),
    ("overcast, seed 7500", "picking_overcast_e2e_corrected", "overcast"),
)
"""(title, the env's picking (the rule with the learned correction), the rule-only run's key)."""


def pick_model() -> str | None:
    """The learned per-head correction against the rule alone, held out and end to end, with the picks'
    confidence calibration (the share of the misses among the least confident 10 % of the usable picks)."""
    head = ["Held-out set (PointSafNet labels)", "Heads", "≤ 5 mm, rule alone", "≤ 5 mm, with the correction"]
    head += ["Misses in the least confident 10 %, rule alone", "with the correction"]
    rows = []
    for title, with_model, key in PICK_MODEL_SETS:
        r, a = _load(f"{with_model}.json"), _load(f"picking_rule_only_{key}_e2e.json")
        if r is None or a is None:
            continue

        def cal(x: dict) -> str:
            c = x.get("confidence_calibration") or {}
            if not c.get("n_misses"):
                return "no miss"
            return f"{c['misses_in_least_confident_10pct']} of {c['n_misses']}"

        rows.append(
            [title, str(r["n_gt"]), _pct(a["success_rate_at"]["5mm"]),
             f"**{_pct(r['success_rate_at']['5mm'])}**", cal(a), f"**{cal(r)}**"]
        )  # fmt: skip
    if not rows:
        return None
    return _table(head, rows) + (
        "\n\n`make results-eval` (`eval-picking` with and without `--pick-model none`). A miss is a usable "
        "pick farther than 5 mm from its head's true picking point, or a false pick; the least confident "
        "10 % are the usable picks of lowest `confidence` over the whole set."
    )


def per_stage() -> str | None:
    r = _load("picking7001_e2e_realistic_corrected.json")
    p = _load("picking7001_e2e_realistic_paper.json")
    if r is None or p is None:
        return None
    head = ["Stage", "Heads", "≤ 5 mm, paper rule", "≤ 5 mm, corrected", "Median err corrected (mm)"]
    rows = []
    for stage, s in r["per_stage"].items():
        ps = p["per_stage"].get(stage, {})
        rows.append(
            [
                stage,
                str(s.get("n_gt", 0)),
                _pct(ps.get("success_rate_at", {}).get("5mm")),
                _pct(s.get("success_rate_at", {}).get("5mm")),
                _ms(s.get("median_error_mm"), 2),
            ]
        )
    return _table(head, rows) + (
        "\n\nEnd to end (PointSafNet labels, realistic noise), per growth stage, over the visible heads of "
        "each stage, harvestable or not (decayed heads are never harvestable); the larger held-out set "
        "(400 plants, seed 7001)."
    )


def benches() -> str | None:
    lines = []
    plant = _load("bench_plant.json")
    if plant:
        for preset in ("potted", "field"):
            d = plant.get(preset)
            if d:
                lines.append(
                    f"| plant generation ({preset}) | {_ms(d['median_ms'])} ms median wall "
                    f"({_ms(d['cpu_median_ms'])} ms CPU), {d['faces_median']:,} faces, "
                    f"{d['heads_mean']:.1f} heads |"
                )
    data = _load("bench_dataset.json")
    if data:
        lines.append(
            f"| render one 640×480 RGB-D + segmentation frame | {_ms(data['render_ms_per_frame'])} ms "
            f"({_ms(data['render_cpu_ms_per_frame'])} ms CPU); "
            f"depth noise {_ms(data['noise_ms_per_frame'])} ms |"
        )
        lines.append(
            f"| labelled clouds/s, built scene (the env's path), 1 camera | noise on "
            f"{data['capture_clouds_per_s_noise_on']:.1f}, off {data['capture_clouds_per_s_noise_off']:.1f} |"
        )
        lines.append(
            "| `safflower dataset` clouds/s (plant + scene + render), noise on | 1 view/plant "
            f"{data['dataset_clouds_per_s_noise_on_views1_workers1']:.1f}, 4 views/plant "
            f"{data['dataset_clouds_per_s_noise_on_views4_workers1']:.1f} |"
        )
        if "workers2_speedup" in data:
            lines.append(
                f"| `safflower dataset --workers 2`, {data['workers_plants']} plants, 1 view | "
                f"{data['workers2_clouds_per_s']:.1f} clouds/s against {data['workers1_clouds_per_s']:.1f} "
                f"in one process: **{data['workers2_speedup']:.2f}×** (2 cores; llvmpipe renders with "
                "threads of its own) |"
            )
        if "ray_2cpu_s_per_plant" in data:
            lines.append(
                f"| `safflower dataset --ray`, local Ray with 2 CPUs, {data['ray_plants']} plants | "
                f"{data['ray_2cpu_s_per_plant']:.2f} s/plant against "
                f"{data['local_workers1_s_per_plant']:.2f} in one process: "
                f"**{data['ray_speed_vs_local']:.2f}×**; with Ray's start-up "
                f"({data['ray_init_s']:.1f} s) {data['ray_speed_vs_local_with_init']:.2f}× |"
            )
    vec = _load("bench_vector_env.json")
    if vec:
        for mode in ("state", "pointcloud"):
            single = vec.get(f"{mode}_single_steps_per_s")
            parts = [
                f"{kind} {n}: {vec[f'{mode}_{kind}_{n}_steps_per_s']:,.0f}"
                for kind in ("async", "subproc")
                for n in (1, 2, 4)
                if f"{mode}_{kind}_{n}_steps_per_s" in vec
            ]
            if single and parts:
                lines.append(
                    f"| vector envs, {mode} mode, steps/s summed over the spawned workers "
                    f"| one env {single:,.0f}; " + ", ".join(parts) + " |"
                )
    perc = _load("bench_perception.json")
    if perc:
        for m, d in perc["models"].items():
            lines.append(
                f"| {MODEL_NAMES.get(m, m)} inference, B=1 × 1024 | fast grouping "
                f"{_ms(d['fast']['inference_ms_median'])} ms, torch grouping "
                f"{_ms(d['torch']['inference_ms_median'])} ms, reference "
                f"{_ms(d['reference']['inference_ms_median'])} ms |"
            )
    env = _load("bench_env.json")
    if env:
        s = env["step"]
        pre = s.get("presampled_actions", {})
        lines.append(
            "| SafflowerPick-v0 step (state, oracle), `benchmark_step` | "
            f"{s['safflower_state_oracle_steps_per_s']:,.0f} steps/s = {s['ratio_vs_pusher']:.2f}× Pusher-v5 "
            f"({s['pusher_v5_steps_per_s']:,.0f}/s); "
            f"{s['ratio_vs_raw_physics']:.2f}× our raw `mj_step` limit |"
        )
        if pre:
            lines.append(
                "| same, actions sampled beforehand (the envs' own step cost) | "
                f"{pre['safflower_steps_per_s']:,.0f} steps/s = {pre['ratio_vs_pusher']:.2f}× Pusher-v5; "
                f"{pre['ratio_vs_raw_physics']:.2f}× raw |"
            )
        pol = s.get("scripted_policy_replay")
        if pol:
            lines.append(
                "| same, the scripted picker's motion replayed (what a policy pays; resets untimed) | "
                f"{pol['safflower_steps_per_s']:,.0f} steps/s = {pol['ratio_vs_pusher']:.2f}× Pusher-v5 "
                f"(its presampled random episodes); {pol['ratio_vs_raw_physics']:.2f}× raw |"
            )
            if "contacts_off_steps_per_s" in pol:
                lines.append(
                    "| same replay with MuJoCo's contacts disabled (not a valid simulation: what collision "
                    f"and contact cost) | {pol['contacts_off_steps_per_s']:,.0f} steps/s = "
                    f"{pol['contacts_off_ratio_vs_pusher']:.2f}× Pusher-v5 |"
                )
            sen = s.get("plant_contact_sensed")
            if sen:
                what = (
                    '`SafflowerPick-v1` (by default `plant_contact="sensed"`: the plant yields freely, its '
                    'contacts found once per step; `fruit_ball_collider="sphere"`)'
                    if sen.get("env") == "SafflowerPick-v1"
                    else '`plant_contact="sensed"` (opt-in: the plant yields freely, its contacts found once '
                    "per step)"
                )
                lines.append(
                    f"| {what}, the scripted picker's own motion replayed | "
                    f"{sen['scripted_replay_steps_per_s']:,.0f} steps/s = "
                    f"**{sen['scripted_replay_ratio_vs_pusher']:.2f}×** Pusher-v5, "
                    f"{sen['scripted_replay_vs_compliant']:.2f}× v0; presampled actions "
                    f"{sen['presampled_steps_per_s']:,.0f} steps/s = "
                    f"**{sen['presampled_ratio_vs_pusher']:.2f}×** Pusher-v5 |"
                )
            site = s.get("controller_site")
            if site:
                what = (
                    '`SafflowerPick-v2` (v1 with `controller="site"` by default: MuJoCo servos on the TCP '
                    "site, no Python IK)"
                    if site.get("env") == "SafflowerPick-v2"
                    else 'same v1 with `controller="site"` (opt-in: MuJoCo servos on the TCP site, no Python '
                    "IK)"
                )
                lines.append(
                    f"| {what}, its own scripted episodes replayed | "
                    f"{site['scripted_replay_steps_per_s']:,.0f} steps/s = "
                    f"**{site['scripted_replay_ratio_vs_pusher']:.2f}×** Pusher-v5, "
                    f"{site['scripted_replay_vs_ik']:.2f}× v1 (the IK); presampled actions "
                    f"{site['presampled_steps_per_s']:,.0f} steps/s = "
                    f"**{site['presampled_ratio_vs_pusher']:.2f}×** Pusher-v5 |"
                )
            coarse = s.get("coarse_step")
            if coarse:
                lines.append(
                    f"| `SafflowerPick-v3` (v2 with `frame_skip={coarse['frame_skip']}` by default: "
                    f"{coarse['frame_skip']} physics substeps of {coarse['timestep_s'] * 1e3:.1f} ms per "
                    "control step instead of 5 of 10 ms), its own scripted episodes replayed | "
                    f"{coarse['scripted_replay_steps_per_s']:,.0f} steps/s = "
                    f"**{coarse['scripted_replay_ratio_vs_pusher']:.2f}×** Pusher-v5, "
                    f"{coarse['scripted_replay_vs_v2']:.2f}× v2; presampled actions "
                    f"{coarse['presampled_steps_per_s']:,.0f} steps/s = "
                    f"**{coarse['presampled_ratio_vs_pusher']:.2f}×** Pusher-v5 |"
                )
            if "no_plant_collision_steps_per_s" in pol:
                lines.append(
                    "| same replay, no arm-plant pair ever tested (the arm still meets floor and pot; not a "
                    "valid task: the ceiling of any plant collision model) | "
                    f"{pol['no_plant_collision_steps_per_s']:,.0f} steps/s = "
                    f"{pol['no_plant_collision_ratio_vs_pusher']:.2f}× Pusher-v5 |"
                )
            if "analytic_colliders_steps_per_s" in pol:
                lines.append(
                    "| same replay, every ellipsoid and colliding cylinder made a box and the midphase on "
                    "(another physics: what cheaper colliders could win) | "
                    f"{pol['analytic_colliders_steps_per_s']:,.0f} steps/s = "
                    f"{pol['analytic_colliders_ratio_vs_pusher']:.2f}× Pusher-v5 |"
                )
        eps = env.get("episodes")
        if eps:
            names = {
                "perception": "perception targets, fresh sensing every reset",
                "perception_cached": f"perception targets, `perception_cache={eps.get('cache_slots', 4)}`",
                "oracle": "oracle targets",
            }
            for version in ("v0", "v1", "v2", "v3"):
                parts = []
                for key, label in names.items():
                    row = eps.get(f"{version}_{key}")
                    if row:
                        extra = f", {row['vs_oracle']:.2f}× oracle" if "vs_oracle" in row else ""
                        parts.append(
                            f"{label} {row['steps_per_s']:,.0f} steps/s = "
                            f"**{row['ratio_vs_pusher']:.2f}×**{extra}"
                        )
                if parts:
                    lines.append(
                        f"| SafflowerPick-{version} whole episodes, reset included (the scripted picker's "
                        f"~{eps[f'{version}_oracle']['mean_episode_steps']:.0f}-step episodes replayed) vs "
                        f"Pusher-v5's 100-step episodes ({eps['pusher_v5_steps_per_s']:,.0f} steps/s) | "
                        + "; ".join(parts)
                        + " |"
                    )
        pc = env.get("pointcloud")
        if pc:
            lines.append(
                '| SafflowerPick-v0 step, `obs_mode="pointcloud"` (1024 points every 5 steps, realistic '
                "noise), the scripted picker's motion replayed | "
                f"{pc['reuse_policy_steps_per_s']:,.0f} steps/s reusing the static scene "
                f"({pc['reuse_pre_steps_per_s']:,.0f}/s random actions); "
                f"{pc['full_policy_steps_per_s']:,.0f}/s with a full render each time: "
                f"**{pc['reuse_vs_full_policy']:.2f}×** |"
            )
            if "v3_reuse_policy_steps_per_s" in pc:
                lines.append(
                    '| SafflowerPick-v3 step, `obs_mode="pointcloud"` (the same sensing; its own scripted '
                    "episodes replayed) | "
                    f"{pc['v3_reuse_policy_steps_per_s']:,.0f} steps/s reusing the static scene "
                    f"({pc['v3_reuse_pre_steps_per_s']:,.0f}/s random actions): "
                    f"**{pc['v3_vs_v0_reuse_policy']:.2f}×** v0's |"
                )
        for key, val in env.items():
            if key.startswith("reset_") and isinstance(val, dict) and "reset_wall_ms" in val:
                ms = val["reset_wall_ms"]
                lines.append(
                    f"| reset, {key[6:].replace('_', ' ')} | "
                    f"{ms['median']:.1f} ms median, p90 {ms['p90']:.1f} |"
                )
        reach = env.get("reachability")
        if reach:
            lines.append(
                f"| reachable harvestable heads | {reach['reachable']} of {reach['harvestable']} "
                f"({reach['plants']} plants, {reach['check']} check"
                + (
                    f"; {reach['blade_aligned']} with the blades turned to the head"
                    if "blade_aligned" in reach
                    else ""
                )
                + ") |"
            )
    if not lines:
        return None
    return "| measure | result |\n|---|---|\n" + "\n".join(lines)


def scripted() -> str | None:
    rows = []
    runs = [(f"scripted_{src}.json", src, "head") for src in ("oracle", "perception")]
    runs += [(f"scripted_home_{src}.json", src, "home") for src in ("oracle", "perception")]
    for version in ("v2", "v3"):
        runs += [
            (f"scripted_{s}_{version}.json", f"{s}, SafflowerPick-{version}", "head")
            for s in ("oracle", "perception")
        ]
    for name, src, tool in runs:
        r = _load(name)
        if r is None:
            continue
        c = r["contacts"]
        mean = {k: sum(v) / max(len(v), 1) for k, v in c.items()}
        tool = r.get("tool_orientation", tool)
        rows.append(
            [
                src,
                "turned to the head" if tool == "head" else "home (level blades)",
                str(r["episodes"]),
                _pct(r["success_rate"]),
                f"**{_pct(r['harvest_success_rate'])}**",
                _pct(r["false_pick_rate"]) if "false_pick_rate" in r else "–",
                _ms(r["mean_true_error_mm"], 2),
                _pct(r.get("no_filament_before_neck_rate")),
                _pct(r.get("no_any_filament_before_neck_rate")),
                f"{mean.get('filament', 0):.2f} / {mean.get('stem', 0):.2f} / {mean.get('leaf', 0):.2f}",
                _ms(r["mean_steps"], 1),
                _ms(r["wall_s"], 1),
            ]
        )
    if not rows:
        return None
    head = [
        "Targets",
        "Tool orientation",
        "Episodes",
        "Success (vs target)",
        "Harvest success (vs truth)",
        "False picks",
        "Mean true error (mm)",
    ]
    head += [
        "No target-tuft contact before the neck",
        "No contact with any tuft before the neck",
        "Contact steps/episode filament / stem / leaf",
        "Steps",
        "Wall (s)",
    ]
    return _table(head, rows)


def harvest() -> str | None:
    rows = []
    cut = heads = false_eps = episodes = 0  # over the perception runs
    names = {
        "perception": "perception, 1 camera (`single`)",
        "perception_single_wrist": "perception, 1 camera + wrist camera (`single_wrist`, the default)",
        "perception_rig3": "perception, 3 cameras (`rig3`)",
        "oracle": "oracle",
        "perception_single_wrist|_v2": "perception, `single_wrist`, **SafflowerHarvest-v2** (site servos)",
        "perception_single_wrist|_v3": "perception, `single_wrist`, **SafflowerHarvest-v3** (coarser step)",
    }
    for key, name in names.items():
        src, _, suffix = key.partition("|")
        for bank in (1, 2):
            r = _load(f"harvest_{src}_bank{bank}{suffix}.json")
            if r is None:
                continue
            tph = r.get("sim_time_per_head_s")
            if src.startswith("perception"):
                cut, heads = cut + r["heads_harvested"], heads + r["harvestable_heads"]
                false_eps += round(r["false_cut_episode_rate"] * r["episodes"])
                episodes += r["episodes"]
            rows.append(
                [
                    name,
                    str(r.get("bank_seed", bank)),
                    str(r["episodes"]),
                    f"{r['heads_harvested']} / {r['harvestable_heads']}",
                    f"**{_pct(r['harvest_rate'])}**",
                    _pct(r["false_cut_episode_rate"]),
                    _pct(r["damaged_rate"]),
                    str(r["empty_cuts"]),
                    "–" if tph is None else f"{tph:.2f}",
                    _ms(r["wall_s"], 1),
                ]
            )
    if not rows:
        return None
    head = [
        "Targets",
        "Bank seed",
        "Episodes (plants)",
        "Heads cut / harvestable",
        "Harvest rate",
        "Episodes with a false cut",
        "Damaged heads (of harvestable)",
        "Empty cuts",
        "Sim. time per head (s)",
        "Wall (s)",
    ]
    total = (
        f"\n\nThe perception runs together: {cut} of {heads} harvestable heads cut ({_pct(cut / heads)} %), "
        f"{false_eps} of {episodes} episodes with a false cut."
        if episodes
        else ""
    )
    return _table(head, rows) + total


HARVEST_RUNS = (
    ("ppo_demos", "**PPO from behaviour cloning of 100 scripted demonstrations** (the recipe)"),
    ("ppo", "PPO, no demonstrations"),
    ("sac", "SAC, no demonstrations"),
    ("sac_demos", "SAC from the same demonstrations (`DemoSAC`)"),
    ("ppo_demos_perception", "The recipe trained on perception targets (`perception_cache=4`)"),
)
"""The harvest baselines of `make agent-harvest` (run folder names under docs/results/harvest_rl/)."""


def harvest_rl() -> str | None:
    """The harvest baselines: held-out and training plants, oracle and perception targets."""
    rows = []
    for name, title in HARVEST_RUNS:
        summary = _load(f"harvest_rl/{name}/summary.json")
        if summary is None:
            continue
        evals = {
            key: _load(f"harvest_rl/{name}/eval_{key}.json")
            for key in ("heldout_oracle", "heldout_perception", "train_oracle")
        }

        def cell(e: dict | None, full: bool = False) -> str:
            if e is None:
                return "-"
            rate = f"**{_pct(e['harvest_rate'])}**"
            if not full:
                return rate
            return f"{e['heads_harvested']} / {e['harvestable_heads']} = {rate}"

        held, perc = evals["heldout_oracle"], evals["heldout_perception"]
        demo = summary.get("demo_steps")
        steps = f"{summary['steps']:,}" + (f" ({demo:,} demo)" if demo else "")
        rows.append([
            title, steps, f"{summary['wall_s_total'] / 60:.0f} min",
            cell(held, full=True), "-" if held is None else _pct(held["false_cut_episode_rate"]),
            cell(evals["heldout_perception"]), "-" if perc is None else _pct(perc["false_cut_episode_rate"]),
            cell(evals["train_oracle"]),
        ])  # fmt: skip
    if not rows:
        return None
    head = [
        "Agent", "Env steps", "Wall (train)", "Held-out plants, oracle: heads cut", "False-cut episodes (%)",
        "Held-out, perception targets", "False-cut episodes, perception (%)", "Training plants, oracle",
    ]  # fmt: skip
    return _table(head, rows)


def sac_her() -> str | None:
    runs = [(k, _load(f"sac_her/summary_{k}.json")) for k in ("seed0", "seed1")]
    runs = [(k, r) for k, r in runs if r]
    if not runs:
        return None
    cfgs = [_load(f"sac_her/config_{k}.json") for k, _ in runs]
    per_eval = sorted({str(c["eval_episodes"]) for c in cfgs if c and "eval_episodes" in c}) or ["?"]
    head = [
        "Run",
        "Steps",
        "Wall time",
        "Steps/s",
        f"Eval success vs steps ({'/'.join(per_eval)} episodes each)",
    ]
    rows = []
    for k, r in runs:
        curve = ", ".join(
            f"{t // 1000}k: {100 * x:.0f} %" for t, x in zip(r["eval_timesteps"], r["eval_success_rate"])
        )
        rows.append([f"SAC + HER, {k}", f"{r['steps']:,}", f"{r['wall_s_total'] / 60:.1f} min",
                     f"{r['steps_per_s_this_part']:.0f}", curve])  # fmt: skip
    out = _table(head, rows)
    for src in (
        "oracle",
        "perception",
        "train_oracle",
        "oracle_v2",
        "perception_v2",
        "oracle_v3",
        "perception_v3",
    ):
        e = _load(f"sac_her/eval100_seed0_{src}.json")
        if e:
            bank = e["env_kwargs"].get("bank_seed", 0)
            plants = e.get("plants") or len({p.get("bank_index") for p in e["per_episode"]})
            where = "training plants" if src.startswith("train") else "plants never trained on"
            targets = src.replace("train_", "").split("_v")[0]
            env = ""
            if e.get("trained_on") and e.get("env_id") != e["trained_on"]:
                env = f", on {e['env_id']} (trained on {e['trained_on']}: `--env-version`)"
            out += (
                f"\n\nseed0 final model, {e['episodes']} episodes on {plants} {where} (bank seed {bank}), "
                f"{targets} targets{env} (`safflower eval-agent`): success "
                f"{_pct(e['success_once'])} %, harvest success {_pct(e['harvest_success'])} %, "
                + (f"false picks {_pct(e['false_pick_rate'])} %, " if "false_pick_rate" in e else "")
                + f"mean episode length {e['episode_len']:.1f} steps."
            )
    return out


def setup_times() -> str | None:
    r = _load("setup_times.json")
    if r is None:
        return None

    def dur(sec: float) -> str:
        return f"{sec:.0f} s" if sec < 120 else f"{sec / 60:.1f} min"

    return (
        f"On this {r['cpus']}-core machine, from a fresh clone: `make test` takes {dur(r['make_test_s'])} "
        f"(creating `.venv` and installing included; {r['tests']}), then `make demo` "
        f"{dur(r['make_demo_after_test_s'])} (measured by `bash bench/clean_clone.sh`). A first `make demo` "
        "on its own also does the set-up."
    )


SECTIONS: dict[str, tuple[Callable[[], str | None], str]] = {
    "setup_times": (setup_times, "bash bench/clean_clone.sh"),
    "sac_her": (sac_her, "make agent"),
    "segmentation": (segmentation, "make results"),
    "cross_domain": (cross_domain, "make results"),
    "density_matching": (density_matching, "make results"),
    "voting": (voting, "make results"),
    "shift_factors": (shift_factors, "make results"),
    "training": (training, "make -j2 weights"),
    "picking": (picking, "make results"),
    "per_stage": (per_stage, "make results"),
    "pick_model": (pick_model, "make results"),
    "benches": (benches, "make results"),
    "scripted": (scripted, "make results"),
    "harvest": (harvest, "make results"),
    "harvest_rl": (harvest_rl, "make agent-harvest"),
}


def render(readme: str) -> str:
    """README text with every generated block replaced."""
    for name, (fn, cmd) in SECTIONS.items():
        pattern = re.compile(
            rf"(<!-- BEGIN generated:{name} -->\n).*?(<!-- END generated:{name} -->)", flags=re.DOTALL
        )
        body = fn() or f"_Not generated yet: run `{cmd}`._"
        readme = pattern.sub(lambda m, body=body: m.group(1) + body + "\n" + m.group(2), readme)
    return readme


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", default=str(ROOT / "README.md"))
    args = parser.parse_args()
    path = Path(args.readme)
    path.write_text(render(path.read_text()))
    print(f"updated {path}")


if __name__ == "__main__":
    main()
