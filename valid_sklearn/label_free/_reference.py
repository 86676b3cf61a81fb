"""A label-free model's reference of a detector's unlabelled outputs: what it keeps of them
(sorted scores, boxes a frame, confirmation curves) so that one frame is read as the result
set would be, and the check of a reference read from a model file."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .. import _schema
from ._confirmed import fit_curves, match_threshold
from ._guard import boxes_per_frame
from ._quantiles import _sorted_by_class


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
        reference["confirmation"] = fit_curves(lidar, camera, iou_threshold)[2]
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
    confirmed = model.features["scores"] == "confirmed"
    reference = score_reference(lidar, camera, name, match_threshold(model) if confirmed else None)
    return replace(model, features={**model.features, "reference": reference})


def check_reference(path, reference, scores: str = "quantile") -> None:
    """A label-free model's reference (``SavedModel.with_reference``), typed: each class's
    scores finite and sorted, the camera's name, the boxes a frame."""
    if reference is None:
        return
    at = f"{path}: field 'features.reference'"
    keys = ("lidar", "camera", "camera_name", "boxes_per_frame")
    _schema.fields(reference, at, (*keys, "confirmation"), keys)
    if not isinstance(reference["camera_name"], str):
        raise ValueError(f"{at}, field 'camera_name': expected a string")
    _schema.number_map(reference["boxes_per_frame"], f"{at}, field 'boxes_per_frame'")
    for side in ("lidar", "camera"):
        for cls, v in _schema.fields(
            reference[side], f"{at}, field '{side}'", reference[side]
        ).items():
            where = f"{at}, field '{side}.{cls}'"
            v = _schema.array(v, where, (len(v),) if hasattr(v, "__len__") else (1,))
            if not len(v) or (np.diff(v) < 0).any():
                raise ValueError(f"{where}: expected the class's scores, sorted, at least one")
    if (scores == "confirmed") != ("confirmation" in reference):
        raise ValueError(
            f"{at}, field 'confirmation': expected it exactly where the model reads confirmed "
            f"scores (this one: {scores!r})"
        )
    curves = reference.get("confirmation")
    if curves is None:
        return
    for cls, curve in _schema.fields(curves, f"{at}, field 'confirmation'", reference["lidar"],
                                     reference["lidar"]).items():  # fmt: skip
        where = f"{at}, field 'confirmation.{cls}'"
        if not isinstance(curve, list | tuple) or len(curve) != 2:
            raise ValueError(f"{where}: expected [quantiles, rates]")
        n = len(curve[0]) if hasattr(curve[0], "__len__") else 0
        q, rate = (_schema.array(c, where, (n,)) for c in curve)
        if (
            not n
            or (np.diff(q) <= 0).any()
            or (np.diff(rate) < 0).any()
            or not ((rate >= 0) & (rate <= 1)).all()
        ):
            raise ValueError(
                f"{where}: expected increasing quantiles and non-decreasing rates in [0, 1], "
                "at least one knot"
            )
