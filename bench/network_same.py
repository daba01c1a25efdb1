"""Same labels, faster? The preprocessing + network stage of one git revision against the working tree's.

    python bench/network_same.py capture [--out runs/network_inputs.pkl] [--data /work/main/data]
        [--dev 60] [--env-resets 30] [--force]
    python bench/network_same.py check [--inputs runs/network_inputs.pkl] [--base a5c4487] [--repeats 3]
        [--json OUT [--force]]
    python bench/network_same.py env [--base a5c4487] [--resets 30] [--json OUT [--force]]

`capture` records the inputs of the env's perception call `perception.pipeline.perceive` (the raw sensed
cloud and a copy of the generator it is handed) on `--env-resets` fresh perception resets of
`SafflowerPick-v2` (4 bank entries, realistic noise, the shipped segmenter), and `--dev` clouds of
`dev_real` and `dev_cultivars` (test splits, evenly spread; cloud i with ``default_rng(i)``).

`check` extracts `perception/` of `--base` (`git archive`) into a temporary folder, imports it and the
working tree's `perception/` side by side in one process (the two copies of the package swapped in
`sys.modules`), and runs each input the way `perceive` does: `preprocess` (the env's config, random
network sampling) on the cloud, then the shipped `Segmenter.predict_sampled` on the cleaned cloud with the
same generator, both at torch 1 thread. It compares the preprocessing's kept rows, status and sample rows
(identical), the network's sampled rows and every point's label (identical) and the logits of the same
pass (within `--tol`). With `--repeats` > 0 it then times `preprocess` and `predict_sampled` on every input,
alternating base and tree, and reports the median ms per cloud and their ratio per group. Exit status 1
when any output differs.

`env` times the fresh perception resets of `SafflowerPick-v2` (4 bank entries, realistic noise, the shipped
segmenter, torch at 1 thread) with `--base`'s preprocessing and segmenter and with the working tree's,
swapped before each of `--resets` seed resets, each seed reset with both (the same cloud) in alternating
order: the medians of the env's own `info["reset_time_s"]` per stage, their ratios, and how many resets'
targets differ.
"""

from __future__ import annotations

import argparse
import copy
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
WEIGHTS = ROOT / "assets" / "weights" / "pointsafnet.pt"


