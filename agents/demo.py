"""The headless scripted reach-to-pick demo's parts (`safflower demo`, `safflower_cli.demo`).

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

from pathlib import Path
from typing import Any

import numpy as np

from safflower_env.scene import names
from safflower_env.sensing import default_target_source

__all__ = [
    "harvest_episode",
    "harvest_summary",
    "project_points",
    "draw_markers",
    "plot_perception",
    "sensed_perception",
]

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
    from PIL import Image, ImageDraw, ImageFont  # heavy: pictures only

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


def true_point(env: Any, info: dict[str, Any]) -> np.ndarray | None:
    """Ground-truth picking point of the episode's head, read from its site (for display only)."""
    import mujoco  # lazy: after safflower_env (imported above) chose the GL backend (MUJOCO_GL)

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
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: figures only
    import mujoco  # lazy: after safflower_env (imported above) chose the GL backend (MUJOCO_GL)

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
