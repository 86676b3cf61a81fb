"""The CLOCs-style peer's inputs: every pair of a LiDAR box and an overlapping camera box of
its class and frame, as CLOCs' pair features, and its training weights."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .._pairs import table_pairs
from ..geometry import iou_2d
from ..labels import DEFAULT_IOU_THRESHOLDS, label_detections
from ..tables import BOX_2D, validate_table

__all__ = [
    "MAX_DISTANCE",
    "SENTINEL",
    "box_distance",
    "pair_features",
    "pair_fusion_weights",
    "pair_matrix",
]

#: CLOCs' value for the IoU and camera score of a LiDAR box that no camera box overlaps.
SENTINEL = -10.0
#: CLOCs divides the box's distance from the sensor by this (metres).
MAX_DISTANCE = 82.0


def pair_features(
    lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame]
) -> tuple[np.ndarray, np.ndarray]:
    """CLOCs' pair features of every LiDAR box, without a loop over boxes.

    For every LiDAR box and every box of each camera with the same class and frame and a
    2D IoU > 0: ``[IoU, LiDAR score, camera score, distance / 82 m, camera one-hot...]``;
    a LiDAR box that no camera box overlaps gets one row ``[-10, score, -10, distance,
    0...]`` (CLOCs' sentinel). The distance is ``sqrt(x**2 + z**2)`` of the box's location
    (0 where the table has no 3D location).

    Parameters
    ----------
    lidar : DataFrame
        LiDAR box table.
    cameras : dict of str to DataFrame
        Camera box tables; their pairs are pooled together, a one-hot column per camera
        saying which one a pair comes from.

    Returns
    -------
    features : ndarray of shape (n_pairs, 4 + n_cameras)
        Rows grouped by LiDAR box, in the order of ``lidar``'s rows.
    owner : ndarray of int of shape (n_pairs,)
        The LiDAR row (position) of every pair.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.peers import pair_features
    >>> lidar = pd.DataFrame({"frame": ["000001"] * 2, "type": "Car", "x1": [0.0, 200],
    ...                       "y1": 0.0, "x2": [100.0, 300], "y2": 50.0, "x": 3.0,
    ...                       "z": 4.0, "score": [0.9, 0.4]})
    >>> cam = lidar.iloc[:1].assign(x1=50.0, x2=150.0, score=0.8)
    >>> f, owner = pair_features(lidar, {"rgb": cam})
    >>> f.round(3).tolist(), owner.tolist()
    ([[0.333, 0.9, 0.8, 0.061, 1.0], [-10.0, 0.4, -10.0, 0.061, 0.0]], [0, 1])
    """
    lidar = validate_table(lidar, require_score=True, name="lidar")
    box = lidar[list(BOX_2D)].to_numpy()
    dist = box_distance(lidar["x"].to_numpy(), lidar["z"].to_numpy())
    blocks = []
    for name, cam in cameras.items():
        cam = validate_table(cam, require_score=True, name=f"cameras[{name!r}]")
        i, j = table_pairs(lidar, cam, same_class=True)
        blocks.append((cam[list(BOX_2D)].to_numpy(), cam["score"].to_numpy(), i, j))
    return pair_matrix(box, lidar["score"].to_numpy(), dist, blocks)


def box_distance(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """CLOCs' distance feature: ``sqrt(x**2 + z**2) / 82 m`` (0 without a 3D location)."""
    return np.nan_to_num(np.hypot(x, z)) / MAX_DISTANCE


def pair_matrix(
    box: np.ndarray, score: np.ndarray, dist: np.ndarray, cameras: list
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pair_features` from plain arrays (shared with the per-frame path).

    ``cameras`` holds, per camera in order, ``(box_c, score_c, i, j)``: its boxes and
    scores and the candidate pairs of LiDAR rows ``i`` and camera rows ``j`` (same frame
    and class).
    """
    n = len(box)
    parts, owners = [], []
    for k, (box_c, score_c, i, j) in enumerate(cameras):
        iou = iou_2d(box[i], box_c[j])
        keep = iou > 0
        i, j, iou = i[keep], j[keep], iou[keep]
        block = np.zeros((len(i), 4 + len(cameras)))
        block[:, 0], block[:, 1] = iou, score[i]
        block[:, 2], block[:, 3] = score_c[j], dist[i]
        block[:, 4 + k] = 1.0
        parts.append(block)
        owners.append(i)
    owner = np.concatenate([*owners, np.zeros(0, np.int64)]).astype(np.int64)
    alone = np.setdiff1d(np.arange(n), owner)
    block = np.zeros((len(alone), 4 + len(cameras)))
    block[:, 0], block[:, 1], block[:, 2], block[:, 3] = (
        SENTINEL,
        score[alone],
        SENTINEL,
        dist[alone],
    )
    features = np.vstack([*parts, block]) if parts else block
    owner = np.concatenate([owner, alone])
    order = np.argsort(owner, kind="stable")  # grouped by LiDAR box, camera order kept
    return features[order], owner[order]


def pair_fusion_weights(
    lidar: pd.DataFrame, ground_truth: pd.DataFrame, band: float = 0.2
) -> np.ndarray:
    """CLOCs' training weights: 0 for boxes between negative and positive overlap.

    A box is positive at the class's 3D IoU (0.7 Car, 0.5 Pedestrian and Cyclist), negative
    at ``band`` less or below (CLOCs: <= 0.5 for Car), ignored in between.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.peers import pair_fusion_weights
    >>> data = load_kitti_val()
    >>> w = pair_fusion_weights(data.lidar["pointgnn"], data.ground_truth)
    >>> int((w == 0).sum())
    1974
    """
    y = label_detections(lidar, ground_truth)
    loose = {c: t - band for c, t in DEFAULT_IOU_THRESHOLDS.items()}
    near = label_detections(lidar, ground_truth, iou_thresholds=loose)
    return np.where((near == 1) & (y == 0), 0.0, 1.0)