def capture(args: argparse.Namespace) -> int:
    if args.out.exists() and not args.force:
        print(f"{args.out} exists; pass --force to replace it", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    store: list[dict] = []
    per = -(-args.dev // len(DATASETS))
    for name in DATASETS:
        files = sorted((Path(args.data) / name / "test").glob("*.npz"))
        for f in [files[i] for i in np.unique(np.linspace(0, len(files) - 1, per).round().astype(int))]:
            with np.load(f) as z:
                pts = np.asarray(z["points"], dtype=np.float32)
            store.append({"group": name, "points": pts, "rng": np.random.default_rng(len(store))})
    if args.env_resets > 0:
        import gymnasium as gym

        import safflower_env  # noqa: F401  (registers the env)
        import safflower_env.sensing as sensing

        env = gym.make("SafflowerPick-v2", plant_bank_size=4, target_source="perception", noise="realistic")
        for i in range(4):
            env.reset(seed=1000 + i, options={"bank_index": i})
        real = sensing.perceive

        def record(points, segmenter, **kw):
            rec = {"group": "env", "points": np.array(points, copy=True), "rng": copy.deepcopy(kw["rng"])}
            store.append(rec)
            return real(points, segmenter, **kw)

        sensing.perceive = record
        try:
            for i in range(args.env_resets):
                env.reset(seed=i)
        finally:
            sensing.perceive = real
        env.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "wb") as f:
        pickle.dump(store, f)
    groups = {g: sum(r["group"] == g for r in store) for g in dict.fromkeys(r["group"] for r in store)}
    print(f"wrote {len(store)} inputs to {args.out}: {groups}", file=sys.stderr)
    return 0


def _load_tree(root: Path) -> dict[str, Any]:
    """`perception`'s preprocessing and the shipped segmenter imported from `root` (its own package copy)."""
    mods = import_perception(root, ("preprocess", "segment"))
    pre, seg = mods["preprocess"], mods["segment"]
    return {
        "preprocess": pre.preprocess,
        "cfg": pre.PreprocessConfig(sampling="random"),  # what `perceive` uses
        "seg": seg.Segmenter.from_weights(WEIGHTS),
    }


def _base_tree(rev: str, tmp: str) -> dict[str, Any]:
    """`_load_tree` of git revision `rev`'s `perception/`, extracted (`git archive`) into the folder `tmp`."""
    return _load_tree(extract_perception(rev, tmp))


def _outputs(tree: dict[str, Any], rec: dict) -> dict[str, np.ndarray]:
    """What `perceive` computes before picking, on a copy of the recorded generator."""
    import torch

    rng = copy.deepcopy(rec["rng"])
    pre = tree["preprocess"](rec["points"], tree["cfg"], rng=rng)
    dense = np.asarray(rec["points"], dtype=np.float32)[pre.kept_index]
    again = copy.deepcopy(rng)
    labels, rows = tree["seg"].predict_sampled(dense, rng)
    with torch.inference_mode():
        rows2, logits = tree["seg"]._one_pass(dense, again)
    return {
        "kept_index": pre.kept_index,
        "status": pre.status,
        "sample_index": pre.index,
        "rows": rows,
        "rows_logits": rows2,
        "labels": labels,
        "logits": logits.numpy().copy(),
        "rng_after": rng.bit_generator.state,
    }


def _timed(tree: dict[str, Any], rec: dict) -> tuple[float, float]:
    rng = copy.deepcopy(rec["rng"])
    t = time.perf_counter()
    pre = tree["preprocess"](rec["points"], tree["cfg"], rng=rng)
    t1 = time.perf_counter()
    dense = np.asarray(rec["points"], dtype=np.float32)[pre.kept_index]
    t2 = time.perf_counter()
    tree["seg"].predict_sampled(dense, rng)
    return t1 - t, time.perf_counter() - t2


def _differences(a: dict, b: dict, tol: float) -> tuple[list[str], float]:
    msgs = []
    for k in ("kept_index", "status", "sample_index", "rows", "rows_logits", "labels"):
        if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k]):
            msgs.append(f"{k} differs")
    if a["rng_after"] != b["rng_after"]:
        msgs.append("generator state after the stage differs")
    same_shape = a["logits"].shape == b["logits"].shape
    gap = float(np.max(np.abs(a["logits"] - b["logits"]))) if same_shape else np.inf
    if not gap <= tol:
        msgs.append(f"logits differ by {gap:.3g}")
    return msgs, gap


def check(args: argparse.Namespace) -> int:
    if refuse_overwrite(args.json, args.force):
        return 2
    import torch

    torch.set_num_threads(1)
    load_start = os.getloadavg()[0]  # other processes on a shared machine slow both sides alike
    with open(args.inputs, "rb") as f:
        store = pickle.load(f)
    with tempfile.TemporaryDirectory() as tmp:
        base = _base_tree(args.base, tmp)
        tree = _load_tree(ROOT)
        groups: dict[str, dict[str, Any]] = {}
        bad = 0
        for rec in store:
            g = groups.setdefault(rec["group"], {"clouds": 0, "differ": 0, "logits_max_abs_diff": 0.0})
            oa, ob = _outputs(base, rec), _outputs(tree, rec)
            msgs, gap = _differences(oa, ob, args.tol)
            g["clouds"] += 1
            g["logits_max_abs_diff"] = max(g["logits_max_abs_diff"], gap)
            g.setdefault("network_points", []).append(len(oa["rows"]))
            if msgs:
                g["differ"] += 1
                bad += 1
                if bad <= 10:
                    print(f"{rec['group']} #{g['clouds'] - 1}: " + "; ".join(msgs), file=sys.stderr)
        for g in groups.values():
            pts = g.pop("network_points")
            g["network_points_median"] = int(np.median(pts))
            g["logits_max_abs_diff"] = float(f"{g['logits_max_abs_diff']:.3g}")
        if args.repeats > 0:
            times: dict[str, dict[str, list[float]]] = {}
            for r in range(args.repeats):
                for i, rec in enumerate(store):
                    per = times.setdefault(rec["group"], {})
                    order = ("base", "tree") if (i + r) % 2 == 0 else ("tree", "base")
                    for name in order:
                        tp, tn = _timed(base if name == "base" else tree, rec)
                        per.setdefault(f"preprocess_{name}", []).append(tp)
                        per.setdefault(f"network_{name}", []).append(tn)
            for name, per in times.items():
                for stage in ("preprocess", "network"):
                    mb = float(np.median(per[f"{stage}_base"])) * 1e3
                    mt = float(np.median(per[f"{stage}_tree"])) * 1e3
                    groups[name][f"{stage}_ms_median"] = {
                        "base": round(mb, 3), "tree": round(mt, 3), "ratio": round(mt / mb, 3)
                    }  # fmt: skip
    out = {
        "base": args.base,
        "tree": "working tree",
        "load_average_1min_start_end": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "torch_threads": 1,
        "tol": args.tol,
        "repeats": args.repeats,
        "groups": groups,
    }
    emit(out, args.json)
    print(f"{bad} of {len(store)} clouds differ", file=sys.stderr)
    return 1 if bad else 0


