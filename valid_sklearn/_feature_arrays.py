"""VaLID's feature vectors (Eq. 1 of the paper) from plain arrays: the arithmetic that
:meth:`FeatureBuilder.transform <valid_sklearn.FeatureBuilder.transform>`, the per-frame path
and (mirrored) the ONNX graph share, so their rows agree to the last bit."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .geometry import iou_2d

__all__ = ["best_matches", "feature_matrix"]


def _normalised_boxes(box: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(x1, y1, x2, y2) px -> (cx, cy, w, h) as fractions of image width / height."""
    wh = size[:, [0, 1]]
    centre = 0.5 * (box[:, :2] + box[:, 2:])
    extent = box[:, 2:] - box[:, :2]
    return np.hstack([centre / wh, extent / wh])


def best_matches(box: np.ndarray, box_c: np.ndarray, pair_blocks, threshold: float):
    """Best camera box of every LiDAR box among its candidate pairs: (position or -1, IoU).

    ``pair_blocks`` yields ``(i, j)`` blocks of LiDAR and camera positions (same frame and
    class), LiDAR-major; only pairs with IoU ``>= threshold`` count, and of equal IoUs the
    first pair wins.
    """
    kept = [(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))]
    for i, j in pair_blocks:  # only matches kept: a frame with millions of boxes stays small
        iou = iou_2d(box[i], box_c[j])
        ok = iou >= threshold
        kept.append((i[ok], j[ok], iou[ok]))
    i, j, iou = (np.concatenate(v) for v in zip(*kept))
    order = np.lexsort((np.arange(len(i)), -iou, i))
    i, j, iou = i[order], j[order], iou[order]
    first = np.r_[True, i[1:] != i[:-1]] if len(i) else np.zeros(0, bool)
    match = np.full(len(box), -1)
    best = np.zeros(len(box))
    match[i[first]], best[i[first]] = j[first], iou[first]
    return match, best


def feature_matrix(
    lidar: Mapping[str, np.ndarray],
    sizes: np.ndarray,
    cameras: list,
    self_pairs=None,
    code: np.ndarray | None = None,
    n_classes: int = 0,
    matched_flag: bool = False,
) -> np.ndarray:
    """VaLID's feature vectors from plain arrays: what :meth:`FeatureBuilder.transform` and
    :class:`~valid_sklearn.FrameVerifier` both compute, so their rows agree to the last bit.

    Parameters
    ----------
    lidar : mapping of str to ndarray
        ``box`` (n, 4) pixels and ``score`` (n,); with ``self_pairs`` also ``x, z, ry, h, w,
        l`` (n,) each.
    sizes : ndarray of shape (n, 2)
        Image width and height of every row's frame (ones: boxes stay in pixels).
    cameras : list of (box, score, pair_blocks, threshold)
        Per camera, in block order: its boxes (m, 4), scores (m,), the candidate ``(i, j)``
        pairs (see :func:`best_matches`) and its IoU threshold.
    self_pairs : iterable of (i, j) blocks, default=None
        The LiDAR box pairs of the same frame, for the LiDAR-side block (crowding); ``None``
        leaves that block out.
    code : ndarray of int of shape (n,), default=None
        Every row's class index for the one-hot block of ``n_classes`` columns; ``None``
        leaves it out.
    matched_flag : bool, default=False
        A 0/1 column per camera.

    Returns
    -------
    features : ndarray of shape (n, n_features)
    """
    box = lidar["box"]
    blocks = [_normalised_boxes(box, sizes), lidar["score"][:, None]]
    if self_pairs is not None:
        blocks.append(_lidar_3d_block(lidar, self_pairs))
    for box_c, score_c, pair_blocks, threshold in cameras:
        match, iou = best_matches(box, box_c, pair_blocks, threshold)
        hit = match >= 0
        block = np.zeros((len(box), 7 if matched_flag else 6))
        block[hit, :4] = _normalised_boxes(box_c[match[hit]], sizes[hit])
        block[hit, 4] = score_c[match[hit]]
        block[hit, 5] = iou[hit]
        if matched_flag:
            block[hit, 6] = 1.0
        blocks.append(block)
    if code is not None:
        blocks.append((code[:, None] == np.arange(n_classes)).astype(float))
    return np.hstack(blocks)


def _lidar_3d_block(lidar: Mapping[str, np.ndarray], self_pairs) -> np.ndarray:
    """Range, 3D size, yaw and crowding of every LiDAR box (NaN-free: 0 where unknown)."""
    box, ry = lidar["box"], lidar["ry"]
    crowd = np.zeros(len(box))
    for i, j in self_pairs:
        other = i != j
        np.maximum.at(crowd, i[other], iou_2d(box[i[other]], box[j[other]]))
    block = np.column_stack(
        [
            np.hypot(lidar["x"], lidar["z"]),
            lidar["h"],
            lidar["w"],
            lidar["l"],
            np.sin(ry),
            np.cos(ry),
            crowd,
        ]
    )
    return np.nan_to_num(block.astype(float), nan=0.0)
