"""The pooled table of several (LiDAR, camera) pairs a shipped verifier learns from."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from ..tables import frame_id
from ._confirmed import QUANTILE_SHARE, with_confirmed
from ._quantiles import with_quantiles

#: Frame ids of the ``k``-th pooled pair are shifted by ``k * FRAME_OFFSET``: KITTI's
#: frames stay below it, so every pair's frames stay apart and six digits long.
FRAME_OFFSET = 10_000


def _shifted(table: pd.DataFrame, k: int) -> pd.DataFrame:
    frame = table["frame"].astype(str).astype(np.int64) + k * FRAME_OFFSET
    return table.assign(frame=frame.map(frame_id))


def pool_pairs(
    lidars: Mapping[str, pd.DataFrame],
    cameras: Mapping[str, pd.DataFrame],
    ground_truth: pd.DataFrame,
    image_sizes: pd.DataFrame,
    frames: Sequence[str],
    camera: str = "camera",
    scores: str = "quantile",
    iou_threshold: float = 0.5,
    quantile_share=None,
) -> dict:
    """Every (LiDAR, camera) pair on ``frames`` as one table, scores as quantiles.

    The ``k``-th pair's frames are renamed ``frame + k * FRAME_OFFSET`` (its ground truth
    and image sizes with them), so that pairs never share a frame; every camera is named
    ``camera``. Quantiles are computed within each detector's own outputs on ``frames``;
    with ``scores='confirmed'`` the LiDAR's become the share of its boxes the pair's camera
    confirms at that quantile (:func:`with_confirmed`, matched at ``iou_threshold``, the
    quantile's share ``quantile_share``, default :data:`QUANTILE_SHARE`).

    Returns
    -------
    pooled : dict
        ``lidar``, ``cameras`` (``{camera: table}``), ``ground_truth``, ``image_sizes``
        and ``detector`` (the LiDAR name of every row of ``lidar``).
    """
    if scores not in ("quantile", "confirmed"):
        raise ValueError(f"pool_pairs: scores={scores!r}; expected 'quantile' or 'confirmed'")
    if (len(lidars) * len(cameras) + 1) * FRAME_OFFSET >= 1_000_000:
        raise ValueError(f"pool_pairs: at most {1_000_000 // FRAME_OFFSET - 1} pairs")
    keep = pd.Index([str(f) for f in frames])

    def on(table):
        return table[table["frame"].astype(str).isin(keep)].reset_index(drop=True)

    parts: dict[str, list] = {"lidar": [], "camera": [], "gt": [], "sizes": [], "who": []}
    gt, sizes = on(ground_truth), on(image_sizes)
    camera_on = {name: on(t) for name, t in cameras.items()}
    camera_q = {name: with_quantiles(t) for name, t in camera_on.items()}
    share = QUANTILE_SHARE if quantile_share is None else quantile_share  # or one per class
    k = 0
    for name, table in lidars.items():
        table = on(table)
        quantiles = with_quantiles(table) if scores == "quantile" else None
        for cam_name, cam in camera_on.items():
            # confirmed: the pair's camera's word on what the detector's scores mean
            det = (
                quantiles
                if scores == "quantile"
                else with_confirmed(table, cam, iou_threshold, share)
            )
            k += 1
            parts["lidar"].append(_shifted(det, k))
            parts["camera"].append(_shifted(camera_q[cam_name], k))
            parts["gt"].append(_shifted(gt, k))
            parts["sizes"].append(_shifted(sizes, k))
            parts["who"].append(np.full(len(det), name, dtype=object))
    return {
        "lidar": pd.concat(parts["lidar"], ignore_index=True),
        "cameras": {camera: pd.concat(parts["camera"], ignore_index=True)},
        "ground_truth": pd.concat(parts["gt"], ignore_index=True),
        "image_sizes": pd.concat(parts["sizes"], ignore_index=True),
        "detector": np.concatenate(parts["who"]),
    }
