"""`safflower demo`: the headless scripted reach-to-pick demo (`agents.demo`: what it writes), or with
`--task harvest` the scripted harvester."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import imageio.v2 as imageio
import mujoco
import numpy as np
from tqdm import tqdm

import safflower_env  # noqa: F401  (registers the env, selects EGL when headless)
from agents.demo import (
    DEFAULT_SIZE,
    MAX_FPS,
    OUTPUTS,
    draw_markers,
    harvest_episode,
    harvest_summary,
    plot_perception,
    project_points,
    true_point,
)
from agents.evaluate import run_episode, summarize
from agents.scripted import ScriptedHarvester, ScriptedPicker
from perception.cli_common import note, print_report, write_json
from perception.validate import check_output
from safflower_env.registration import ENV_IDS, env_id
from safflower_env.scene import names
from safflower_env.sensing import default_target_source


# ----------------------------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `safflower demo`."""
    parser.add_argument("--episodes", type=int, default=3, help="episodes to run (default 3)")
    parser.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    parser.add_argument(
        "--target-source",
        choices=("perception", "oracle"),
        default=None,
        help="target picking points (default: perception when the shipped weights exist, else oracle)",
    )
    parser.add_argument("--seed", type=int, default=0, help="first reset seed (episode i uses seed+i)")
    parser.add_argument(
        "--json", default=None,
        help="summary path (default OUT/summary.json; OUT/harvest_summary.json with --task harvest)",
    )  # fmt: skip
    parser.add_argument(
        "--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", metavar="WxH",
        help=f"video and frame size, pixels (default {DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}; sides 16..4096)",
    )  # fmt: skip
    parser.add_argument("--fps", type=int, default=20, help=f"video frame rate, 1..{MAX_FPS} (default 20)")
    parser.add_argument("--force", action="store_true", help="replace the outputs of a non-empty --out")
    parser.add_argument(
        "--weights",
        default=None,
        help="segmentation weights for perception targets: a checkpoint path, a model name, or "
        "'ground_truth' (the perception path with true labels); default: the shipped weights",
    )
    parser.add_argument(
        "--tool-orientation",
        choices=("head", "home"),
        default="head",
        help="TCP orientation the env holds: 'head' (blades turned to the target's axis, default) or 'home' "
        "(level blades; the picker then uses its flatter approach)",
    )
    parser.add_argument("--no-video", action="store_true", help="skip demo.mp4 (faster)")
    parser.add_argument(
        "--bank-seed",
        type=int,
        default=0,
        help="the env's scene-bank seed (its 8 plants; default 0, the env's default bank)",
    )
    parser.add_argument(
        "--bank-size",
        type=int,
        default=None,
        help="plants in the env's scene bank (default: the env's, 8); with --task harvest episode i "
        "harvests bank plant i mod N",
    )
    parser.add_argument(
        "--cameras",
        choices=("single", "rig3", "single_wrist", "rig3_wrist"),
        default=None,
        help="sensor cameras (default: the env's, single for reach, single_wrist for harvest)",
    )
    parser.add_argument(
        "--task",
        choices=("reach", "harvest"),
        default="reach",
        help="'reach' (SafflowerPick, the scripted picker, default) or 'harvest' (SafflowerHarvest: "
        "the scripted harvester cuts every head of each plant; writes OUT/harvest.mp4 and "
        "OUT/harvest_summary.json)",
    )
    parser.add_argument(
        "--env-version",
        choices=tuple(ENV_IDS),
        default="v0",
        help="the env version (safflower_env.registration; default v0, the version of the README's "
        "scripted tables; v2: the TCP site servos; v3: v2 at 1/60 s substeps)",
    )


def make_env(env_id: str, args: argparse.Namespace, source: str) -> Any:
    """The demo's env from its arguments (weights, bank, targets, tool orientation, video size)."""
    extra: dict[str, Any] = {"bank_seed": args.bank_seed}
    if args.cameras is not None:
        extra["cameras"] = args.cameras
    if args.weights is not None and source == "perception":
        extra["weights"] = args.weights
    if args.bank_size is not None:
        extra["plant_bank_size"] = args.bank_size
    return gym.make(
        env_id,
        **extra,
        target_source=source,
        tool_orientation=args.tool_orientation,
        render_mode=None if args.no_video else "rgb_array",
        render_width=args.size[0],
        render_height=args.size[1],
    )


