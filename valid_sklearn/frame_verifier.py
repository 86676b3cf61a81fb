"""One frame at a time, at sensor rate: a fitted VaLID model behind a running perception
stack.

:class:`FrameVerifier` reads everything that does not depend on the frame from a fitted
pipeline or a model file once (:class:`~valid_sklearn._prepared.PreparedModel`), then
rescores one frame's LiDAR boxes against that frame's camera boxes per call, on plain numpy
arrays. Its results are :func:`~valid_sklearn.rescore_detections`'s, bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ._prepared import PreparedModel
from .frame_columns import attach_columns, box_arrays, frame_columns, frame_id
from .image_sizes import bad_sides, image_size_table, side_rule
from .rescoring import check_threshold, match_columns, rejected_rule, rescored_columns
from .tables import KittiFormatError

__all__ = ["FrameVerifier"]


#: The most LiDAR boxes one frame may hold here: the crowding feature compares every box with
#: every other of its frame, a cost that grows with the square (4096 boxes: about 2 s).
MAX_FRAME_BOXES = 4096

_LABEL_FREE = (
    "a label-free model (pretrained) ranks a detector's scores within its outputs over many "
    "frames, not one frame's; expected it given a reference of the detector's outputs "
    "(model.with_reference(lidar, {camera: table})), a model trained on the detector's own "
    "labels ('valid-sklearn fit'), or SavedModel.rescore on a result set"
)


class FrameVerifier:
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
            raise ValueError(_LABEL_FREE)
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
        self._sizes = None
        if self._model.normalised or image_sizes is not None:  # projections clip to them too
            table = (
                image_size_table(image_sizes)
                if image_sizes is not None
                else self._model.features._sizes_
            )
            self._sizes = dict(zip(table.index, table.to_numpy(dtype=np.float64)))
        self._cameras = list(self._model.camera_names)
        self._calibration = None
        if calibration is not None:
            from .io._calib import CalibrationLookup

            self._calibration = CalibrationLookup(calibration)

    @property
    def camera_names(self) -> list[str]:
        return list(self._cameras)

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
        from .tables import empty_table

        if model.features.get("scores") == "quantile":
            if "reference" not in model.features:
                raise ValueError(_LABEL_FREE)
            from .frame_label_free import LabelFreeFrameVerifier

            sizes = image_sizes if image_sizes is not None else {}
            return LabelFreeFrameVerifier(model, image_sizes=sizes, **params)
        no_boxes = empty_table()
        cameras = {name: no_boxes for name in model.camera_names}
        sizes = image_sizes
        if sizes is None and model.features.get("normalised"):
            sizes = {}  # no table: every call names its frame's size
        return cls(model.pipeline(no_boxes, cameras, sizes), image_sizes=sizes, **params)

    # ------------------------------------------------------------------ per frame
    def verify(self, lidar, cameras=None, *, frame=None, image_size=None):
        """Rescore one frame's LiDAR boxes.

        Parameters
        ----------
        lidar : DataFrame or mapping of str to array-like
            The frame's LiDAR boxes: the detection table's columns ``type, x1, y1, x2, y2,
            score`` and, for a model with LiDAR-side features, ``h, w, l, x, y, z, ry``
            (missing numeric columns count as unknown, as in a detection table); other
            columns pass through.
        cameras : mapping of str to DataFrame or mapping, default=None
            Every camera of :attr:`camera_names` -> its boxes in the frame (``type, x1, y1,
            x2, y2, score``); a camera with no box gives empty columns. ``None`` only for a
            model without cameras.
        frame : str or int, default=None
            The frame id (for its image size and for errors); ``None``: the ``frame``
            column of ``lidar`` if it has one.
        image_size : (width, height), default=None
            The frame's image size in pixels; ``None``: looked up by frame id.

        Returns
        -------
        rescored : DataFrame or dict of ndarray
            The same kind as ``lidar``: its rows (all of them, unless ``drop_rejected``)
            with ``score_lidar``, ``p_valid``, ``accepted``, ``score`` (the final score),
            ``distance`` and, for a FeatureBuilder pipeline, ``camera``, ``camera_iou`` and
            ``camera_score``, as :func:`~valid_sklearn.rescore_detections` gives them.

        Raises
        ------
        KittiFormatError
            One line naming the frame, the table (``lidar`` or the camera), the row and the
            field, and what was expected.
        """
        frame = self._frame(lidar, frame)
        if self._calibration is not None:
            lidar = self._placed(lidar, frame, image_size)
        columns, types = frame_columns(lidar, frame, "lidar")
        n = len(types)
        if n > MAX_FRAME_BOXES:
            raise KittiFormatError(
                f"frame {frame}, lidar: {n} boxes; expected at most {MAX_FRAME_BOXES} a frame "
                "(every box is compared with every other of its frame; rescore_detections "
                "takes larger tables)"
            )
        cams = self._camera_columns(cameras, frame)
        out = self._rescore(columns, types, cams, frame, image_size)
        return attach_columns(lidar, out, self.drop_rejected)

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

    def _placed(self, lidar, frame: str, image_size):
        """``lidar`` with the 2D boxes it lacks (columns absent or NaN) projected from its 3D
        boxes through the frame's ``P2`` (:func:`~valid_sklearn.io._projection.fill_image_boxes`);
        the boxes it has are used as given."""
        from .io._calib import calibration_matrices
        from .io._projection import _BOX_3D, fill_image_boxes
        from .tables import BOX_2D

        get = lidar.__getitem__
        has = lidar.columns.__contains__ if isinstance(lidar, pd.DataFrame) else lidar.__contains__
        n = len(get("type")) if has("type") else 0
        given = np.column_stack(
            [np.asarray(get(c), dtype=np.float64) if has(c) else np.full(n, np.nan)
             for c in BOX_2D]
        ) if n else np.zeros((0, 4))  # fmt: skip
        if all(has(c) for c in BOX_2D) and not np.isnan(given).any():
            return lidar  # given: used as given
        absent = [c for c in _BOX_3D if not has(c)]
        if absent:
            raise KittiFormatError(
                f"frame {frame}, lidar: no 2D box and no column {absent[0]!r}; expected the 3D "
                "box (h, w, l, x, y, z, ry) to project through the calibration"
            )
        width, height = self._image_size(frame, image_size)
        P2 = calibration_matrices(self._calibration, [frame])["P2"][0]
        boxes = fill_image_boxes(given, {c: get(c) for c in _BOX_3D}, P2, width, height,
                                 where=lambda pos: f"frame {frame}, lidar row {pos}")  # fmt: skip
        placed = {c: boxes[:, i] for i, c in enumerate(BOX_2D)}
        if isinstance(lidar, pd.DataFrame):
            return lidar.assign(**placed)
        return {**lidar, **placed}

    def _frame(self, lidar, frame) -> str:
        if frame is not None:
            return frame_id(frame)
        column = lidar.get("frame") if isinstance(lidar, Mapping) else None
        if isinstance(lidar, pd.DataFrame):
            column = lidar["frame"] if "frame" in lidar.columns else None
        if column is None or not len(column):
            return "?"
        values = np.asarray(column)
        first = values[0]
        if not (values == first).all():
            pos = int(np.flatnonzero(values != first)[0])
            raise KittiFormatError(
                f"lidar row {pos}, field 'frame': got {str(values[pos])!r}; expected one "
                f"frame per call ({str(first)!r})"
            )
        return frame_id(first)

    def _camera_columns(self, cameras, frame: str) -> list:
        cameras = {} if cameras is None else cameras
        if not isinstance(cameras, Mapping):
            raise KittiFormatError(
                f"frame {frame}: cameras is a {type(cameras).__name__}; expected a dict of "
                f"camera name -> boxes ({', '.join(self._cameras) or 'no cameras'})"
            )
        missing = [c for c in self._cameras if c not in cameras]
        extra = [c for c in cameras if c not in self._cameras]
        if missing or extra:
            raise KittiFormatError(
                f"frame {frame}: cameras {sorted(map(str, cameras))}; expected exactly "
                f"{self._cameras} (a camera without boxes gives empty columns)"
            )
        return [frame_columns(cameras[c], frame, f"camera {c!r}") for c in self._cameras]

    def _frame_size(self, frame: str, image_size, n: int) -> np.ndarray:
        if not self._model.normalised:
            return np.ones((n, 2))
        return np.broadcast_to(self._image_size(frame, image_size), (n, 2))

    def _image_size(self, frame: str, image_size) -> np.ndarray:
        """The frame's ``(width, height)``: the call's, else looked up by frame id."""
        if image_size is not None:
            try:
                size = np.asarray(image_size, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError, OverflowError):
                size = np.zeros(0)
            if size.shape != (2,) or bad_sides(size).any():
                raise KittiFormatError(
                    f"frame {frame}: image_size {image_size!r}; expected (width, height), "
                    f"each side {side_rule()}"
                )
            return size
        size = None if self._sizes is None else self._sizes.get(frame)
        if size is None:
            raise KittiFormatError(
                f"frame {frame}: no image size known for it; expected image_size=(width, "
                "height) or the frame in image_sizes"
            )
        return size
