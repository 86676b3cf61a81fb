"""One frame at a time, at sensor rate: a fitted VaLID model behind a running perception
stack.

:class:`FrameVerifier` reads everything that does not depend on the frame from a fitted
pipeline or a model file once (:class:`~valid_sklearn._prepared.PreparedModel`), then
rescores one frame's LiDAR boxes against that frame's camera boxes per call, on plain numpy
arrays. Its results are :func:`~valid_sklearn.rescore_detections`'s, bit for bit.

:class:`LabelFreeFrameVerifier` is the label-free model's: a frame's scores ranked among a
stored reference of the detector's outputs (:meth:`SavedModel.with_reference
<valid_sklearn.persistence.SavedModel.with_reference>`), then verified as any frame.
"""

from __future__ import annotations

import numpy as np

from ._prepared import PreparedModel
from .frame_columns import box_arrays
from .frame_reader import (
    MAX_FRAME_BOXES,
    NEEDS_REFERENCE,
    FrameReader,
    saved_pipeline,
    saved_reference,
)
from .label_free import confirmed_scores, quantiles_against, say_passed_once
from .rescoring import check_threshold, match_columns, rejected_rule, rescored_columns

__all__ = ["FrameVerifier", "LabelFreeFrameVerifier", "MAX_FRAME_BOXES"]


