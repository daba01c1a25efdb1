"""`safflower demo`: the headless scripted reach-to-pick demo.

Runs `ScriptedPicker` on SafflowerPick-v0 for a few episodes and writes, in `--out` (default `demo_out`):

* `demo.mp4` — the human render camera (`render_cam`) at 640x480 (`--size WxH`), 20 fps, with the target
  picking point (red ring) and the ground-truth picking point (green cross) projected onto every frame, a
  zoomed inset around the picking point and a status line; `demo_frame.png` — the frame of episode 0's cut
  (README still);
* `perception.png` — the first episode's sensed cloud coloured by organ (predicted by PointSafNet when the
  shipped weights exist, else the ground-truth labels, said in the title), with the picking points and the
  fruit-ball OBBs, and the true picking points: the env's own perception path
  (`perception.pipeline.perceive` with the env's picking rule, the corrected one by default, and all
  camera centres), whatever the target source;
* `summary.json` (or `--json PATH`) — episodes, success_rate, harvest_success_rate, mean_true_error_mm,
  contacts (filament, stem, leaf per episode), mean_steps, wall_s and the per-episode details.

`--task harvest` writes `harvest.mp4` and `harvest_summary.json` (or `--json PATH`) instead. A non-empty
`--out` or an existing `--json` file is refused unless `--force`. Stdout: one JSON object (the headline
figures and the files written).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from perception.cli_common import note, print_report, write_json
from perception.validate import check_output

__all__ = ["add_arguments", "run", "project_points", "draw_markers", "plot_perception", "sensed_perception"]

DEFAULT_SIZE: tuple[int, int] = (640, 480)
"""Default video and frame size (width, height), pixels."""
MAX_FPS = 240
"""Highest accepted `--fps`."""
OUTPUTS: dict[str, tuple[str, ...]] = {
    "reach": ("demo.mp4", "demo_frame.png", "perception.png", "summary.json"),
    "harvest": ("harvest.mp4", "harvest_summary.json"),
}
"""Files each `--task` writes in `--out` (removed first by `--force`)."""

ORGAN_COLOURS = np.array([[0.95, 0.55, 0.1], [0.25, 0.55, 0.15], [0.1, 0.35, 0.1], [0.55, 0.45, 0.3]])
"""Plot colours of filament, fruit_ball, leaf, stem (the `safflower_env.labels` order)."""


def project_points(
    model: Any, data: Any, camera_id: int, points: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Pixel coordinates (K, 2) float64 (u right, v down) of world points (K, 3) seen by a MuJoCo camera.

    Points behind the camera get NaN.
    """
    pos = np.asarray(data.cam_xpos[camera_id], dtype=np.float64)
    rot = np.asarray(data.cam_xmat[camera_id], dtype=np.float64).reshape(3, 3)
    fovy = np.deg2rad(float(model.cam_fovy[camera_id]))
    f = 0.5 * height / np.tan(0.5 * fovy)
    pc = (
        np.asarray(points, dtype=np.float64).reshape(-1, 3) - pos
    ) @ rot  # camera frame: x right, y up, -z fwd
    depth = -pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 * width + f * pc[:, 0] / depth
        v = 0.5 * height - f * pc[:, 1] / depth
    out = np.stack([u, v], axis=1)
    out[depth <= 1e-6] = np.nan
    return out


