"""``safflower calibrate``: record in a checkpoint how dense its training samples were (density matching).

``safflower train`` records it in every checkpoint it writes (``sample_spacing_m``: the median
nearest-neighbour spacing of the N-point samples of the training split's clouds, metres; see
``perception.data.reference_spacing``). This adds it to a checkpoint written without it, from the data the
model was trained on; ``perception.segment.Segmenter`` and ``safflower eval-seg`` then give a sparser cloud
more points (``perception.data.density_matched_sample``). The weights are not changed.

    safflower calibrate assets/weights/pointsafnet.pt --data data/seg_train --force   # in place
    safflower calibrate RUN/best.pt --data DIR --out RUN/best_calibrated.pt
"""

from __future__ import annotations

from pathlib import Path

import torch

from perception.data import SPACING_KEY, CloudDataset, reference_spacing
from perception.labels import CLASS_NAMES
from perception.models import load_checkpoint_payload
from perception.segment import resolve_weights
from perception.validate import check_output


def calibrate(weights: str | Path, data: str | Path, split: str = "train", out: str | Path | None = None,
              force: bool = False) -> tuple[Path, float]:  # fmt: skip
    """Write `weights` with ``meta["sample_spacing_m"]`` measured on `data`/`split` to `out` (default: in
    place); the checkpoint's own N, sampling and class map are used.

    Returns:
        (the file written, the spacing in metres).

    Raises:
        FileExistsError: the target exists (in place or `out`) and `force` is not set
            (`perception.validate.OutputExistsError`).
        FileNotFoundError / ValueError: no such checkpoint or split, or an unreadable one.
    """
    src = resolve_weights(weights)
    dst = Path(out) if out is not None else src
    # in place (no `out`) is this command's documented use: the weights are kept, one meta key is added
    check_output(dst, force, what="--out" if out is not None else "calibrate in place: the checkpoint")
    payload = load_checkpoint_payload(src)
    meta = dict(payload.get("meta", {}))
    dataset = CloudDataset(
        data,
        split,
        num_points=int(meta.get("num_points", 1024)),
        sampling=meta.get("sampling", "fps"),
        classes=tuple(meta.get("classes", CLASS_NAMES)),
    )
    spacing = reference_spacing(dataset)
    payload["meta"] = {**meta, SPACING_KEY: spacing}
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(dst.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(dst)  # atomic: a failed run leaves the old file
    return dst, spacing
