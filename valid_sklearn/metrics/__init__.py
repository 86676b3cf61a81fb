"""Evaluation: KITTI average precision as a function and as a scikit-learn scorer."""

from ._kitti import CLASSES, DIFFICULTIES, METRICS, kitti_evaluate, kitti_evaluate_scorings
from ._scorer import KittiAPScorer

__all__ = [
    "CLASSES",
    "DIFFICULTIES",
    "METRICS",
    "KittiAPScorer",
    "kitti_evaluate",
    "kitti_evaluate_scorings",
]