def draw_markers(
    frame: np.ndarray,
    target_px: np.ndarray | None,
    true_px: np.ndarray | None,
    text: str,
    zoom: float = 3.0,
) -> np.ndarray:
    """Annotated copy of a frame (H, W, 3) uint8.

    Red ring: the target picking point; green cross: the true picking point; a caption bar; and, when
    `zoom` > 1 and the true point is in view, an inset (bottom right, a third of the frame) magnifying the
    region around the true point by `zoom` (the markers are drawn at both scales). Text, markers and lines
    scale with the frame height (the caption is 1/30 of it, at least 10 px: legible at any `--size`).
    """
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    img = Image.fromarray(np.ascontiguousarray(frame))
    line = max(1, h // 240)  # marker line width, px

    def mark(im: Image.Image, scale: float, origin: tuple[float, float]) -> None:
        draw = ImageDraw.Draw(im)
        r = max(3, h // 60) * (1.0 if scale == 1.0 else 1.5)
        for px, kind in ((target_px, "ring"), (true_px, "cross")):
            if px is None or not np.isfinite(px).all():
                continue
            u, v = (float(px[0]) - origin[0]) * scale, (float(px[1]) - origin[1]) * scale
            if kind == "ring":
                draw.ellipse(
                    [u - r - 1, v - r - 1, u + r + 1, v + r + 1], outline=(255, 30, 30), width=2 * line
                )
            else:
                draw.line([u - r, v, u + r, v], fill=(40, 255, 40), width=line)
                draw.line([u, v - r, u, v + r], fill=(40, 255, 40), width=line)

    centre = true_px if true_px is not None and np.isfinite(true_px).all() else None
    if zoom > 1.0 and centre is not None and 0 <= centre[0] < w and 0 <= centre[1] < h:
        iw, ih = w // 3, h // 3
        cw, ch = iw / zoom, ih / zoom
        x0 = float(np.clip(centre[0] - cw / 2, 0, w - cw))
        y0 = float(np.clip(centre[1] - ch / 2, 0, h - ch))
        inset = img.crop((round(x0), round(y0), round(x0 + cw), round(y0 + ch))).resize(
            (iw, ih), Image.LANCZOS
        )
        mark(inset, iw / round(cw), (round(x0), round(y0)))
        ImageDraw.Draw(inset).rectangle([0, 0, iw - 1, ih - 1], outline=(255, 255, 255))
        mark(img, 1.0, (0.0, 0.0))
        img.paste(inset, (w - iw, h - ih))
    else:
        mark(img, 1.0, (0.0, 0.0))
    if text:
        size = max(10, h // 30)  # caption text height, px
        font = ImageFont.load_default(size=size)
        draw = ImageDraw.Draw(img)
        draw.rectangle([0, 0, w, round(1.3 * size)], fill=(0, 0, 0))
        draw.text((max(2, size // 4), round(0.1 * size)), text, fill=(255, 255, 255), font=font)
    return np.asarray(img)


def _true_point(env: Any, info: dict[str, Any]) -> np.ndarray | None:
    """Ground-truth picking point of the episode's head, read from its site (for display only)."""
    import mujoco

    from safflower_env.scene import names

    entry = env.unwrapped.bank_entry(int(info["bank_index"]))
    sid = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_SITE, names.head_site(0, int(info["head"])))
    return entry.data.site_xpos[sid].copy() if sid >= 0 else None


def sensed_perception(env: Any, info: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """The labelled sensor cloud and picking results of the episode's scene, from the env's own path.

    Uses the env's own perception result (`env.unwrapped.last_perception`, set by a perception reset) when
    there is one; otherwise runs the same perception on the scene (`env.unwrapped.perceive_scene`: the env's
    sensing, `perception.pipeline.perceive` with its picking rule, `picking_variant`, and all camera centres)
    with the env's weights, or the shipped PointSafNet weights, else the ground-truth labels (said in
    `source`).

    Returns:
        dict with `points` (M, 6), `labels` (M,), `picks` (list of `PickResult`) and `source` (str).
    """
    from safflower_env.sensing import default_target_source

    base = env.unwrapped
    weights = getattr(getattr(base, "config", None), "weights", None)
    last = getattr(base, "last_perception", None)
    if last is not None:  # set by the env's perception reset (also when it fell back to the oracle target)
        labels = (
            "ground-truth labels" if weights == "ground_truth" else f"{weights or 'PointSafNet'} prediction"
        )
        seen, source = last, f"the env's perception path ({labels})"
    else:
        # No network to run (no weights given, none shipped): the ground-truth labels.
        true_labels = weights == "ground_truth" or default_target_source(weights) == "oracle"
        source = (
            "ground-truth labels" + (" (no shipped weights)" if weights is None else "")
            if true_labels
            else f"{weights or 'PointSafNet'} prediction"
        )
        seen = base.perceive_scene(int(info["bank_index"]), rng, true_labels=true_labels)
    if seen.failure or len(seen.points) == 0:
        return {"points": np.zeros((0, 6)), "labels": np.zeros(0, np.int64), "picks": [], "source": "none"}
    return {"points": seen.points, "labels": seen.labels, "picks": seen.picks, "source": source}


def plot_perception(env: Any, info: dict[str, Any], path: Path, rng: np.random.Generator) -> dict[str, Any]:
    """Plot the sensed cloud coloured by organ, the picking points, OBBs and true points to a PNG.

    Returns:
        A small dict: label source, number of points, picks found (ok), heads in the plant.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from safflower_env.scene import names

    sensed = sensed_perception(env, info, rng)
    pts, labels, picks = np.asarray(sensed["points"]), np.asarray(sensed["labels"]), sensed["picks"]
    entry = env.unwrapped.bank_entry(int(info["bank_index"]))
    fig = plt.figure(figsize=(6.4, 5.4))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # draw in call order: markers on top of the cloud
    meta: dict[str, Any] = {"points": int(len(pts)), "label_source": sensed["source"]}
    if len(pts) == 0:
        ax.set_title("no plant points in the sensor cloud")
        meta["picks"] = 0
    else:
        ax.scatter(*pts[:, :3].T, c=ORGAN_COLOURS[np.clip(labels, 0, 3)], s=1.0, depthshade=False)
        edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
        for p in picks:
            if p.obb is not None:
                c = p.obb.corners()
                for i, j in edges:
                    ax.plot(*np.stack([c[i], c[j]]).T, color="k", lw=0.6)
            colour = "red" if p.ok else "grey"
            ax.scatter(*np.asarray(p.point)[:, None], color=colour, s=70, marker="*", edgecolors="k", lw=0.4)
        true = []
        for h in entry.heads:
            sid = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_SITE, names.head_site(0, h.id))
            if sid >= 0:
                true.append(entry.data.site_xpos[sid].copy())
        if true:
            ax.scatter(*np.asarray(true).T, color="blue", s=60, marker="+", lw=1.5)
        ax.set_title(
            f"sensed cloud coloured by organ: {sensed['source']}\n"
            "orange filament, light green fruit ball, dark green leaf, brown stem; "
            "red *: picking points, black: fruit-ball OBBs, blue +: true picking points",
            fontsize=6.5,
        )
        meta.update(picks=int(sum(p.ok for p in picks)), heads=len(entry.heads))
        heads = pts[labels <= 1, :3] if np.any(labels <= 1) else pts[:, :3]
        span = max(float(np.ptp(heads, axis=0).max()) / 2 + 0.03, 0.05)
        mid = heads.mean(axis=0)
        ax.set(xlim=(mid[0] - span, mid[0] + span), ylim=(mid[1] - span, mid[1] + span))
        ax.set(zlim=(mid[2] - span, mid[2] + span), xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return meta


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
        help="'reach' (SafflowerPick-v0, the scripted picker, default) or 'harvest' (SafflowerHarvest-v0: "
        "the scripted harvester cuts every head of each plant; writes OUT/harvest.mp4 and "
        "OUT/harvest_summary.json)",
    )


def make_env(env_id: str, args: argparse.Namespace, source: str) -> Any:
    """The demo's env from its arguments (weights, bank, targets, tool orientation, video size)."""
    import gymnasium as gym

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
    import imageio.v2 as imageio
    from tqdm import tqdm

    import safflower_env  # noqa: F401  (registers the env, selects EGL when headless)
    from agents.evaluate import run_episode, summarize
    from agents.scripted import ScriptedPicker
    from safflower_env.scene import names
    from safflower_env.sensing import default_target_source

    check_args(args)
    task = getattr(args, "task", "reach")
    out = check_output(args.out, args.force, what="--out", folder=True, outputs=OUTPUTS[task])
    json_path = Path(args.json) if args.json else out / OUTPUTS[task][-1]
    check_output(json_path, args.force, what="--json")
    source = args.target_source
    if source is None:
        source = default_target_source(args.weights)
        if source == "oracle":
            note("demo", "no shipped PointSafNet weights (assets/weights/pointsafnet.pt): oracle targets")
    out.mkdir(parents=True, exist_ok=True)
    if task == "harvest":
        return run_harvest(args, source, out, json_path)
    t0 = time.perf_counter()
    env = make_env("SafflowerPick-v0", args, source)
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
                    state["true"] = _true_point(env, info)
                    if ep == 0:  # the scene as sensed at reset (arm at home)
                        perception_meta.update(plot_perception(env, info, out / "perception.png", rng))
                if writer is None:
                    return
                base = env.unwrapped
                entry = base.bank_entry(int(info["bank_index"]))
                import mujoco

                cam = mujoco.mj_name2id(entry.model, mujoco.mjtObj.mjOBJ_CAMERA, names.RENDER_CAMERA)
                frame = env.render()
                target = picker.layout.state(obs)[picker.layout.target]
                pts = np.stack([target, state["true"] if state["true"] is not None else target])
                px = (
                    project_points(entry.model, entry.data, cam, pts, frame.shape[1], frame.shape[0])
                    if cam >= 0
                    else None
                )
                c = info.get("contacts", {})
                text = (
                    f"ep {ep} step {state['step']:3d}  d={1000 * info.get('distance', np.nan):5.1f} mm  "
                    f"fil {c.get('filament', 0)} stem {c.get('stem', 0)} leaf {c.get('leaf', 0)}"
                )
                annotated = draw_markers(
                    frame,
                    px[0] if px is not None else None,
                    px[1] if px is not None and state["true"] is not None else None,
                    text,
                )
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
    full = summarize(results, wall_s=wall)
    summary = {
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
    write_json(summary, json_path)
    report = {
        k: summary[k] for k in ("episodes", "success_rate", "harvest_success_rate", "mean_true_error_mm")
    }
    wrote = [out / "demo.mp4", out / "demo_frame.png"] if writer is not None else []
    report["wrote"] = [str(p) for p in (*wrote, out / "perception.png", json_path) if p.is_file()]
    print_report(report)
    return 0


def harvest_episode(
    env: Any, harvester: Any, seed: int, on_step: Any = None, bank_index: int | None = None
) -> dict[str, Any]:
    """One `SafflowerHarvest-v0` episode with a harvester policy (on bank plant `bank_index`, default drawn
    by the env); its final harvest metrics."""
    obs, info = env.reset(seed=seed, options=None if bank_index is None else {"bank_index": bank_index})
    harvester.reset(obs, info)
    cuts: list[dict[str, Any]] = []
    steps, done, ret = 0, False, 0.0
    while not done:
        obs, reward, terminated, truncated, info = env.step(harvester(obs, info))
        steps, ret = steps + 1, ret + float(reward)
        if info["cut"] is not None:
            cuts.append({"step": steps, **info["cut"], "true_distance_m": round(info["true_distance"], 5)})
        if on_step is not None:
            on_step(obs, info)
        done = terminated or truncated
    keys = ("heads_harvested", "harvestable_heads", "damaged_heads", "cuts", "false_cuts", "empty_cuts")
    row = {k: int(info[k]) for k in keys}
    row.update(seed=seed, bank_index=int(info["bank_index"]), steps=steps, sim_time_s=info["sim_time_s"])
    row.update(terminated=bool(terminated), return_=round(ret, 4), cut_log=cuts)
    return row


def harvest_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals over harvest episodes: heads cut / harvestable, false-cut episodes, damage, time per head."""
    harvested = sum(r["heads_harvested"] for r in rows)
    harvestable = sum(r["harvestable_heads"] for r in rows)
    sim = sum(r["sim_time_s"] for r in rows)
    return {
        "episodes": len(rows),
        "heads_harvested": harvested,
        "harvestable_heads": harvestable,
        "harvest_rate": harvested / harvestable if harvestable else 0.0,
        "false_cut_episode_rate": float(np.mean([r["false_cuts"] > 0 for r in rows])),
        "false_cuts": sum(r["false_cuts"] for r in rows),
        "damaged_heads": sum(r["damaged_heads"] for r in rows),
        "damaged_rate": sum(r["damaged_heads"] for r in rows) / harvestable if harvestable else 0.0,
        "empty_cuts": sum(r["empty_cuts"] for r in rows),
        "cuts": sum(r["cuts"] for r in rows),
        "sim_time_per_head_s": sim / harvested if harvested else None,
    }


def run_harvest(args: argparse.Namespace, source: str, out: Path, json_path: Path) -> int:
    """`safflower demo --task harvest`: the scripted harvester on `SafflowerHarvest-v0`, headless."""
    import imageio.v2 as imageio
    from tqdm import tqdm

    from agents.scripted import ScriptedHarvester

    t0 = time.perf_counter()
    env = make_env("SafflowerHarvest-v0", args, source)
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
        "env": "SafflowerHarvest-v0",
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