def parse_size(text: str) -> tuple[int, int]:
    """(width, height) of a `--size WxH` option, each in 16..4096 pixels."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        w = h = -1
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"--size must be WxH with each side in 16..4096 pixels, e.g. 640x480; got {text!r}")
    return w, h


def check_args(args: argparse.Namespace) -> None:
    """Refuse bad `safflower demo` values before any work (one line each); `args.size` becomes (W, H)."""
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if isinstance(args.size, str):
        args.size = parse_size(args.size)
    if not 1 <= args.fps <= MAX_FPS:
        raise ValueError(f"--fps must be a frame rate in 1..{MAX_FPS}, got {args.fps}")


def run(args: argparse.Namespace) -> int:
    """`safflower demo`: run the scripted picker headless; write the video, perception image and summary."""
    check_args(args)
    task = getattr(args, "task", "reach")
    out = check_output(args.out, args.force, what="--out", folder=True, outputs=OUTPUTS[task])
    json_path = Path(args.json) if args.json else out / OUTPUTS[task][-1]
    check_output(json_path, args.force, what="--json")
    source = _target_source(args)
    out.mkdir(parents=True, exist_ok=True)
    if task == "harvest":
        return run_harvest(args, source, out, json_path)
    return run_reach(args, source, out, json_path)


def _target_source(args: argparse.Namespace) -> str:
    """`--target-source`, else perception with `--weights` or the shipped weights, else oracle (said)."""
    source = args.target_source
    if source is None:
        source = default_target_source(args.weights)
        if source == "oracle":
            note("demo", "no shipped PointSafNet weights (assets/weights/pointsafnet.pt): oracle targets")
    return source


def run_reach(args: argparse.Namespace, source: str, out: Path, json_path: Path) -> int:
    """`safflower demo` (the reach task): the scripted picker on `SafflowerPick` (`--env-version`)."""
    t0 = time.perf_counter()
    env = make_env(env_id("reach", args.env_version), args, source)
    picker = ScriptedPicker.from_env(env)
    writer = None
    if not args.no_video:
        writer = imageio.get_writer(
            out / "demo.mp4",
            fps=args.fps,
            codec="libx264",
            quality=6,
            macro_block_size=8,
            ffmpeg_log_level="error",
        )
    rng = np.random.default_rng(args.seed)
    stills: dict[str, Any] = {}
    results = []
    perception_meta: dict[str, Any] = {}
    try:
        for ep in tqdm(range(args.episodes), desc="demo", unit="ep", disable=args.no_progress):
            state: dict[str, Any] = {"step": 0}

            def on_step(obs: Any, info: dict[str, Any], ep: int = ep, state: dict[str, Any] = state) -> None:
                if "true" not in state:
                    state["true"] = true_point(env, info)
                    if ep == 0:  # the scene as sensed at reset (arm at home)
                        perception_meta.update(plot_perception(env, info, out / "perception.png", rng))
                if writer is None:
                    return
                annotated = _annotated_frame(env, picker, obs, info, ep, state["step"], state["true"])
                writer.append_data(annotated)
                if ep == 0 and not stills.get("cut"):  # README still: episode 0 at its cut (or last) step
                    stills["frame"], stills["cut"] = annotated, bool(info.get("is_success"))
                state["step"] += 1

            res = run_episode(env, picker, seed=args.seed + ep, on_step=on_step)
            results.append(res)
    finally:
        if writer is not None:
            writer.close()
            if "frame" in stills:
                imageio.imwrite(out / "demo_frame.png", stills["frame"])
        env.close()
    wall = time.perf_counter() - t0
    summary = _reach_summary(summarize(results, wall_s=wall), source, args, picker, wall, perception_meta)
    write_json(summary, json_path)
    report = {
        k: summary[k] for k in ("episodes", "success_rate", "harvest_success_rate", "mean_true_error_mm")
    }
    wrote = [out / "demo.mp4", out / "demo_frame.png"] if writer is not None else []
    report["wrote"] = [str(p) for p in (*wrote, out / "perception.png", json_path) if p.is_file()]
    print_report(report)
    return 0


def _annotated_frame(
    env: Any, picker: ScriptedPicker, obs: Any, info: dict[str, Any], ep: int, step: int, true: Any
) -> np.ndarray:
    """The render camera's frame with the target (and the true picking point `true`, or None) marked and a
    status line."""
    base = env.unwrapped
    entry = base.bank_entry(int(info["bank_index"]))
    cam = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_CAMERA, names.RENDER_CAMERA)
    frame = env.render()
    target = picker.layout.state(obs)[picker.layout.target]
    pts = np.stack([target, true if true is not None else target])
    px = (
        project_points(entry.model, entry.data, cam, pts, frame.shape[1], frame.shape[0])
        if cam >= 0
        else None
    )
    c = info.get("contacts", {})
    text = (
        f"ep {ep} step {step:3d}  d={1000 * info.get('distance', np.nan):5.1f} mm  "
        f"fil {c.get('filament', 0)} stem {c.get('stem', 0)} leaf {c.get('leaf', 0)}"
    )
    return draw_markers(
        frame,
        px[0] if px is not None else None,
        px[1] if px is not None and true is not None else None,
        text,
    )


def _reach_summary(
    full: dict[str, Any],
    source: str,
    args: argparse.Namespace,
    picker: ScriptedPicker,
    wall: float,
    perception_meta: dict[str, Any],
) -> dict[str, Any]:
    """summary.json of the reach demo from the episodes' metrics (`agents.evaluate.summarize`)."""
    return {
        "env": env_id("reach", args.env_version),
        "episodes": full["episodes"],
        "target_source": source,
        "tool_orientation": args.tool_orientation,
        "picker": dataclasses.asdict(picker.config),
        "success_rate": full["success_once"],
        "harvest_success_rate": full["harvest_success"],
        "false_pick_rate": full["false_pick_rate"],
        "mean_true_error_mm": full["mean_true_error_mm"],
        "contacts": {k: full["contacts"][k] for k in ("filament", "stem", "leaf", "target_filament")},
        "no_filament_before_neck_rate": full["no_filament_before_neck_rate"],
        "no_any_filament_before_neck_rate": full["no_any_filament_before_neck_rate"],
        "mean_steps": full["episode_len"],
        "wall_s": round(wall, 2),
        "perception_png": perception_meta,
        "per_episode": full["per_episode"],
    }