def env_ab(args: argparse.Namespace) -> int:
    if refuse_overwrite(args.json, args.force):
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        base = _base_tree(args.base, tmp)
        tree = _load_tree(ROOT)  # the tree's perception package stays imported: the env uses it
    sys.path.insert(0, str(ROOT))
    import gymnasium as gym
    import torch

    import perception.pipeline as pipe
    import safflower_env  # noqa: F401  (registers the env)

    torch.set_num_threads(1)
    load_start = os.getloadavg()[0]
    env = gym.make("SafflowerPick-v2", plant_bank_size=4, target_source="perception", noise="realistic")
    for i in range(4):
        env.reset(seed=1000 + i, options={"bank_index": i})
    sensors = env.unwrapped.sensors
    real_pre = pipe.preprocess
    sides = {"base": base, "tree": tree}
    stages: dict[str, dict[str, list[float]]] = {"base": {}, "tree": {}}
    differ = 0
    try:
        for i in range(args.resets):
            seen = {}
            for name in ("base", "tree") if i % 2 == 0 else ("tree", "base"):
                side = sides[name]
                pipe.preprocess = side["preprocess"] if name == "base" else real_pre
                sensors._segmenter = side["seg"]
                obs, info = env.reset(seed=i)
                seen[name] = (np.asarray(obs["observation"] if isinstance(obs, dict) else obs).copy(), info)
                for k, v in info["reset_time_s"].items():
                    stages[name].setdefault(k, []).append(v)
            (oa, ia), (ob, ib) = seen["base"], seen["tree"]
            differ += not (
                np.array_equal(oa, ob) and ia.get("perception_fallback") == ib.get("perception_fallback")
            )
    finally:
        pipe.preprocess = real_pre
        sensors._segmenter = tree["seg"]
        env.close()
    med = {n: {k: round(float(np.median(v)) * 1e3, 3) for k, v in st.items()} for n, st in stages.items()}
    ratios = {k: round(med["tree"][k] / med["base"][k], 3) for k in med["base"] if med["base"][k] > 0}
    out = {
        "base": args.base,
        "tree": "working tree",
        "env": "SafflowerPick-v2, plant_bank_size=4, target_source=perception, noise=realistic",
        "resets": args.resets,
        "torch_threads": 1,
        "load_average_1min_start_end": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "ms_median": med,
        "ratio": ratios,
        "observations_differ": differ,
    }
    emit(out, args.json)
    return 1 if differ else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    cap = sub.add_parser("capture", help="record the env's and the dev clouds' perception inputs")
    cap.add_argument("--out", type=Path, default=ROOT / "runs" / "network_inputs.pkl")
    cap.add_argument("--data", type=Path, default=ROOT / "data")
    cap.add_argument("--dev", type=int, default=60, help="dev clouds in all, split over the two sets")
    cap.add_argument("--env-resets", type=int, default=30)
    cap.add_argument("--force", action="store_true")
    add_check_and_env(
        sub, inputs=ROOT / "runs" / "network_inputs.pkl", base="a5c4487", tol=1e-4, resets=30,
        check_help="compare (and time) a revision's stage with the working tree's",
        tol_help="largest logit difference allowed",
    )  # fmt: skip
    args = parser.parse_args(argv)
    return {"capture": capture, "check": check, "env": env_ab}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