class FrameVerifier(FrameReader):
    """Verify one frame's LiDAR boxes with that frame's camera boxes, in about a millisecond.

    Made once from a fitted pipeline (:func:`~valid_sklearn.make_valid_pipeline`, any
    pipeline that starts with :class:`~valid_sklearn.FeatureBuilder`, or a fitted
    :class:`~valid_sklearn.peers.PairFusion`) or from a model file (:meth:`load`); then
    :meth:`verify` takes the boxes of one frame as they come out of the detectors. The
    feature layout, camera order and IoU thresholds, the classes, the class thresholds and
    final score of the verifier, its trees (flattened once) or its network's weights are read
    once; a call runs the feature, verifier and fusion rooms' array functions on the frame's
    few boxes, with no pandas machinery and no Python loop over boxes.

    Parameters
    ----------
    estimator : fitted pipeline or PairFusion
        What :func:`~valid_sklearn.rescore_detections` takes (its camera tables are not
        used: each frame brings its own).
    image_sizes : DataFrame or dict, default=None
        ``frame, width, height`` rows or ``{frame: (width, height)}``, looked up by the
        frame id of each call; ``None``: the pipeline's own (its FeatureBuilder's
        ``image_sizes``). A call's ``image_size=`` wins over both.
    threshold : float, default=None
        As :func:`~valid_sklearn.rescore_detections`'s (``None``: the verifier's own).
    drop_rejected : bool, default=None
        As :func:`~valid_sklearn.rescore_detections`'s (``None``: the verifier's rule;
        the default pipeline demotes, so every box comes back).
    calibration : DataFrame, default=None
        :func:`~valid_sklearn.io.read_kitti_calibration`'s table, for LiDAR boxes without a
        2D box (``x1`` to ``y2`` absent or NaN): each call projects the frame's 3D boxes through
        its ``P2`` (:func:`~valid_sklearn.projection.image_boxes`); given 2D boxes are used
        as given.

    Attributes
    ----------
    camera_names : list of str
        The cameras :meth:`verify` expects, in the model's order.
    classes : list of str or None
        The LiDAR classes the model knows (``None``: any).

    See Also
    --------
    rescore_detections : The same rescoring over a whole table.

    Notes
    -----
    The results equal :func:`~valid_sklearn.rescore_detections` on the same frames to the
    last bit (tested over every val frame of every shipped LiDAR): the features come from
    the same function, the trees are walked as scikit-learn's predictor walks them and
    summed in its order, and a network sees every row in blocks of one fixed shape in both
    paths (a matrix product's last bits depend on how many rows it is computed with).
    Every input row comes back, in order, unless ``drop_rejected``.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["pointgnn"], data.cameras["fpointnet"]
    >>> train = lidar[lidar["frame"].isin(data.frames[:400])]
    >>> pipe = make_valid_pipeline({"rgb": cam}, data.image_sizes, max_iter=20,
    ...                            ground_truth=data.ground_truth, random_state=0)
    >>> verifier = FrameVerifier(pipe.fit(train, label_detections(train, data.ground_truth)))
    >>> frame = data.frames[3000]
    >>> boxes = lidar[lidar["frame"] == frame]
    >>> out = verifier.verify(boxes, {"rgb": cam[cam["frame"] == frame]})
    >>> out[["score_lidar", "p_valid", "accepted"]].round(3).head(3)
           score_lidar  p_valid  accepted
    12808      101.246    0.992      True
    12809       59.277    0.981      True
    12810        2.053    0.601      True
    >>> from valid_sklearn import rescore_detections
    >>> bool((out["score"] == rescore_detections(pipe, boxes)["score"]).all())
    True

    A perception stack hands over plain arrays and gets arrays back:

    >>> cols = {c: boxes[c].to_numpy() for c in ("type", "x1", "y1", "x2", "y2", "score",
    ...                                            "h", "w", "l", "x", "y", "z", "ry")}
    >>> rgb = {c: cam.loc[cam["frame"] == frame, c].to_numpy()
    ...        for c in ("type", "x1", "y1", "x2", "y2", "score")}
    >>> res = verifier.verify(cols, {"rgb": rgb}, frame=frame)
    >>> res["accepted"].tolist() == out["accepted"].tolist()
    True
    """

    _reads_quantiles = False  # a label-free model's subclass ranks scores first

    def __init__(
        self, estimator, *, image_sizes=None, threshold=None, drop_rejected=None, calibration=None
    ):
        if getattr(estimator, "_label_free", False) and not self._reads_quantiles:
            raise ValueError(NEEDS_REFERENCE)
        if drop_rejected is not None and not isinstance(drop_rejected, bool | np.bool_):
            raise TypeError(
                f"FrameVerifier: drop_rejected={drop_rejected!r}; expected True, False or None "
                "(the model's own rule)"
            )
        self.estimator = estimator
        self._model = PreparedModel(estimator)
        self.threshold = None if threshold is None else check_threshold(threshold)
        self.drop_rejected = (
            rejected_rule(estimator) == "drop" if drop_rejected is None else bool(drop_rejected)
        )
        self._normalised = self._model.normalised
        # the pipeline's own sizes where it normalises by them (projections clip to them too)
        known = self._model.features._sizes_ if self._normalised else None
        self._read_sizes(image_sizes, calibration, known)
        self._cameras = list(self._model.camera_names)

    @property
    def classes(self) -> list[str] | None:
        classes = self._model.classes
        return None if classes is None else [str(c) for c in classes]

    @classmethod
    def load(cls, path, *, image_sizes=None, **params) -> FrameVerifier:
        """A FrameVerifier of a model file written by ``valid-sklearn fit``, or of its graph
        written by :meth:`to_onnx` (``.onnx``: an
        :class:`~valid_sklearn.deploy.OnnxFrameVerifier`, computed by onnxruntime).

        Parameters
        ----------
        path : str or Path
            The model file (nothing in it is executed, see
            :meth:`~valid_sklearn.persistence.SavedModel.load`).
        image_sizes : DataFrame or dict, default=None
            The frames' image sizes, for a model whose features are normalised by them
            (``None``: each call gives ``image_size=``).
        **params
            ``threshold``, ``drop_rejected``.

        Returns
        -------
        verifier : FrameVerifier
        """
        from .persistence import SavedModel

        if str(path).endswith(".onnx"):
            from .deploy import OnnxFrameVerifier

            return OnnxFrameVerifier(path, image_sizes=image_sizes, **params)
        return cls.from_saved(SavedModel.load(path), image_sizes=image_sizes, **params)

    def to_onnx(self, path=None):
        """This verifier's model as one ONNX graph (:func:`~valid_sklearn.deploy.to_onnx`).

        Parameters
        ----------
        path : str or Path, default=None
            Where to write it (atomically); ``None`` only returns it.

        Returns
        -------
        graph : onnx.ModelProto
        """
        from .deploy import to_onnx

        return to_onnx(self, path)

    @classmethod
    def from_saved(cls, model, *, image_sizes=None, **params) -> FrameVerifier:
        """A FrameVerifier of a loaded :class:`~valid_sklearn.persistence.SavedModel`."""
        if model.label_free:
            return LabelFreeFrameVerifier(model, image_sizes=image_sizes, **params)
        pipeline, sizes = saved_pipeline(model, image_sizes)
        return cls(pipeline, image_sizes=sizes, **params)

    verify = FrameReader.verify  # the API pages list a class's own members

    def _export_parts(self):
        """The prepared model, threshold and (label-free) reference of its graph."""
        return self._model, self.threshold, None

    def _rescore(self, columns: dict, types: np.ndarray, cams: list, frame: str, image_size):
        """The rescored columns of one frame's checked columns (see :meth:`verify`)."""
        n = len(types)
        model = self._model
        p, evidence = model.proba(
            box_arrays(columns),
            types,
            [(box_arrays(c), t) for c, t in cams],
            self._frame_size(frame, image_size, n),
            lambda pos: f"frame {frame}, lidar row {pos}",
        )
        out = rescored_columns(self.estimator, columns["score"], types, p, self.threshold)
        out["distance"] = np.hypot(columns["x"], columns["z"])
        if model.evidence:
            out.update(match_columns(self._cameras, evidence, n))
        return out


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
        parts = saved_reference(model, guard)
        pipeline, sizes = saved_pipeline(model, image_sizes)
        super().__init__(pipeline, image_sizes=sizes, **params)
        self._parts = parts
        self._reference, self._known, self._guarded = (
            parts["reference"],
            parts["known"],
            parts["guarded"],
        )
        self._cameras = [self._reference["camera_name"]]
        self._share = model.features.get("quantile_share")
        self._warned: set = set()

    def _export_parts(self):
        return self._model, self.threshold, self._parts

    def _rescore(self, columns: dict, types: np.ndarray, cams: list, frame: str, image_size):
        n = len(types)
        known = np.isin(types, self._known)
        if not known.all():
            say_passed_once(types[~known], self._known.tolist(), self._warned, stacklevel=4)
        lidar = {c: v[known] for c, v in columns.items()}
        lidar["score"] = quantiles_against(types[known], columns["score"][known],
                                           self._reference["lidar"])  # fmt: skip
        if self._share is not None:  # a model of confirmed scores: through the curves
            curves = self._reference["confirmation"]
            lidar["score"] = confirmed_scores(lidar["score"], types[known], curves, self._share)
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
