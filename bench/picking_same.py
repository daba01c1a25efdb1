"""Same picks, faster? The picking stage of one git revision against the working tree's, on recorded inputs.

    python bench/picking_same.py capture [--out runs/picking_inputs.pkl] [--data /work/main/data]
        [--weights pointsafnet] [--env-resets 30] [--force]
    python bench/picking_same.py check [--inputs runs/picking_inputs.pkl] [--base 105f5eb] [--repeats 3]
        [--json OUT [--force]]
    python bench/picking_same.py env [--base 105f5eb] [--resets 40] [--json OUT [--force]]

`capture` records the exact arguments `perception.pipeline.perceive` hands to `find_picking_points` (the
cleaned xyz, the labels, the view point(s), the `PickingConfig`) and to the stage step of the picking stage
(`perception.pipeline._stages`), on every cloud of `dev_real` and `dev_cultivars` (true labels and the
shipped segmenter, with the files' camera centres; true labels also without any camera centre) and on
`--env-resets` fresh perception resets of `SafflowerPick-v0` (realistic noise, shipped segmenter and true
labels), through the env's own calls.

`check` extracts `perception/` of `--base` (`git archive`) into a temporary folder, imports it and the
working tree's `perception/` side by side in one process (the two copies of the package swapped in
`sys.modules`), runs both on every recorded input and compares the picks: the same number and order of
results, the same `ok` (usable) flags, reasons, view sources and point counts per head; points, axes, ball
centres and centroids within `--tol` metres (unit for axes), confidences and expected errors within `--tol`.
With `--repeats` > 0 it then times the two picking stages (`find_picking_points` + `_stages`) on every
input, alternating base and tree, and reports the median ms per cloud per group and their ratio. Exit
status 1 when any pick differs.

`env` times the fresh perception resets of `SafflowerPick-v0` (4 bank entries as `bench/env_step.py`
builds them, realistic noise, shipped segmenter and true labels, torch at 1 thread) with `--base`'s picking
and with the working tree's, swapped before each of `--resets` resets and each seed reset with both (the
same cloud), in alternating order: the medians of the env's own `info["reset_time_s"]` per stage, their
ratio, and how many resets' targets differ (beyond 1e-9 m).

Both JSONs record `threads_env`, the BLAS thread variables (OPENBLAS_NUM_THREADS, OMP_NUM_THREADS) the run
had: with numpy's BLAS at its default of one thread per core, its worker threads compete with the other
sessions on a loaded 2-core machine, and back-to-back runs of the picking stage differed severalfold.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from revision_ab import (  # noqa: E402
    ROOT,
    add_check_and_env,
    emit,
    extract_perception,
    import_perception,
    refuse_overwrite,
)

DATASETS = ("dev_real", "dev_cultivars")


# ---------------------------------------------------------------------------------------------- capture


def _recorder(store: list[dict], group: str) -> contextlib.AbstractContextManager:
    """Patch `perception.pipeline`'s picking calls to record their arguments into `store`."""
    import perception.pipeline as pipe

    @contextlib.contextmanager
    def patched():
        real_find, real_stages = pipe.find_picking_points, pipe._stages

        def find(points, labels, cfg=None, view_point=None):
            store.append(
                {
                    "group": group,
                    "points": np.array(points, copy=True),
                    "labels": np.array(labels, copy=True),
                    "cfg": cfg,
                    "view_point": None if view_point is None else np.array(view_point, copy=True),
                }
            )
            return real_find(points, labels, cfg, view_point=view_point)

        def stages(dense, lab, picks, estimate, reference):
            store[-1]["stage_args"] = (np.array(dense, copy=True), bool(estimate), reference)
            return real_stages(dense, lab, picks, estimate, reference)

        pipe.find_picking_points, pipe._stages = find, stages
        try:
            yield
        finally:
            pipe.find_picking_points, pipe._stages = real_find, real_stages

    return patched()


