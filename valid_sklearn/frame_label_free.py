"""The label-free model one frame at a time: a frame's scores ranked among a stored
reference of the detector's outputs (:meth:`SavedModel.with_reference
<valid_sklearn.persistence.SavedModel.with_reference>`), then verified as
:class:`~valid_sklearn.FrameVerifier` verifies any frame."""

from __future__ import annotations

import numpy as np

from .frame_verifier import FrameVerifier
from .label_free import _guarded, quantiles_against, say_passed_once, verified_classes
from .tables import empty_table


class LabelFreeFrameVerifier(FrameVerifier):
    """:class:`~valid_sklearn.FrameVerifier` of a label-free model with a reference.

    Made by :meth:`FrameVerifier.from_saved <valid_sklearn.FrameVerifier.from_saved>` (or
    :meth:`~valid_sklearn.FrameVerifier.load`) of such a model. ``verify`` takes the one
    camera under the reference's camera name; a box of a class the model or its reference
    does not know passes through unchanged (``p_valid`` NaN, accepted; said once per
    class), and a class the guard keeps (its boxes a frame in the reference outside what
    the model was trained on, said once when made) keeps the detector's scores.

    Examples
    --------
    >>> from valid_sklearn import FrameVerifier, load_pretrained
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["ted_s"], data.cameras["yolo"]
    >>> first = data.frames[:300]  # a few hundred frames of the detector's own outputs
    >>> model = load_pretrained().with_reference(lidar[lidar["frame"].isin(first)],
    ...                                          {"front": cam[cam["frame"].isin(first)]})
    >>> verifier = FrameVerifier.from_saved(model, image_sizes=data.image_sizes)
    >>> type(verifier).__name__, verifier.camera_names
    ('LabelFreeFrameVerifier', ['front'])
    >>> frame = data.frames[3000]
    >>> out = verifier.verify(lidar[lidar["frame"] == frame],
    ...                       {"front": cam[cam["frame"] == frame]})
    >>> bool(out["p_valid"].notna().all()), len(out) == int((lidar["frame"] == frame).sum())
    (True, True)
    """

    _reads_quantiles = True

    def __init__(self, model, *, image_sizes=None, guard: bool = True, **params):
        reference = model.features["reference"]
        no_boxes = empty_table()
        cameras = {name: no_boxes for name in model.camera_names}
        super().__init__(model.pipeline(no_boxes, cameras, image_sizes), image_sizes=image_sizes,
                         **params)  # fmt: skip
        self._reference = reference
        self._cameras = [reference["camera_name"]]
        self._known = np.asarray(verified_classes(model), dtype=str)
        self._guarded = np.asarray(
            _guarded(model, no_boxes, reference["camera_name"]) if guard else [], dtype=str
        )
        self._warned: set = set()

    def _rescore(self, columns: dict, types: np.ndarray, cams: list, frame: str, image_size):
        n = len(types)
        known = np.isin(types, self._known)
        if not known.all():
            say_passed_once(types[~known], self._known.tolist(), self._warned, stacklevel=4)
        lidar = {c: v[known] for c, v in columns.items()}
        lidar["score"] = quantiles_against(types[known], columns["score"][known],
                                           self._reference["lidar"])  # fmt: skip
        ranked = []
        for cols, cam_types in cams:
            q = quantiles_against(cam_types, cols["score"], self._reference["camera"])
            use = ~np.isnan(q)  # a class the reference's camera never wrote: not used
            ranked.append(({**{c: v[use] for c, v in cols.items()}, "score": q[use]},
                           cam_types[use]))  # fmt: skip
        mine = super()._rescore(lidar, types[known], ranked, frame, image_size)
        own = columns["score"]
        out = {
            "score_lidar": own,
            "p_valid": np.full(n, np.nan),
            "accepted": np.ones(n, dtype=bool),
            "score": own.copy(),
        }
        for key in ("p_valid", "accepted", "score"):
            out[key][known] = mine[key]
        kept = np.isin(types, self._guarded)
        out["score"][kept], out["accepted"][kept] = own[kept], True
        out["distance"] = np.hypot(columns["x"], columns["z"])
        if "camera" in mine:
            out["camera"] = np.full(n, "none", dtype=object)
            out["camera_iou"], out["camera_score"] = np.zeros(n), np.zeros(n)
            for key in ("camera", "camera_iou", "camera_score"):
                out[key][known] = mine[key]
        return out