def run_harvest(args: argparse.Namespace, source: str, out: Path, json_path: Path) -> int:
    """`safflower demo --task harvest`: the scripted harvester on `SafflowerHarvest` (`--env-version`),
    headless."""
    t0 = time.perf_counter()
    env = make_env(env_id("harvest", args.env_version), args, source)
    bank_size = env.unwrapped.config.plant_bank_size
    cameras = env.unwrapped.config.cameras
    harvester = ScriptedHarvester.from_env(env)
    writer = None
    if not args.no_video:
        writer = imageio.get_writer(
            out / "harvest.mp4", fps=args.fps, codec="libx264", quality=6, macro_block_size=8,
            ffmpeg_log_level="error",
        )  # fmt: skip

    def on_step(obs: Any, info: dict[str, Any]) -> None:
        if writer is not None:
            text = f"harvested {info['heads_harvested']}/{info['harvestable_heads']}  cuts {info['cuts']}"
            writer.append_data(draw_markers(env.render(), None, None, text))

    rows = []
    try:
        for ep in tqdm(range(args.episodes), desc="harvest", unit="ep", disable=args.no_progress):
            rows.append(harvest_episode(env, harvester, args.seed + ep, on_step, bank_index=ep % bank_size))
    finally:
        if writer is not None:
            writer.close()
        env.close()
    summary = {
        "env": env_id("harvest", args.env_version),
        "target_source": source,
        "bank_seed": args.bank_seed,
        "bank_size": bank_size,
        "cameras": cameras if isinstance(cameras, (str, int)) else "custom rig",
        "tool_orientation": args.tool_orientation,
        "seeds": [args.seed, args.seed + args.episodes - 1],
        **harvest_summary(rows),
        "wall_s": round(time.perf_counter() - t0, 2),
        "per_episode": rows,
    }
    write_json(summary, json_path)
    keys = ("episodes", "harvest_rate", "false_cut_episode_rate", "damaged_rate", "sim_time_per_head_s")
    report = {k: summary[k] for k in keys}
    report["wrote"] = [str(p) for p in (out / "harvest.mp4", json_path) if p.is_file()]
    print_report(report)
    return 0
