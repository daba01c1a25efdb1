"""Pictures of randomised plants and their clouds for the README (`make gallery`).

Top row: RGB renders of four plants of the training mixture (`--preset mixed`, randomised palette, light and
camera response) and one of the shifted domain (held-out variety, palette, light, response and camera).
Bottom row: the labelled clouds the dataset writes for the same views, coloured by their rgb, and the same
cloud coloured by organ class. Everything comes from the dataset's own capture code.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from safflower_env.dataset import DatasetConfig, capture_view, plant_config, sample_view_cameras  # noqa: E402
from safflower_env.labels import CLASS_NAMES  # noqa: E402
from safflower_env.plant import generate_plant  # noqa: E402
from safflower_env.sensors.capture import PlantCapture  # noqa: E402
from safflower_env.sensors.noise import noise_config  # noqa: E402
from safflower_env.sensors.photometric import (  # noqa: E402
    LIGHTINGS,
    RESPONSES,
    apply_response,
    randomize_lights,
    sample_response,
)

CLASS_RGB = np.array([[0.95, 0.45, 0.1], [0.1, 0.45, 0.9], [0.2, 0.7, 0.2], [0.55, 0.35, 0.2]])
TRAIN = DatasetConfig(preset="mixed", lighting="randomised", response="randomised")
SHIFTED = DatasetConfig(
    preset="tall_spineless", appearance="glaucous", lighting="low_sun", response="shifted",
    width=848, height=480, hfov_deg=70.0, distance_range_m=(0.6, 1.2),
)  # fmt: skip


def _shot(cfg: DatasetConfig, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(render (H, W, 3) uint8, cloud (M, 6), labels (M,)) of one plant seen from one random view."""
    plant = generate_plant(plant_config(cfg, seed), seed)
    cap = PlantCapture(plant, width=cfg.width, height=cfg.height, hfov_deg=cfg.hfov_deg)
    try:
        rng = np.random.default_rng(seed)
        target = cap.look_at_target()
        state = rng.bit_generator.state
        cloud = capture_view(cap, "single", cfg, target, noise_config("realistic"), rng)
        rng.bit_generator.state = state  # replay the same draws: the same view, lights and response
        sample_view_cameras(rng, target, 1, cfg.distance_range_m, cfg.elevation_range_rad)
        randomize_lights(cap.scene.model, LIGHTINGS[cfg.lighting], rng)
        image = cap.render(cloud.camera_poses)[0].rgb
        image = apply_response(image, sample_response(RESPONSES[cfg.response], rng), rng)
        return image, cloud.points, cloud.labels
    finally:
        cap.close()


def _scatter(ax: plt.Axes, points: np.ndarray, colors: np.ndarray) -> None:
    xyz = points[:, :3] - points[:, :3].mean(axis=0)
    az = math.radians(30.0)
    u = xyz[:, 0] * math.cos(az) + xyz[:, 1] * math.sin(az)
    ax.scatter(u, xyz[:, 2], c=np.clip(colors, 0, 1), s=0.6, linewidths=0)
    ax.set_aspect("equal")
    ax.set_facecolor("white")
    ax.set_xticks([])
    ax.set_yticks([])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/randomised_plants.png"))
    args = parser.parse_args()
    shots = [(f"training mix, seed {s}", _shot(TRAIN, s)) for s in (11, 23, 37, 52)]
    shots.append(("shifted domain, seed 7", _shot(SHIFTED, 7)))
    fig, axes = plt.subplots(3, len(shots), figsize=(3.2 * len(shots), 9.6))
    for col, (title, (image, points, labels)) in enumerate(shots):
        axes[0, col].imshow(image)
        axes[0, col].set_title(title, fontsize=9)
        axes[0, col].axis("off")
        _scatter(axes[1, col], points, points[:, 3:6])
        _scatter(axes[2, col], points, CLASS_RGB[labels])
    axes[1, 0].set_ylabel("cloud, rgb")
    axes[2, 0].set_ylabel("cloud, organ")
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=c, label=n) for n, c in zip(CLASS_NAMES, CLASS_RGB)
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
