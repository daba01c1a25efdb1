"""Segmentation metrics: confusion matrix, accuracy, per-class IoU and the two mIoU definitions.

- ``miou``: per-class IoU from ONE confusion matrix summed over the whole split, then the class mean
  (classes absent from both labels and predictions are skipped).
- ``miou_per_cloud``: each cloud's class-mean IoU, then the mean over clouds; a class absent from a cloud and
  not predicted in it counts as IoU 1 (ShapeNet-style). This is probably how the paper's mIoU was averaged.

All values are fractions in 0..1.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perception.labels import CLASS_NAMES, NUM_CLASSES


def confusion_matrix(labels: np.ndarray, pred: np.ndarray, num_classes: int = NUM_CLASSES) -> np.ndarray:
    """Counts ``cm[true, predicted]``.

    Args:
        labels: (N,) int true class ids in 0..num_classes-1.
        pred: (N,) int predicted class ids.

    Returns:
        (num_classes, num_classes) int64.
    """
    labels = np.asarray(labels).ravel().astype(np.int64)
    pred = np.asarray(pred).ravel().astype(np.int64)
    if labels.shape != pred.shape:
        raise ValueError(f"labels and pred must have the same length, got {labels.shape} and {pred.shape}")
    for name, a in (("labels", labels), ("pred", pred)):
        if a.size and (a.min() < 0 or a.max() >= num_classes):
            raise ValueError(f"{name} must be class ids in 0..{num_classes - 1}, got {a.min()}..{a.max()}")
    return np.bincount(labels * num_classes + pred, minlength=num_classes**2).reshape(
        num_classes, num_classes
    )


def accuracy(cm: np.ndarray) -> float:
    """Fraction of points classified correctly (nan for an empty matrix)."""
    total = cm.sum()
    return float(np.trace(cm) / total) if total else float("nan")


def iou_per_class(cm: np.ndarray, absent: float = float("nan")) -> np.ndarray:
    """IoU = TP / (TP + FP + FN) per class; ``absent`` where a class is in neither labels nor predictions.

    Returns:
        (C,) float64.
    """
    cm = np.asarray(cm, dtype=np.float64)
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / np.where(union > 0, union, 1.0), absent)
    return iou


def mean_iou(cm: np.ndarray) -> float:
    """Class mean of :func:`iou_per_class` over the classes present (labels or predictions)."""
    iou = iou_per_class(cm)
    return float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan")


def cloud_miou(cm: np.ndarray) -> float:
    """One cloud's class-mean IoU, ShapeNet-style (absent and not predicted -> 1)."""
    return float(iou_per_class(cm, absent=1.0).mean())


def summarize(cms: Sequence[np.ndarray], class_names: Sequence[str] = CLASS_NAMES) -> dict:
    """Split metrics from per-cloud confusion matrices.

    Returns:
        ``{"accuracy", "iou": {class: IoU}, "miou", "miou_per_cloud", "n_clouds", "confusion"}`` where
        ``confusion`` is the summed matrix as nested lists; IoU of a class never seen is ``None``.
    """
    if len(cms) == 0:
        raise ValueError("no clouds to summarise")
    total = np.sum(np.stack(cms), axis=0)
    iou = iou_per_class(total)
    return {
        "accuracy": accuracy(total),
        "iou": {name: (None if np.isnan(v) else float(v)) for name, v in zip(class_names, iou)},
        "miou": mean_iou(total),
        "miou_per_cloud": float(np.mean([cloud_miou(cm) for cm in cms])),
        "n_clouds": len(cms),
        "confusion": total.tolist(),
    }
