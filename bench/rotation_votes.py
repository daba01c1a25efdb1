"""Rotation voting on development sets (end to end, PointSafNet); prints JSON. Development seeds only.

The offline commands vote over `perception.pipeline.DEFAULT_VOTES` network passes that differ only in the
random sample of the cloud (`perception.segment.Segmenter`). Here vote k also turns the cloud about the
vertical through its centroid by 2 pi k / V (the training augmentation's `rotate_z`), odd votes mirrored in
x with `--mirror`; the class probabilities are summed as the Segmenter's votes are. Per set: the plain votes'
row and the rotation votes' row (`bench.pick_model_dev.picking_row`, the shipped pick model, the cloud's
camera centre), each cloud with the same generator in both rows.

    .venv/bin/python bench/rotation_votes.py data/dev_shifted_big [--votes 4] [--mirror] [--json F --force]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # run from a checkout

import numpy as np  # noqa: E402
import torch  # noqa: E402

from bench.pick_model_dev import picking_row  # noqa: E402
from bench.revision_ab import emit, refuse_overwrite  # noqa: E402
from perception.picking import PickingConfig  # noqa: E402
from perception.picking_eval import evaluate_clouds, list_split, summarise  # noqa: E402
from perception.segment import Segmenter  # noqa: E402


class RotationVotes:
    """A `Segmenter` whose `votes` passes each see the cloud turned about its vertical centroid axis."""

    def __init__(self, segmenter: Segmenter, votes: int, mirror: bool) -> None:
        self.segmenter, self.votes, self.mirror = segmenter, votes, mirror

    def __getattr__(self, name: str) -> object:  # classes, organ_labels, ...: the wrapped segmenter's
        return getattr(self.segmenter, name)

    def turn(self, k: int) -> np.ndarray:
        """(3, 3) float32 rotation of vote k (mirrored in x on odd k with `mirror`)."""
        a = 2.0 * np.pi * k / self.votes
        rot = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        if self.mirror and k % 2:
            rot = rot @ np.diag([-1.0, 1.0, 1.0])
        return rot.astype(np.float32)

    @torch.inference_mode()
    def predict(self, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float32)
        rng = np.random.default_rng(0) if rng is None else rng
        centre = pts[:, :3].mean(axis=0)
        total = None
        for k in range(self.votes):
            turned = pts.copy()
            turned[:, :3] = (pts[:, :3] - centre) @ self.turn(k).T + centre
            idx, logits, tree = self.segmenter._pass(turned, rng)
            prob = logits.softmax(-1).cpu().numpy().astype(np.float64)
            near = self.segmenter._nearest(turned, idx, tree)
            total = prob[near] if total is None else total + prob[near]
        return total.argmax(1).astype(np.int64)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", help="dataset folders (test split)")
    parser.add_argument("--weights", default="assets/weights/pointsafnet.pt")
    parser.add_argument("--votes", type=int, default=4)
    parser.add_argument("--mirror", action="store_true", help="mirror the odd votes in x")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    parser.add_argument("--force", action="store_true", help="replace an existing --json")
    args = parser.parse_args(argv)
    if refuse_overwrite(args.json, args.force):
        return 2
    torch.set_num_threads(1)
    plain = Segmenter.from_weights(args.weights, votes=args.votes)
    turned = RotationVotes(Segmenter.from_weights(args.weights), args.votes, args.mirror)
    cfg = PickingConfig(variant="corrected", pick_model="shipped")
    out: dict[str, object] = {"command": "python bench/rotation_votes.py " + " ".join(argv or sys.argv[1:])}
    out |= {"weights": args.weights, "votes": args.votes, "mirror": args.mirror}
    for data in args.data:
        files = list_split(data, "test")
        rows = {}
        for name, seg in (("plain", plain), ("rotation", turned)):
            records = evaluate_clouds(files, cfg, segmenter=seg)
            rows[name] = picking_row(records, summarise(records))
        out[os.path.basename(data.rstrip("/"))] = rows
    emit(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
