"""Write a folder of labelled clouds the way a user brings them: `x y z r g b label` TXT files (rgb 0..255,
metres; labels 0 filament, 1 fruit ball, 2 leaf, 3 stem) and labelled PLY files, in train/ val/ test/.

A stand-in for a user's own annotated reconstructions (here: the primitives generator of the cross-domain
protocol, `perception.data.synthetic_cloud`, one noisy view each), for the fine-tuning example of the README::

    python examples/own_clouds.py --out my_clouds
    safflower train --model pointsafnet --init pointsafnet --data my_clouds --out runs/finetune \
        --epochs 3 --lr 3e-4
    safflower eval-seg --weights runs/finetune/best.pt --data my_clouds --split test
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def write(out: str | Path, counts: dict[str, int], seed: int = 0, ply_every: int = 2) -> Path:
    """Write `counts[split]` clouds per split under `out`; every `ply_every`-th one as PLY, the rest TXT."""
    import open3d as o3d

    from perception.data import single_view, synthetic_cloud

    out = Path(out)
    rng = np.random.default_rng(seed)
    k = 0
    for split, n in counts.items():
        (out / split).mkdir(parents=True, exist_ok=True)
        for _ in range(n):
            points, labels = single_view(*synthetic_cloud(rng, 20000), rng)
            if k % ply_every == 0:
                pcd = o3d.t.geometry.PointCloud()
                pcd.point["positions"] = o3d.core.Tensor(points[:, :3].astype(np.float32))
                pcd.point["colors"] = o3d.core.Tensor(points[:, 3:6].astype(np.float32))
                pcd.point["label"] = o3d.core.Tensor(labels.reshape(-1, 1).astype(np.int32))
                o3d.t.io.write_point_cloud(str(out / split / f"{k:05d}.ply"), pcd)
            else:
                rgb255 = np.round(points[:, 3:6] * 255.0)
                rows = np.column_stack([points[:, :3], rgb255, labels])
                np.savetxt(out / split / f"{k:05d}.txt", rows, fmt="%.5f %.5f %.5f %d %d %d %d",
                           header="x y z r g b label")  # fmt: skip
            k += 1
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="my_clouds")
    parser.add_argument("--train", type=int, default=24)
    parser.add_argument("--val", type=int, default=6)
    parser.add_argument("--test", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = write(args.out, {"train": args.train, "val": args.val, "test": args.test}, seed=args.seed)
    print(f"wrote labelled TXT and PLY clouds to {out}/train, val, test")


if __name__ == "__main__":
    main()
