"""A detector's scores as quantiles: within its own outputs, or among a stored reference of
them (what the label-free model reads in place of a score)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ._guard import boxes_per_frame


def score_quantiles(table: pd.DataFrame) -> np.ndarray:
    """The mid-rank quantile of every row's ``score`` among the rows of its class.

    ``(n_below + n_equal / 2) / n`` of the rows of the same ``type``: in (0, 1), ties
    equal, the order within a class kept (KITTI AP, evaluated per class, is unchanged).
    Only ``type`` and ``score`` are read: no label column.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import score_quantiles
    >>> t = pd.DataFrame({"type": ["Car", "Car", "Car", "Car", "Cyclist"],
    ...                   "score": [0.9, 120.0, 0.9, 0.1, 0.3]})
    >>> score_quantiles(t).tolist()
    [0.5, 0.875, 0.5, 0.125, 0.5]
    """
    types = table["type"].astype(str).to_numpy()
    score = table["score"].to_numpy(dtype=np.float64)
    return quantiles_against(types, score, _sorted_by_class(types, score))


def _sorted_by_class(types: np.ndarray, score: np.ndarray) -> dict[str, np.ndarray]:
    """Each class's scores, sorted."""
    return {str(n): np.sort(score[types == n]) for n in np.unique(types)}


def with_quantiles(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with its scores replaced by :func:`score_quantiles`."""
    return table.assign(score=score_quantiles(table)) if len(table) else table


def quantiles_against(
    types: np.ndarray, scores: np.ndarray, reference: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Every score's mid-rank quantile among the sorted ``reference`` scores of its class:
    what :func:`score_quantiles` gives a box of the reference set, for a box of any frame.
    NaN for a class the reference lacks.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.label_free import quantiles_against
    >>> ref = {"Car": np.array([0.1, 0.9, 0.9, 120.0])}
    >>> quantiles_against(np.array(["Car", "Car", "Van"]), np.array([0.9, 200.0, 0.5]), ref)
    array([0.5, 1. , nan])
    """
    out = np.full(len(scores), np.nan)
    for name in np.unique(types):  # a handful of classes
        ref = reference.get(str(name))
        if ref is None:
            continue
        rows = types == name
        s = scores[rows]
        out[rows] = (np.searchsorted(ref, s, "left") + np.searchsorted(ref, s, "right")) / (
            2.0 * len(ref)
        )
    return out


def score_reference(
    lidar: pd.DataFrame, camera: pd.DataFrame, camera_name: str, iou_threshold=None
) -> dict:
    """A detector's and its camera's unlabelled outputs, kept as what a label-free model
    needs to rank one frame's scores: each class's sorted scores, and the LiDAR's boxes a
    frame for the guard (see :func:`with_reference`); with ``iou_threshold`` (a model of
    confirmed scores) also each class's confirmation curve at it
    (``confirmation``, :func:`~valid_sklearn.label_free.confirmation_curves`).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import score_reference
    >>> lidar = pd.DataFrame({"frame": ["000001"] * 3, "type": ["Car"] * 3,
    ...                       "score": [0.9, 0.2, 0.5]})
    >>> ref = score_reference(lidar, lidar, "rgb")
    >>> ref["lidar"]["Car"].tolist(), ref["boxes_per_frame"], ref["camera_name"]
    ([0.2, 0.5, 0.9], {'Car': 3.0}, 'rgb')
    """

    def sorted_scores(table):
        types = table["type"].astype(str).to_numpy()
        return _sorted_by_class(types, table["score"].to_numpy(dtype=np.float64))

    reference = {
        "lidar": sorted_scores(lidar),
        "camera": sorted_scores(camera),
        "camera_name": str(camera_name),
        "boxes_per_frame": boxes_per_frame(lidar),
    }
    if iou_threshold is not None:
        from ._confirmed import camera_confirmed, confirmation_curves

        hit = camera_confirmed(lidar, camera, iou_threshold)
        types = lidar["type"].astype(str).to_numpy()
        reference["confirmation"] = confirmation_curves(score_quantiles(lidar), types, hit)
    return reference


def with_reference(model, lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame]):
    """A label-free model with a reference of the detector's unlabelled outputs stored in
    it (``features['reference']``, :func:`score_reference`), so that it ranks one frame's
    scores as it ranks a result set's.

    Parameters
    ----------
    model : SavedModel
        A label-free model (:func:`~valid_sklearn.load_pretrained`).
    lidar : DataFrame
        The detector's outputs on frames like the ones it will verify (a few hundred
        frames); only ``frame``, ``type`` and ``score`` are read, no label.
    cameras : dict of str to DataFrame
        The one camera of any name, on the same frames; ``verify`` then takes it by
        that name.

    Returns
    -------
    model : SavedModel
        A copy holding each class's sorted LiDAR and camera scores and the LiDAR's boxes a
        frame (which the guard checks once). With the whole result set as its reference a
        frame's answer is what ``rescore`` gives that set, bit for bit.

    Examples
    --------
    >>> from valid_sklearn import FrameVerifier, load_pretrained
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["pointrcnn"], data.cameras["fpointnet"]
    >>> model = load_pretrained().with_reference(lidar, {"rgb": cam})
    >>> verifier = FrameVerifier.from_saved(model, image_sizes=data.image_sizes)
    >>> out = verifier.verify(lidar[lidar["frame"] == "000008"],
    ...                       {"rgb": cam[cam["frame"] == "000008"]})
    >>> whole = load_pretrained().rescore(lidar, {"rgb": cam}, data.image_sizes,
    ...                                   drop_rejected=False)
    >>> bool((out["score"] == whole.loc[out.index, "score"]).all())
    True
    """
    from dataclasses import replace

    from ..tables import validate_table

    if not model.label_free:
        raise ValueError(
            "with_reference: the model reads the detector's own scores; a reference is for a "
            "label-free model (load_pretrained)"
        )
    if len(cameras) != len(model.camera_names):
        raise ValueError(
            f"with_reference: the model takes {len(model.camera_names)} camera(s) of any "
            f"name; got {len(cameras)}"
        )
    ((name, camera),) = cameras.items()
    lidar = validate_table(lidar, require_score=True, name="lidar")
    camera = validate_table(camera, require_score=True, name=f"camera {name!r}")
    if not len(lidar):
        raise ValueError("with_reference: lidar holds no box; expected the detector's outputs")
    from ._confirmed import match_threshold

    confirmed = model.features["scores"] == "confirmed"
    reference = score_reference(lidar, camera, name, match_threshold(model) if confirmed else None)
    return replace(model, features={**model.features, "reference": reference})
