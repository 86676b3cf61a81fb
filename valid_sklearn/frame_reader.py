"""What every per-frame verifier reads alike: of a model file once, of a frame per call.

:class:`FrameReader` holds what :class:`~valid_sklearn.FrameVerifier` (the Python path) and
:class:`~valid_sklearn.deploy.OnnxFrameVerifier` (an exported graph) share per call: the frame
id, the LiDAR and camera columns, the image size and the calibration's projection, each
refused by frame, table, row and field; a subclass rescores the checked columns
(``_rescore``). :func:`saved_pipeline` and :func:`saved_reference` read a model file's
per-frame pieces for both (and for :func:`~valid_sklearn.deploy.to_onnx`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .frame_columns import attach_columns, frame_columns, frame_id
from .image_sizes import bad_sides, image_size_table, side_rule
from .label_free import _guarded, verified_classes
from .tables import KittiFormatError, empty_table

__all__ = ["FrameReader", "MAX_FRAME_BOXES", "NEEDS_REFERENCE", "saved_pipeline",
           "saved_reference"]  # fmt: skip

#: The most LiDAR boxes one frame may hold here: the crowding feature compares every box with
#: every other of its frame, a cost that grows with the square (4096 boxes: about 2 s).
MAX_FRAME_BOXES = 4096

NEEDS_REFERENCE = (
    "a label-free model (pretrained) ranks a detector's scores within its outputs over many "
    "frames, not one frame's; expected it given a reference of the detector's outputs "
    "(model.with_reference(lidar, {camera: table})), a model trained on the detector's own "
    "labels ('valid-sklearn fit'), or SavedModel.rescore on a result set"
)


def saved_pipeline(model, image_sizes=None):
    """A :class:`~valid_sklearn.persistence.SavedModel`'s fitted pipeline without camera
    tables (each frame brings its boxes), and the image sizes to look frames up in (``{}``:
    none known, each call names its frame's size)."""
    no_boxes = empty_table()
    cameras = {name: no_boxes for name in model.camera_names}
    sizes = image_sizes
    if sizes is None and (model.features.get("normalised") or _label_free(model)):
        sizes = {}
    return model.pipeline(no_boxes, cameras, sizes), sizes


def saved_reference(model, guard: bool = True) -> dict | None:
    """A label-free model's stored reference, the classes it verifies and those its guard
    keeps (``guard=False``: none); ``None`` for a model trained on labels.

    Raises
    ------
    ValueError
        For a label-free model without a reference (:data:`NEEDS_REFERENCE`).
    """
    if not _label_free(model):
        return None
    if "reference" not in model.features:
        raise ValueError(NEEDS_REFERENCE)
    reference = model.features["reference"]
    guarded = _guarded(model, empty_table(), reference["camera_name"]) if guard else []
    return {
        "reference": reference,
        "known": np.asarray(verified_classes(model), dtype=str),
        "guarded": np.asarray(guarded, dtype=str),
        "share": model.features.get("quantile_share"),
    }


def _label_free(model) -> bool:
    return model.features.get("scores", "own") != "own"


class FrameReader:
    """Base of the per-frame verifiers: :meth:`verify` reads and checks one frame's inputs,
    ``_rescore`` (a subclass's) rescores them.

    A subclass sets ``drop_rejected``, ``_cameras`` (the camera names in the model's
    order), ``_normalised`` (whether the model needs the frame's image size) and calls
    :meth:`_read_sizes` once.
    """

    drop_rejected: bool
    _cameras: list
    _normalised: bool

    def _read_sizes(self, image_sizes, calibration, known=None) -> None:
        """Keep the frames' image sizes (a table, ``{frame: (width, height)}``, else
        ``known``: a checked table indexed by frame; ``None``: each call gives
        ``image_size=``) and the calibration lookup."""
        table = image_size_table(image_sizes) if image_sizes is not None else known
        self._sizes = None
        if table is not None:
            self._sizes = dict(zip(table.index, table.to_numpy(dtype=np.float64)))
        self._calibration = None
        if calibration is not None:
            from .io._calib import CalibrationLookup

            self._calibration = CalibrationLookup(calibration)

    @property
    def camera_names(self) -> list[str]:
        return list(self._cameras)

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
        raise NotImplementedError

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
        if not self._normalised:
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
