"""Training targets: is a detection a real object (overlap with ground truth of its class)?"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np
import pandas as pd

from ._pairs import table_pairs
from .geometry import pair_overlap
from .metrics._devkit import MIN_HEIGHT, NEIGHBOUR_CLASS
from .tables import BOX_2D, BOX_3D, ValidSklearnWarning, validate_table

__all__ = ["label_detections", "DEFAULT_IOU_THRESHOLDS"]

#: The KITTI overlap per class, used as the training target by VaLID.
DEFAULT_IOU_THRESHOLDS: dict[str, float] = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}
_METRICS = ("3d", "bev", "2d")


def _best_overlap(
    det: pd.DataFrame, gt: pd.DataFrame, metric: str, same_class: bool, criterion="union"
) -> np.ndarray:
    """Per detection, the largest overlap with a ground-truth row of the same frame."""
    i, j = table_pairs(det, gt, same_class)
    cols = list(BOX_2D if metric == "2d" else BOX_3D)
    ov = pair_overlap(det[cols].to_numpy()[i], gt[cols].to_numpy()[j], metric, criterion)
    best = np.zeros(len(det))
    np.maximum.at(best, i, ov)
    return best


def _warn_case(det: pd.DataFrame, gt: pd.DataFrame, thresholds: Mapping[str, float]) -> None:
    """Class names are matched exactly: say so when they differ only by case."""
    known = {t.lower(): t for t in [*map(str, pd.unique(gt["type"])), *thresholds]}
    for t in map(str, pd.unique(det["type"])):
        other = known.get(t.lower())
        if other is not None and other != t and t not in thresholds:
            warnings.warn(
                f"detections: class {t!r} differs only by case from {other!r}; class names "
                f"are matched exactly, so its boxes are all labelled 0 (rename it {other!r})",
                ValidSklearnWarning,
                stacklevel=3,
            )


def label_detections(
    detections: pd.DataFrame,
    ground_truth: pd.DataFrame,
    iou_thresholds: Mapping[str, float] | None = None,
    metric: str = "3d",
    return_ignored: bool = False,
):
    """Label each detection 1 when it overlaps a ground-truth box of its class enough.

    Parameters
    ----------
    detections : DataFrame
        Box table (LiDAR detections).
    ground_truth : DataFrame
        KITTI labels of the same frames.
    iou_thresholds : mapping of str to float, default=None
        Minimum overlap (``>=``) per class; ``None`` means ``{'Car': 0.7, 'Pedestrian': 0.5,
        'Cyclist': 0.5}``. Detections of a class not listed are labelled 0.
    metric : {'3d', 'bev', '2d'}, default='3d'
        Rotated 3D IoU, bird's-eye-view IoU or image-box IoU.
    return_ignored : bool, default=False
        Also return which detections the KITTI evaluation would not count whatever their
        label: under the loosest minimum height (25 px), inside a DontCare region (2D overlap
        over the detection's area above the class threshold) or overlapping a neighbouring
        class (Van for Car, Person_sitting for Pedestrian) at the threshold while matching
        none of its own class. Useful as zero sample weights.

    Returns
    -------
    labels : ndarray of int of shape (n_detections,)
        Aligned with the rows of ``detections``.
    ignored : ndarray of bool of shape (n_detections,)
        Only when ``return_ignored``.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import label_detections
    >>> data = load_kitti_val()
    >>> y = label_detections(data.lidar["pointgnn"], data.ground_truth)
    >>> int(y.sum()), len(y)
    (9979, 16057)
    """
    if metric not in _METRICS:
        raise ValueError(
            f"The 'metric' parameter of label_detections must be one of '3d', "
            f"'bev', '2d'. Got {metric!r} instead."
        )
    det = validate_table(detections, require_score=False, name="detections")
    gt = validate_table(ground_truth, name="ground_truth")
    thresholds = dict(DEFAULT_IOU_THRESHOLDS if iou_thresholds is None else iou_thresholds)
    _warn_case(det, gt, thresholds)
    need = det["type"].map(thresholds).to_numpy(dtype=float)  # NaN for unlisted classes
    best = _best_overlap(det, gt, metric, same_class=True)
    labels = (best >= need).astype(np.int64)
    if not return_ignored:
        return labels

    lower = gt["type"].astype(str).str.lower()
    small = (det["y2"] - det["y1"]).to_numpy() < min(MIN_HEIGHT)
    dontcare = gt[(lower == "dontcare").to_numpy()]
    cover = _best_overlap(det, dontcare, "2d", same_class=False, criterion="a")
    in_dontcare = cover > np.nan_to_num(need, nan=np.inf)
    # a neighbour (Van, Person_sitting) relabelled as the class it shadows
    shadow = {v.lower(): k for k, v in NEIGHBOUR_CLASS.items()}
    as_own = lower.map(shadow)
    neighbours = gt[as_own.notna().to_numpy()].assign(type=as_own.dropna().to_numpy())
    near_neighbour = _best_overlap(det, neighbours, metric, same_class=True) >= need
    ignored = small | in_dontcare | (near_neighbour & (labels == 0))
    return labels, ignored
