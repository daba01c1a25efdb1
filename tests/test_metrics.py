"""Metrics on hand-made confusion matrices: accuracy, IoU, and the two mIoU definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from perception import metrics as m


def test_confusion_matrix_counts_true_by_pred():
    cm = m.confusion_matrix(np.array([0, 0, 1, 2, 3, 3]), np.array([0, 1, 1, 2, 3, 2]))
    expected = np.zeros((4, 4), dtype=np.int64)
    for t, p in [(0, 0), (0, 1), (1, 1), (2, 2), (3, 3), (3, 2)]:
        expected[t, p] += 1
    np.testing.assert_array_equal(cm, expected)
    with pytest.raises(ValueError, match="same length"):
        m.confusion_matrix(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="0..3"):
        m.confusion_matrix(np.array([4]), np.array([0]))


def test_iou_accuracy_on_hand_matrix():
    cm = np.array([[8, 2, 0, 0], [1, 4, 0, 0], [0, 0, 10, 0], [0, 0, 5, 5]])
    assert m.accuracy(cm) == pytest.approx(27 / 35)
    iou = m.iou_per_class(cm)
    np.testing.assert_allclose(iou, [8 / 11, 4 / 7, 10 / 15, 5 / 10])
    assert m.mean_iou(cm) == pytest.approx(np.mean([8 / 11, 4 / 7, 10 / 15, 5 / 10]))


def test_absent_class_skipped_in_split_miou_but_counts_one_per_cloud():
    cm = np.diag([5, 5, 5, 0])  # class 3 neither present nor predicted
    assert math.isnan(m.iou_per_class(cm)[3])
    assert m.mean_iou(cm) == 1.0
    assert m.cloud_miou(cm) == 1.0
    cm2 = np.array([[5, 0, 0, 1], [0, 5, 0, 0], [0, 0, 5, 0], [0, 0, 0, 0]])  # class 3 predicted, absent
    assert m.iou_per_class(cm2)[3] == 0.0
    assert m.cloud_miou(cm2) == pytest.approx((5 / 6 + 1 + 1 + 0) / 4)


def test_two_miou_definitions_differ():
    """Split mIoU pools counts; per-cloud mIoU averages clouds (the paper's Table 3 mismatch)."""
    a = np.diag([100, 100, 100, 100])
    b = np.array([[0, 10, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])
    s = m.summarize([a, b])
    assert s["n_clouds"] == 2
    assert s["miou_per_cloud"] == pytest.approx((1.0 + 0.5) / 2)  # b: IoU 0, 0, 1, 1
    assert s["miou"] == pytest.approx(np.mean([100 / 110, 100 / 110, 1, 1]))
    assert set(s["iou"]) == {"filament", "fruit_ball", "leaf", "stem"}
    assert 0 <= s["accuracy"] <= 1
    with pytest.raises(ValueError):
        m.summarize([])
