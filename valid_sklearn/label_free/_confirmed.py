"""A detector's scores as the share of its boxes the camera confirms at that score: what a
score means to the camera, the same for a detector writing 4 boxes a frame or 30.

A quantile says where a box ranks among its detector's outputs; a detector that adds weak
candidates moves every box up. The camera's confirmation rate at a quantile (the share of
the boxes scoring about as high that a camera box of their class overlaps by the IoU
threshold) is read from the unlabelled outputs too, and stays low for weak candidates
however many there are. It is fitted per class as an isotonic regression of "confirmed" on
the quantile (non-decreasing in the score); a small share of the quantile is added so that
the order within a class is the detector's, ties kept (KITTI AP of the LiDAR ranking
unchanged).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ._quantiles import score_quantiles

#: The quantile's least share in a confirmed score: enough to keep the detector's order
#: within a class where the isotonic fit is flat, too little to move a box across its steps
#: (``fit_label_free`` races larger ones: ``pretrained.QUANTILE_SHARES``).
QUANTILE_SHARE = 1e-3


def match_threshold(model) -> float:
    """The 2D IoU a label-free model's one camera matches at (its features' threshold)."""
    t = model.features["iou_threshold"]
    return float(t[model.camera_names[0]] if isinstance(t, Mapping) else t)


def camera_confirmed(
    lidar: pd.DataFrame, camera: pd.DataFrame, iou_threshold: float = 0.5
) -> np.ndarray:
    """Whether a camera box of the same class and frame overlaps each LiDAR box's 2D box by
    ``iou_threshold`` or more (the match :class:`~valid_sklearn.FeatureBuilder` makes).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import camera_confirmed
    >>> box = {"x1": 0.0, "y1": 0.0, "x2": 10.0, "y2": 10.0, "score": 0.9}
    >>> lidar = pd.DataFrame([{"frame": "000001", "type": "Car", **box},
    ...                       {"frame": "000002", "type": "Car", **box}])
    >>> camera = pd.DataFrame([{"frame": "000001", "type": "Car", **box, "x2": 8.0}])
    >>> camera_confirmed(lidar, camera).tolist(), camera_confirmed(lidar, camera, 0.9).tolist()
    ([True, False], [False, False])
    """
    import warnings

    from ..features import FeatureBuilder
    from ..tables import ValidSklearnWarning

    if not len(lidar):
        return np.zeros(0, dtype=bool)
    with warnings.catch_warnings():  # the pipeline's own check says them, in the caller's names
        warnings.simplefilter("ignore", ValidSklearnWarning)
        features = FeatureBuilder({"camera": camera}, iou_threshold=iou_threshold).fit(lidar)
    iou = list(features.get_feature_names_out()).index("camera_iou")
    return features.transform(lidar)[:, iou] > 0  # 0 where nothing matches


def confirmation_curves(
    quantiles: np.ndarray, types: np.ndarray, confirmed: np.ndarray
) -> dict[str, list[np.ndarray]]:
    """Each class's confirmation rate as a function of the score quantile: the knots
    ``[q, rate]`` of an isotonic regression of ``confirmed`` on ``quantiles``.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.label_free import confirmation_curves
    >>> q, types = np.array([0.1, 0.3, 0.5, 0.7, 0.9]), np.array(["Car"] * 5)
    >>> knots = confirmation_curves(q, types, np.array([0, 1, 0, 1, 1]))["Car"]
    >>> knots[1].tolist()
    [0.0, 0.5, 0.5, 1.0, 1.0]
    """
    from sklearn.isotonic import IsotonicRegression

    curves = {}
    for name in np.unique(types):  # a handful of classes
        rows = types == name
        fit = IsotonicRegression(out_of_bounds="clip").fit(
            quantiles[rows], confirmed[rows].astype(np.float64)
        )
        curves[str(name)] = [fit.X_thresholds_, fit.y_thresholds_]
    return curves


def confirmed_scores(
    quantiles: np.ndarray,
    types: np.ndarray,
    curves: Mapping[str, list],
    share: float | Mapping[str, float] = QUANTILE_SHARE,
) -> np.ndarray:
    """Every quantile read through its class's curve (:func:`confirmation_curves`):
    ``(1 - share) * rate + share * quantile``, ``share`` one for every class or each
    class's own; NaN for a class without a curve or share.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.label_free import confirmation_curves, confirmed_scores
    >>> q, types = np.array([0.125, 0.375, 0.625, 0.875]), np.array(["Car"] * 4)
    >>> curves = confirmation_curves(q, types, np.array([False, True, False, True]))
    >>> confirmed_scores(q, types, curves).round(4).tolist()
    [0.0001, 0.4999, 0.5001, 0.9999]
    """
    out = np.full(len(quantiles), np.nan)
    for name in np.unique(types):
        curve = curves.get(str(name))
        s = share.get(str(name)) if isinstance(share, Mapping) else share
        if curve is None or s is None:
            continue
        rows = types == name
        q = quantiles[rows]
        out[rows] = (1 - s) * np.interp(q, curve[0], curve[1]) + s * q
    return out


def fit_curves(lidar: pd.DataFrame, camera: pd.DataFrame, iou_threshold: float):
    """``lidar``'s quantiles, class names and each class's confirmation curve fitted on it
    and ``camera`` (what a result set and a reference are read through)."""
    q = score_quantiles(lidar)
    types = lidar["type"].astype(str).to_numpy()
    return q, types, confirmation_curves(q, types, camera_confirmed(lidar, camera, iou_threshold))


def with_confirmed(
    lidar: pd.DataFrame,
    camera: pd.DataFrame,
    iou_threshold: float = 0.5,
    share: float | Mapping[str, float] = QUANTILE_SHARE,
) -> pd.DataFrame:
    """``lidar`` with its scores replaced by their confirmed scores within it (its quantiles
    through the curves fitted on it and ``camera``): what a model of
    ``fit_label_free(scores='confirmed')`` reads.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.label_free import with_confirmed
    >>> data = load_kitti_val()
    >>> lidar = data.lidar["pointrcnn"]
    >>> scored = with_confirmed(lidar, data.cameras["fpointnet"])
    >>> car = (lidar["type"] == "Car").to_numpy()
    >>> top = lidar["score"].to_numpy() >= lidar["score"][car].quantile(0.9)
    >>> [round(float(scored["score"][car & m].mean()), 2) for m in (top, ~top)]
    [1.0, 0.64]
    """
    if not len(lidar):
        return lidar
    q, types, curves = fit_curves(lidar, camera, iou_threshold)
    return lidar.assign(score=confirmed_scores(q, types, curves, share))
