"""Segmentation evaluation of `safflower eval-seg` (`safflower_cli.eval_seg`): weights on a dataset split.

Each cloud is cleaned and sampled to N points like the env's ``perception.preprocess`` (radius outlier
removal, then FPS or random sampling as in training) with a generator seeded by ``(seed, cloud index)``
(deterministic), normalised, segmented, and scored on those points (``--votes K`` > 1, the default: labelled
as ``perception.segment.Segmenter`` labels them, voting over K samples, that sample the first). A cloud
sparser than the training samples gets more points, as ``perception.segment.Segmenter`` gives it (density
matching, ``perception.data.density_matched_sample``, when the checkpoint records ``sample_spacing_m``;
``--no-density-matching``: N always). JSON keys: ``accuracy``, ``iou`` (per class), ``miou`` (class mean of
the IoUs of one confusion matrix summed over the split), ``miou_per_cloud``, ``n_clouds``, ``model``,
``profile``, ``params`` (plus ``weights``, ``split``, ``num_points``, ``scored`` (``--per-point``: every point
of each cloud, as ``safflower segment`` labels it; default the network's points), ``votes``,
``density_matching``, ``density_matched_clouds`` (how many got more points), ``reference_spacing_m``,
``seed``, ``confusion``); fractions in 0..1. With several ``--weights`` the JSON file holds a list of such
objects, in the order given. Beside it, ``<stem>_confusion.png`` (one per weights file with several:
``<stem>_<model>_<k>_confusion.png``) draws each row-normalised confusion matrix. ``--save-predictions PDIR``
writes one ``.npz`` per cloud (``points``, ``labels``, ``pred``) into PDIR, never into the dataset it reads.
No output replaces an existing file without ``--force``, nor an input (`perception.validate.check_output`).
Stdout: one JSON object (``json``, ``confusion_png``, ``predictions`` and per model the headline metrics;
``markdown`` with ``--markdown``, which also prints the table on stderr).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from perception.data import CloudDataset, normalize_points, select_channels
from perception.labels import CLASS_NAMES
from perception.metrics import confusion_matrix, summarize
from perception.segment import Segmenter

log = logging.getLogger(__name__)


def resolve_device(name: str = "auto") -> torch.device:
    """``"auto"`` -> CUDA when available else CPU; otherwise ``torch.device(name)`` (CUDA must be present)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"unknown device {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name}: no CUDA GPU is available to torch here; use --device cpu or auto")
    return device


