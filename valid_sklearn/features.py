"""LiDAR detections -> fixed-width VaLID feature vectors (Eq. 1 of the paper)."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from numbers import Real

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from ._feature_arrays import best_matches, feature_matrix
from ._pairs import PAIR_BLOCK, codes, same_key_pair_blocks
from ._sklearn_compat import Interval, _fit_context
from .image_sizes import image_size_table
from .tables import (
    BOX_2D,
    KittiFormatError,
    ValidSklearnWarning,
    format_problem,
    known_frames,
    validate_table,
)

__all__ = ["FeatureBuilder", "best_matches", "feature_matrix"]

_BOX_FEATURES = ("cx", "cy", "w", "h")
#: The optional LiDAR-side block (``lidar_3d=True``): range, size, yaw, crowding.
_LIDAR_3D_FEATURES = ("range", "h3d", "w3d", "l3d", "sin_ry", "cos_ry", "max_iou_other")
#: Warn when a camera covers less than this share of the LiDAR frames.
MIN_CAMERA_COVERAGE = 0.5


class FeatureBuilder(TransformerMixin, BaseEstimator):
    """Build VaLID's feature vector for every LiDAR box from the camera detections.

    For each LiDAR box the vector holds its 2D box ``cx, cy, w, h`` (normalised by that
    frame's image width and height) and score, then, per camera, the same-class camera box
    of the same frame with the largest 2D IoU, if that IoU reaches the camera's threshold:
    its ``cx, cy, w, h``, score and the IoU; zeros when no camera box matches.

    Parameters
    ----------
    cameras : dict of str to DataFrame
        Camera name -> 2D detection table (box-table schema). One camera is the paper's LC
        setting, two the LCC setting; ``{}`` leaves the LiDAR block alone (a no-camera
        control). The order of the dict is the order of the blocks.
    image_sizes : DataFrame or dict, default=None
        ``frame, width, height`` rows (as :func:`~valid_sklearn.io.read_image_sizes` returns)
        or ``{frame: (width, height)}``. ``None``: boxes stay in pixels (the verifier's
        standardisation then takes care of the scale).
    iou_threshold : float or dict of str to float, default=0.5
        Minimum IoU (``>=``) for a camera box to count as a match, one for all cameras or one
        per camera name (open-vocabulary detectors may need lower ones).
    matched_flag : bool, default=False
        Add a 0/1 ``<camera>_matched`` column per camera. Zero-fill alone cannot tell "no
        match" from a box at the origin; the flag says it explicitly, as CLOCs' sentinel does.
    class_feature : bool, default=True
        Append a one-hot ``class_<name>`` column per class, so that one verifier can tell a
        pedestrian from a car of the same 2D geometry. A class not among them at
        ``transform`` is an error.
    classes : list of str, default=None
        The classes of the one-hot block; ``None``: those of the table given to ``fit``.
    lidar_3d : bool, default=False
        Append LiDAR-side features the paper does not use: range ``sqrt(x^2 + z^2)``, the
        3D size ``h, w, l``, ``sin`` and ``cos`` of the yaw, and the largest 2D IoU with
        another LiDAR box of the frame. Off here (the paper's feature vector);
        :func:`~valid_sklearn.make_valid_pipeline` turns it on, where it was measured to
        gain.

    Attributes
    ----------
    camera_names_ : list of str
        The cameras, in block order.
    classes_ : ndarray of str
        Classes seen in ``fit`` (the one-hot columns, with ``class_feature``).
    fit_frames_ : ndarray of str
        The frames of the table given to ``fit`` (scorers use them to warn about test
        frames that were also trained on).
    n_features_out_ : int
        Width of the feature vector.

    See Also
    --------
    VaLIDVerifier : The classifier that reads these features.

    Notes
    -----
    Camera tables are matched with a frame-and-class join and one vectorised IoU over all
    candidate pairs; no loop over frames or boxes. ``transform`` works on any frame the camera
    tables and image sizes cover, seen in ``fit`` or not; a frame without a camera box simply
    has no match. Input rows and output rows correspond one to one, in order. A
    :class:`~valid_sklearn.tables.ValidSklearnWarning` says when a camera covers fewer than
    half of the LiDAR frames, or when its class names differ from the LiDAR's only by case
    (they are matched exactly).

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import FeatureBuilder
    >>> data = load_kitti_val()
    >>> fb = FeatureBuilder({"fpointnet": data.cameras["fpointnet"]},
    ...                     image_sizes=data.image_sizes).set_output(transform="pandas")
    >>> X = fb.fit_transform(data.lidar["pointgnn"])
    >>> X.shape
    (16057, 12)
    >>> list(X.columns[4:8])
    ['lidar_score', 'fpointnet_cx', 'fpointnet_cy', 'fpointnet_w']
    >>> X.iloc[0].round(3).tolist()
    [0.326, 0.514, 0.025, 0.052, 4.108, 0.327, 0.511, 0.028, 0.056, 0.998, 0.777, 1.0]
    >>> X.columns[-1]
    'class_Car'
    """

    _parameter_constraints: dict = {
        "cameras": [dict],
        "image_sizes": [pd.DataFrame, dict, None],
        "iou_threshold": [Interval(Real, 0, 1, closed="right"), dict],
        "matched_flag": ["boolean"],
        "class_feature": ["boolean"],
        "lidar_3d": ["boolean"],
        "classes": [list, tuple, None],
    }

    def __init__(
        self,
        cameras,
        image_sizes=None,
        iou_threshold=0.5,
        matched_flag=False,
        class_feature=True,
        lidar_3d=False,
        classes=None,
    ):
        self.cameras = cameras
        self.image_sizes = image_sizes
        self.iou_threshold = iou_threshold
        self.matched_flag = matched_flag
        self.class_feature = class_feature
        self.lidar_3d = lidar_3d
        self.classes = classes

    def _thresholds(self) -> dict[str, float]:
        if not isinstance(self.iou_threshold, Mapping):
            return {name: float(self.iou_threshold) for name in self.cameras}
        missing = [n for n in self.cameras if n not in self.iou_threshold]
        if missing:
            raise ValueError(
                f"The 'iou_threshold' parameter of FeatureBuilder has no entry for "
                f"camera {missing[0]!r}. Got {self.iou_threshold!r} instead."
            )
        out = {n: float(self.iou_threshold[n]) for n in self.cameras}
        bad = [n for n, t in out.items() if not 0 < t <= 1]
        if bad:
            raise ValueError(
                f"The 'iou_threshold' parameter of FeatureBuilder must be in (0, 1] "
                f"for every camera. Got {out[bad[0]]!r} for {bad[0]!r} instead."
            )
        return out

    def _sizes(self) -> pd.DataFrame | None:
        return None if self.image_sizes is None else image_size_table(self.image_sizes)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X: pd.DataFrame, y=None):
        """Check the parameters and index the camera tables.

        Parameters
        ----------
        X : DataFrame
            LiDAR box table (checked, otherwise unused: nothing here is learned from it).
        y : None
            Ignored.

        Returns
        -------
        self : FeatureBuilder
        """
        X = validate_table(X, require_score=True, name="X")
        self._thresholds()
        self._sizes_ = self._sizes()
        self._cameras_ = {
            name: validate_table(table, require_score=True, name=f"cameras[{name!r}]")
            for name, table in self.cameras.items()
        }
        self.camera_names_ = list(self.cameras)
        self.fit_frames_ = np.asarray(sorted(map(str, pd.unique(X["frame"].astype(str)))))
        learned = pd.unique(X["type"]) if self.classes is None else self.classes
        self.classes_ = np.asarray(sorted(map(str, learned)), dtype=object)
        self._check_cameras(X)
        self.n_features_out_ = len(self.get_feature_names_out())
        return self

    def _check_cameras(self, X: pd.DataFrame) -> None:
        """Warn about camera tables that cannot say much about these LiDAR boxes."""
        if not len(X):
            return
        lidar_frames = set(map(str, pd.unique(X["frame"].astype(str))))
        lidar_types = set(map(str, pd.unique(X["type"])))
        for name, cam in self._cameras_.items():
            covered = len(lidar_frames & set(map(str, pd.unique(cam["frame"].astype(str)))))
            if covered < MIN_CAMERA_COVERAGE * len(lidar_frames):
                warnings.warn(
                    f"cameras[{name!r}] has boxes on {covered} of the {len(lidar_frames)} "
                    "LiDAR frames; expected most frames covered (are the frame ids of the "
                    "same dataset?)",
                    ValidSklearnWarning,
                    stacklevel=3,
                )
            cam_types = set(map(str, pd.unique(cam["type"])))
            by_case = {t.lower(): t for t in cam_types}
            clash = sorted(t for t in lidar_types - cam_types if t.lower() in by_case)
            if clash:
                warnings.warn(
                    f"cameras[{name!r}] calls class {by_case[clash[0].lower()]!r} what the "
                    f"LiDAR table calls {clash[0]!r}; class names are matched exactly, so "
                    "these boxes never match (rename one of them)",
                    ValidSklearnWarning,
                    stacklevel=3,
                )
            elif lidar_types and len(cam) and not lidar_types & cam_types:
                warnings.warn(
                    f"cameras[{name!r}] holds no box of the LiDAR classes (LiDAR: "
                    f"{', '.join(sorted(lidar_types))}; camera: "
                    f"{', '.join(sorted(cam_types)[:5])}): it never matches, so the verifier "
                    "runs without it; expected the camera's classes named as the LiDAR's "
                    "(a class map for numbered classes)",
                    ValidSklearnWarning,
                    stacklevel=3,
                )

    def _frame_sizes(self, X: pd.DataFrame) -> np.ndarray:
        if self._sizes_ is None:
            return np.ones((len(X), 2))
        idx = codes(X["frame"], self._sizes_.index)
        if (idx < 0).any():
            pos = int(np.flatnonzero(idx < 0)[0])
            lacking = X["frame"].astype(str).iloc[idx < 0].unique()
            raise KittiFormatError(
                f"X row {pos} (index {X.index[pos]!r}), field 'frame': got "
                f"{X['frame'].iloc[pos]!r}"
                f" ({len(lacking)} frame(s) in all); expected a frame listed in image_sizes"
            )
        return self._sizes_.to_numpy()[idx]

    def _camera_rows(self, X: pd.DataFrame, name: str) -> np.ndarray:
        """Positions of the camera rows in ``X``'s frames: a fleet-size camera table is not
        paired whole."""
        cam = self._cameras_[name]
        return np.flatnonzero(codes(cam["frame"], pd.Index(known_frames(X, with_rows=True))) >= 0)

    def transform(self, X: pd.DataFrame) -> np.ndarray:
        """Feature vectors of the LiDAR boxes.

        Parameters
        ----------
        X : DataFrame
            LiDAR box table.

        Returns
        -------
        features : ndarray of shape (n_boxes, n_features)
            One row per input row, in order; a DataFrame after ``set_output(transform='pandas')``.
        """
        check_is_fitted(self)
        X = validate_table(X, require_score=True, name="X")
        code = None
        if self.class_feature:
            code = codes(X["type"], pd.Index(self.classes_))
            self._refuse_other_classes(code, X["type"], lambda pos: _table_row(X, pos))
        sizes = self._frame_sizes(X)
        lidar = {"box": X[list(BOX_2D)].to_numpy(), "score": X["score"].to_numpy()}
        if self.lidar_3d:
            lidar.update({c: X[c].to_numpy() for c in ("x", "z", "ry", "h", "w", "l")})
        tables = [self._cameras_[n].iloc[self._camera_rows(X, n)] for n in self.camera_names_]
        # one integer per (frame, class): a box pairs with the camera boxes of its key
        frames = pd.Index(known_frames(X, with_rows=True))
        types = pd.Index(sorted(set(X["type"]).union(*(set(t["type"]) for t in tables))))
        frame_key = codes(X["frame"], frames)
        key = frame_key * len(types) + codes(X["type"], types)
        cameras = [
            (
                t[list(BOX_2D)].to_numpy(),
                t["score"].to_numpy(),
                codes(t["frame"], frames) * len(types) + codes(t["type"], types),
            )
            for t in tables
        ]
        return self._array_rows(lidar, sizes, code, frame_key, key, cameras)

    def _array_rows(self, lidar, sizes, code, frame_key, key, cameras) -> np.ndarray:
        """The feature rows of boxes given as plain arrays: what :meth:`transform` and the
        per-frame path (:class:`~valid_sklearn._prepared.PreparedModel`) both run.

        Parameters
        ----------
        lidar : mapping of str to ndarray
            ``box`` (n, 4) pixels and ``score`` (n,); with ``lidar_3d`` also ``x, z, ry, h,
            w, l``.
        sizes : ndarray of shape (n, 2)
            Image width and height of every box's frame (ones: the boxes stay in pixels).
        code : ndarray of int of shape (n,) or None
            Every box's position in ``classes_`` (``_class_codes``), with
            ``class_feature``.
        frame_key, key : ndarray of int of shape (n,)
            Every box's frame, and its (frame, class), as integers.
        cameras : list of (box, score, key)
            Per camera of ``camera_names_``: its boxes (m, 4), scores (m,) and (frame,
            class) integers of the same coding as ``key``.

        Returns
        -------
        features : ndarray of shape (n, n_features_out_)
        """
        thresholds = self._thresholds()
        blocks = [
            (box, score, same_key_pair_blocks(key, camera_key, PAIR_BLOCK), thresholds[name])
            for name, (box, score, camera_key) in zip(self.camera_names_, cameras)
        ]
        self_pairs = (
            same_key_pair_blocks(frame_key, frame_key, PAIR_BLOCK) if self.lidar_3d else None
        )
        return feature_matrix(
            lidar, sizes, blocks, self_pairs, code, len(self.classes_), self.matched_flag
        )

    def _class_codes(self, types: np.ndarray, where) -> np.ndarray:
        """Every box's position in ``classes_``, refusing a box of another class.

        Parameters
        ----------
        types : ndarray of str
            The boxes' classes.
        where : callable
            Row position -> how the error names that row.

        Returns
        -------
        code : ndarray of int
        """
        distinct, row = np.unique(types, return_inverse=True)
        known = {c: i for i, c in enumerate(map(str, self.classes_))}
        code = np.array([known.get(c, -1) for c in distinct], dtype=np.intp)
        code = code[row.reshape(-1)] if len(distinct) else np.zeros(0, dtype=np.intp)
        self._refuse_other_classes(code, types, where)
        return code

    def _refuse_other_classes(self, code: np.ndarray, types, where) -> None:
        if (code < 0).any():
            pos = int(np.flatnonzero(code < 0)[0])
            got = types.iloc[pos] if isinstance(types, pd.Series) else types[pos]
            raise KittiFormatError(format_problem(
                where(pos), "type", str(got),
                f"a class seen in fit ({', '.join(map(str, self.classes_))})"))  # fmt: skip

    def get_feature_names_out(self, input_features=None) -> np.ndarray:
        """Names of the output columns: ``lidar_cx, ..., <camera>_iou[, <camera>_matched]``."""
        check_is_fitted(self, "classes_")
        names = [f"lidar_{f}" for f in _BOX_FEATURES] + ["lidar_score"]
        if self.lidar_3d:
            names += [f"lidar_{f}" for f in _LIDAR_3D_FEATURES]
        for cam in self.cameras:
            names += [f"{cam}_{f}" for f in (*_BOX_FEATURES, "score", "iou")]
            if self.matched_flag:
                names.append(f"{cam}_matched")
        if self.class_feature:
            names += [f"class_{c}" for c in self.classes_]
        return np.asarray(names, dtype=object)

    def evidence_columns(self) -> np.ndarray:
        """Positions of ``<camera>_iou`` and ``<camera>_score`` of every camera in the output
        (cameras in block order): the camera evidence of every box.

        Returns
        -------
        columns : ndarray of int of shape (2 * n_cameras,)
        """
        names = list(self.get_feature_names_out())
        pairs = [[names.index(f"{c}_iou"), names.index(f"{c}_score")] for c in self.camera_names_]
        return np.asarray(pairs, dtype=np.intp).reshape(-1)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # a box table, not a numeric matrix
        tags.input_tags.string = True
        tags.input_tags.categorical = True
        tags.requires_fit = True
        return tags


def _table_row(X: pd.DataFrame, pos: int) -> str:
    return f"X row {pos} (index {X.index[pos]!r})"