def capture(args: argparse.Namespace) -> int:
    if args.out.exists() and not args.force:
        print(f"{args.out} exists; pass --force to replace it", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from perception.picking_eval import evaluate_clouds, list_split
    from perception.picking_types import PickingConfig
    from perception.segment import Segmenter

    cfg = PickingConfig(variant="corrected")
    seg = Segmenter.from_weights(args.weights)
    store: list[dict] = []
    for name in DATASETS:
        files = list_split(Path(args.data) / name, "test")
        for group, kw in (
            (f"{name}/true", {}),
            (f"{name}/true_no_camera", {"use_view_point": False}),
            (f"{name}/pointsafnet", {"segmenter": seg}),
        ):
            t = time.perf_counter()
            with _recorder(store, group):
                evaluate_clouds(files, cfg, **kw)
            print(f"{group}: {len(files)} clouds, {time.perf_counter() - t:.1f} s", file=sys.stderr)
    if args.env_resets > 0:
        import gymnasium as gym

        import safflower_env  # noqa: F401  (registers the env)
        from safflower_env.registration import ENV_ID

        for group, weights in (("env/pointsafnet", None), ("env/true", "ground_truth")):
            kw = {} if weights is None else {"weights": weights}
            env = gym.make(ENV_ID, plant_bank_size=4, target_source="perception", noise="realistic", **kw)
            for i in range(4):
                env.reset(seed=1000 + i, options={"bank_index": i})
            with _recorder(store, group):
                for i in range(args.env_resets):
                    env.reset(seed=i)
            env.close()
            print(f"{group}: {args.env_resets} resets", file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "wb") as f:
        pickle.dump(store, f)
    print(f"wrote {len(store)} inputs to {args.out}", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------------------------------- check


def _load_tree(root: Path) -> dict[str, Any]:
    """`perception`'s picking entry points imported from `root` (its own copy of the package)."""
    mods = import_perception(root, ("picking", "pipeline", "picking_types"))
    picking, pipeline, types = mods["picking"], mods["pipeline"], mods["picking_types"]
    return {"find": picking.find_picking_points, "stages": pipeline._stages, "cfg": types.PickingConfig}


def _cfg_for(tree: dict[str, Any], cfg: Any) -> Any:
    """The recorded config rebuilt as `tree`'s own `PickingConfig` (same field values; fields that `tree`'s
    class does not have, added after it, are left out)."""
    from dataclasses import fields

    known = {f.name for f in fields(tree["cfg"])}
    return tree["cfg"](**{f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name in known})


def _run(tree: dict[str, Any], rec: dict, cfg: Any) -> tuple[list, Any]:
    picks = tree["find"](rec["points"], rec["labels"], cfg, view_point=rec["view_point"])
    stages = None
    if "stage_args" in rec:
        dense, estimate, reference = rec["stage_args"]
        stages = tree["stages"](dense, rec["labels"], picks, estimate, reference)
    return picks, stages


_VECTORS = ("point", "axis", "ball_center", "filament_centroid", "fruit_ball_centroid")
_EXACT = ("ok", "reason", "view", "n_filament", "n_fruit_ball", "variant")


def _compare(a: list, b: list, tol: float) -> tuple[list[str], dict[str, float]]:
    """Differences between two pick lists (messages) and the largest deviation per quantity."""
    worst = {k: 0.0 for k in (*_VECTORS, "confidence", "expected_error_mm", "obb_extents")}
    if len(a) != len(b):
        return [f"{len(a)} picks vs {len(b)}"], worst
    msgs = []
    for i, (x, y) in enumerate(zip(a, b)):
        for k in _EXACT:
            if getattr(x, k) != getattr(y, k):
                msgs.append(f"pick {i}: {k} {getattr(x, k)!r} vs {getattr(y, k)!r}")
        for k in _VECTORS:
            worst[k] = max(worst[k], float(np.max(np.abs(np.asarray(getattr(x, k)) - getattr(y, k)))))
        worst["confidence"] = max(worst["confidence"], abs(x.confidence - y.confidence))
        ex, ey = x.expected_error_mm, y.expected_error_mm
        if (ex is None) != (ey is None):
            msgs.append(f"pick {i}: expected_error_mm {ex!r} vs {ey!r}")
        elif ex is not None:
            worst["expected_error_mm"] = max(worst["expected_error_mm"], abs(ex - ey))
        if (x.obb is None) != (y.obb is None):
            msgs.append(f"pick {i}: obb {x.obb!r} vs {y.obb!r}")
        elif x.obb is not None:
            gap = float(np.max(np.abs(x.obb.extents - y.obb.extents)))
            worst["obb_extents"] = max(worst["obb_extents"], gap)
    msgs += [f"{k} differs by {v:.3g}" for k, v in worst.items() if not v <= tol]
    return msgs, worst


def _threads_env() -> dict[str, str | None]:
    """The thread-count variables of the BLAS numpy uses (unset: None, i.e. one thread per core), which
    move the picking stage's timings on a loaded machine (the pick model's matrix products)."""
    return {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}


def _base_tree(rev: str, tmp: str) -> dict[str, Any]:
    """`_load_tree` of git revision `rev`'s `perception/`, extracted (`git archive`) into the folder `tmp`."""
    return _load_tree(extract_perception(rev, tmp))


def check(args: argparse.Namespace) -> int:
    if refuse_overwrite(args.json, args.force):
        return 2
    with open(args.inputs, "rb") as f:
        store = pickle.load(f)
    with tempfile.TemporaryDirectory() as tmp:
        base = _base_tree(args.base, tmp)
        tree = _load_tree(ROOT)
        groups: dict[str, dict[str, Any]] = {}
        bad = 0
        cfgs = [(_cfg_for(base, r["cfg"]), _cfg_for(tree, r["cfg"])) for r in store]
        for rec, (cb, ct) in zip(store, cfgs):
            g = groups.setdefault(rec["group"], {"clouds": 0, "picks": 0, "differ": 0, "worst": {}})
            pa, sa = _run(base, rec, cb)
            pb, sb = _run(tree, rec, ct)
            msgs, worst = _compare(pa, pb, args.tol)
            if sa != sb:
                msgs.append(f"stages {sa!r} vs {sb!r}")
            g["clouds"] += 1
            g["picks"] += len(pa)
            for k, v in worst.items():
                g["worst"][k] = max(g["worst"].get(k, 0.0), v)
            if msgs:
                g["differ"] += 1
                bad += 1
                if bad <= 10:
                    print(f"{rec['group']} #{g['clouds'] - 1}: " + "; ".join(msgs[:4]), file=sys.stderr)
        if args.repeats > 0:
            times: dict[str, dict[str, list[float]]] = {}
            for _ in range(args.repeats):
                for rec, (cb, ct) in zip(store, cfgs):
                    per = times.setdefault(rec["group"], {"base": [], "tree": []})
                    for name, code, cfg in (("base", base, cb), ("tree", tree, ct)):
                        t = time.perf_counter()
                        _run(code, rec, cfg)
                        per[name].append(time.perf_counter() - t)
            for name, per in times.items():
                mb, mt = float(np.median(per["base"])) * 1e3, float(np.median(per["tree"])) * 1e3
                ratio = round(mt / mb, 3)
                groups[name]["ms_median"] = {"base": round(mb, 3), "tree": round(mt, 3), "ratio": ratio}
                groups[name]["ms_total"] = {
                    "base": round(float(np.sum(per["base"])) * 1e3 / args.repeats, 1),
                    "tree": round(float(np.sum(per["tree"])) * 1e3 / args.repeats, 1),
                }
    for g in groups.values():
        g["worst"] = {k: float(f"{v:.3g}") for k, v in g["worst"].items()}
    out = {"base": args.base, "tree": "working tree", "tol": args.tol, "repeats": args.repeats}
    out["threads_env"] = _threads_env()
    out["groups"] = groups
    emit(out, args.json)
    print(f"{bad} of {len(store)} clouds differ", file=sys.stderr)
    return 1 if bad else 0


def env_ab(args: argparse.Namespace) -> int:
    """The env's fresh perception resets with the base's and the tree's picking (`find_picking_points`
    swapped in `perception.pipeline` before each reset; the same seeds, so the same clouds), alternating
    per reset in one env: per-stage medians of `info["reset_time_s"]` and the targets compared."""
    if refuse_overwrite(args.json, args.force):
        return 2
    import functools

    with tempfile.TemporaryDirectory() as tmp:
        base = _base_tree(args.base, tmp)
        _load_tree(ROOT)  # the tree's perception package, which the env imports below
    sys.path.insert(0, str(ROOT))
    import gymnasium as gym
    import torch

    import perception.pipeline as pipe
    import safflower_env  # noqa: F401  (registers the env)
    from safflower_env.registration import ENV_ID

    torch.set_num_threads(1)
    base_cfg = functools.lru_cache(maxsize=8)(lambda cfg: _cfg_for(base, cfg))

    def base_find(points, labels, cfg=None, view_point=None):  # the env hands over the tree's config class
        return base["find"](points, labels, base_cfg(cfg), view_point=view_point)

    finds = {"base": base_find, "tree": pipe.find_picking_points}
    out: dict[str, Any] = {"base": args.base, "env_id": ENV_ID, "resets": args.resets, "torch_threads": 1}
    out["threads_env"] = _threads_env()
    for group, kw in (("shipped", {}), ("true_labels", {"weights": "ground_truth"})):
        env = gym.make(ENV_ID, plant_bank_size=4, target_source="perception", noise="realistic", **kw)
        for i in range(4):
            env.reset(seed=1000 + i, options={"bank_index": i})
        stages: dict[str, dict[str, list[float]]] = {"base": {}, "tree": {}}
        differ = 0
        for i in range(args.resets):
            seen = {}
            for name in ("base", "tree") if i % 2 == 0 else ("tree", "base"):
                pipe.find_picking_points = finds[name]
                obs, info = env.reset(seed=i)
                seen[name] = (np.asarray(obs["observation"] if isinstance(obs, dict) else obs)[19:22], info)
                for k, v in info["reset_time_s"].items():
                    stages[name].setdefault(k, []).append(v)
            (ta, ia), (tb, ib) = seen["base"], seen["tree"]
            same = (
                np.allclose(ta, tb, rtol=0, atol=1e-9)
                and ia["perception_fallback"] == ib["perception_fallback"]
            )
            same = same and abs(ia.get("perception_error", 0.0) - ib.get("perception_error", 0.0)) <= 1e-9
            differ += not same
        pipe.find_picking_points = finds["tree"]
        env.close()
        med = {n: {k: round(float(np.median(v)) * 1e3, 3) for k, v in st.items()} for n, st in stages.items()}
        med["picking_ratio"] = round(med["tree"]["picking"] / med["base"]["picking"], 3)
        med["total_ratio"] = round(med["tree"]["total"] / med["base"]["total"], 3)
        med["targets_differ"] = differ
        out[group] = med
        print(group, json.dumps(med), file=sys.stderr)
    emit(out, args.json)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    cap = sub.add_parser("capture", help="record the picking stage's inputs")
    cap.add_argument("--out", type=Path, default=ROOT / "runs" / "picking_inputs.pkl")
    cap.add_argument("--data", type=Path, default=ROOT / "data")
    cap.add_argument("--weights", default="pointsafnet")
    cap.add_argument("--env-resets", type=int, default=30)
    cap.add_argument("--force", action="store_true")
    add_check_and_env(
        sub, inputs=ROOT / "runs" / "picking_inputs.pkl", base="105f5eb", tol=1e-9, resets=40,
        check_help="compare (and time) a revision's picks with the working tree's",
    )  # fmt: skip
    args = parser.parse_args(argv)
    return {"capture": capture, "check": check, "env": env_ab}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