@torch.inference_mode()
def evaluate_model(
    model: nn.Module,
    dataset: CloudDataset,
    device: torch.device | str = "cpu",
    seed: int = 0,
    batch_size: int = 8,
    keep_predictions: bool = False,
    class_names: tuple[str, ...] = CLASS_NAMES,
    progress: str | None = None,
    reference_spacing_m: float | None = None,
) -> tuple[dict, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Segment every cloud of ``dataset`` (deterministic sampling) and score it at the sampled points;
    ``class_names``: the model's class map (one name per output); ``progress``: a progress bar (tqdm) with
    this label; ``reference_spacing_m``: density-matched samples (``perception.data.density_matched_sample``,
    as ``perception.segment.Segmenter`` takes them) for a model trained at that spacing, None: N points each.

    Returns:
        ``(metrics, predictions)``: :func:`perception.metrics.summarize` output plus ``"loss"`` (mean
        cross-entropy), and, with ``keep_predictions``, one ``(points (N, 6) xyz metres + rgb, labels (N,),
        pred (N,))`` per cloud.
    """
    was_training = model.training
    model.eval()
    device = torch.device(device)
    cms, kept, losses = [], [], []
    starts = range(0, len(dataset), batch_size)
    if progress is not None:
        starts = tqdm(starts, desc=progress, unit="batch", mininterval=1.0, delay=1.0)
    n_out = len(class_names)  # the model's outputs, as its logits say
    matched = 0  # clouds given more than N points

    def run(raw: list[np.ndarray], ys: list[np.ndarray], scale: float) -> list[np.ndarray]:
        nonlocal n_out
        x = torch.from_numpy(select_channels(normalize_points(np.stack(raw)), model)).to(device)
        y = torch.from_numpy(np.stack(ys)).to(device)
        logits = model(x, centroid_scale=scale)
        loss = float(nn.functional.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1)))
        losses.extend([loss] * len(raw))
        n_out = logits.shape[-1]
        return list(logits.argmax(-1).cpu().numpy())

    for start in starts:
        chunk = range(start, min(start + batch_size, len(dataset)))
        samples = [dataset.eval_sample_matched(i, seed, reference_spacing_m) for i in chunk]
        plain = [k for k, (_, _, scale) in enumerate(samples) if scale == 1.0]
        preds: dict[int, np.ndarray] = {}
        if plain:  # clouds of the training density: one batch of N points each
            out = run([samples[k][0] for k in plain], [samples[k][1] for k in plain], 1.0)
            preds.update(zip(plain, out))
        for k, (xi, yi, scale) in enumerate(samples):  # denser samples: one cloud at a time
            if k not in preds:
                preds[k] = run([xi], [yi], scale)[0]
                matched += 1
        for k, (xi, yi, _) in enumerate(samples):
            cms.append(confusion_matrix(yi, preds[k], n_out))
            if keep_predictions:
                kept.append((xi, yi, preds[k]))
    model.train(was_training)
    metrics = summarize(cms, class_names)
    metrics["loss"] = float(np.mean(losses))
    metrics["density_matched_clouds"] = matched
    return metrics, kept


def evaluate_segmenter(
    segmenter: Segmenter,
    dataset: CloudDataset,
    seed: int = 0,
    keep_predictions: bool = False,
    class_names: tuple[str, ...] = CLASS_NAMES,
    progress: str | None = None,
    per_point: bool = True,
) -> tuple[dict, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Label each (cleaned) cloud of ``dataset`` as ``safflower segment`` labels it (``segmenter.predict``,
    its votes; cloud i sampled with ``rng([seed, i])``) and score every point (``per_point``) or the first
    vote's network points (the points :func:`evaluate_model` scores: the same sample). Returns what
    :func:`evaluate_model` returns (``"loss"`` None: the segmenter gives labels, not logits), predictions
    over the points scored."""
    cms, kept = [], []
    matched = 0  # clouds given more than N points
    items = range(len(dataset))
    if progress is not None:
        items = tqdm(items, desc=progress, unit="cloud", mininterval=1.0, delay=1.0)
    for i in items:
        points, labels = dataset.cloud(i)
        pred, first = segmenter.predict_sampled(points, rng=np.random.default_rng([seed, i]))
        matched += len(first) > segmenter.num_points
        if not per_point:
            points, labels, pred = points[first], labels[first], pred[first]
        cms.append(confusion_matrix(labels, pred, len(class_names)))
        if keep_predictions:
            kept.append((points, labels, pred))
    metrics = summarize(cms, class_names)
    metrics["loss"] = None
    metrics["density_matched_clouds"] = matched
    return metrics, kept


def save_confusion_png(
    cm: np.ndarray, path: str | Path, title: str = "", class_names: tuple[str, ...] = CLASS_NAMES
) -> None:
    """Row-normalised confusion matrix heat map (rows: true class) with counts."""
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: figures only

    cm = np.asarray(cm, dtype=np.float64)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(5, 4.4))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(cm)):
        for j in range(len(cm)):
            ax.text(j, i, f"{norm[i, j]:.2f}\n{int(cm[i, j])}", ha="center", va="center", fontsize=8,
                    color="white" if norm[i, j] > 0.5 else "black")  # fmt: skip
    ax.set_xticks(range(len(cm)), class_names[: len(cm)], rotation=30)
    ax.set_yticks(range(len(cm)), class_names[: len(cm)])
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown_table(results: list[dict]) -> str:
    """A table like the paper's Table 3 (percent), plus the per-cloud mIoU and parameter count."""
    names = list(dict.fromkeys(c for r in results for c in r["iou"]))  # every model's classes, in order
    head = ["Model", "Profile", "Accuracy (%)", *(f"IoU {c} (%)" for c in names), "mIoU (%)"]
    head += ["mIoU per cloud (%)", "Params"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        ious = [("-" if r["iou"].get(c) is None else f"{100 * r['iou'][c]:.2f}") for c in names]
        row = [r["model"], r["profile"], f"{100 * r['accuracy']:.2f}", *ious, f"{100 * r['miou']:.2f}"]
        row += [f"{100 * r['miou_per_cloud']:.2f}", f"{r['params']:,}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
