"""A fitted VaLID estimator prepared once for a few boxes at a time.

What does not depend on the boxes (the feature layout, camera order and thresholds, the
classes, the evidence columns, the verifier's predict function) is read from the fitted
estimator once; every call then runs the feature, verifier and fusion rooms' own array
functions on plain numpy arrays, with no pandas machinery. The batch path
(:func:`~valid_sklearn.rescore_detections`) and the per-frame path
(:class:`~valid_sklearn.FrameVerifier`) both end here for small inputs, so their results are
the same bits.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ._pairs import codes
from .tables import BOX_2D

__all__ = ["PreparedModel", "supports"]


def supports(estimator) -> bool:
    """Whether :class:`PreparedModel` can take ``estimator``: a fitted pipeline that starts
    with a :class:`~valid_sklearn.FeatureBuilder`, or a fitted
    :class:`~valid_sklearn.peers.PairFusion`."""
    from .features import FeatureBuilder

    if callable(getattr(estimator, "_array_scores", None)):  # PairFusion's per-frame path
        return hasattr(estimator, "net_")
    steps = getattr(estimator, "steps", None)
    return bool(
        steps
        and len(steps) > 1
        and isinstance(steps[0][1], FeatureBuilder)
        and hasattr(steps[0][1], "classes_")
    )


class PreparedModel:
    """A fitted estimator's frame-independent state, read once (see the module).

    Parameters
    ----------
    estimator : fitted pipeline or PairFusion
        See :func:`supports`.

    Attributes
    ----------
    camera_names : list of str
        The cameras, in feature-block order.
    classes : ndarray of str or None
        The classes a box may have (``None``: any).
    evidence : bool
        Whether :meth:`proba` returns each camera's matched IoU and score.
    normalised : bool
        Whether the features need the frame's image size.
    """

    def __init__(self, estimator):
        if not supports(estimator):
            raise TypeError(
                f"expected a fitted pipeline that starts with FeatureBuilder "
                f"(make_valid_pipeline) or a fitted PairFusion; got {type(estimator).__name__}"
            )
        self.estimator = estimator
        self.pair_fusion = not hasattr(estimator, "steps")
        if self.pair_fusion:
            self.camera_names = list(estimator.camera_names_)
            self.classes = np.asarray(estimator.class_names_, dtype=str)
            self.evidence, self.normalised = False, False
            return
        features = estimator.steps[0][1]
        self.features = features
        self.camera_names = list(features.camera_names_)
        thresholds = features._thresholds()
        self.thresholds = [thresholds[c] for c in self.camera_names]  # the exported graph's
        self.classes = np.asarray(features.classes_, dtype=str) if features.class_feature else None
        self.normalised = features._sizes_ is not None
        self.evidence = True
        self._evidence_cols = features.evidence_columns()
        self._middle = [
            step for _, step in estimator.steps[1:-1] if step is not None and step != "passthrough"
        ]
        self._final = estimator.steps[-1][1]

    # ------------------------------------------------------------------ the work per call
    def proba(
        self,
        lidar: Mapping[str, np.ndarray],
        types: np.ndarray,
        cameras: Sequence[tuple[Mapping[str, np.ndarray], np.ndarray]],
        sizes: np.ndarray,
        where: Callable[[int], str],
        frame_key: np.ndarray | None = None,
        camera_frame_keys: Sequence[np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """``p`` of every LiDAR box and, through a FeatureBuilder, the matched IoU and score
        of every camera (shape (n, cameras, 2)).

        Parameters
        ----------
        lidar : mapping of str to ndarray
            ``box`` (n, 4), ``score``, ``x``, ``z``, ``ry``, ``h``, ``w``, ``l`` (n,).
        types : ndarray of str of shape (n,)
            Every box's class (canonical spelling).
        cameras : sequence of (mapping, ndarray)
            Per camera in :attr:`camera_names` order: ``box`` and ``score`` arrays and the
            boxes' classes.
        sizes : ndarray of shape (n, 2)
            Image width and height of every LiDAR box's frame.
        where : callable
            Row position -> how an error names that LiDAR row.
        frame_key, camera_frame_keys : ndarray of int, default=None
            The frame of every LiDAR / camera row as integers of one coding, when the boxes
            span several frames (``None``: one frame).
        """
        n = len(types)
        frame_key = np.zeros(n, dtype=np.int64) if frame_key is None else frame_key
        if camera_frame_keys is None:
            camera_frame_keys = [np.zeros(len(t), dtype=np.int64) for _, t in cameras]
        # one integer per (frame, class): boxes pair with the camera boxes of the same key
        names, type_code = np.unique(
            np.concatenate([types, *(t for _, t in cameras)]), return_inverse=True
        )
        type_code = type_code.reshape(-1)
        ends = np.cumsum([n, *(len(t) for _, t in cameras)])
        key = frame_key * len(names) + type_code[:n]
        camera_keys = [
            k * len(names) + type_code[a:b]
            for k, a, b in zip(camera_frame_keys, ends[:-1], ends[1:])
        ]
        cams = [
            (cols["box"], cols["score"], ckey) for (cols, _), ckey in zip(cameras, camera_keys)
        ]
        if self.pair_fusion:
            return self.estimator._array_scores(lidar, types, cams, key, where), None
        features = self.features
        code = features._class_codes(types, where) if features.class_feature else None
        X = features._array_rows(lidar, sizes, code, frame_key, key, cams)
        evidence = X[:, self._evidence_cols].reshape(n, len(self.camera_names), 2)
        return self._predict(X), evidence

    def _predict(self, X: np.ndarray) -> np.ndarray:
        """The verifier's ``p``: its own predict function on the array, or, for other
        steps, ``predict_proba`` after the steps between."""
        final = self._final
        if not self._middle and hasattr(final, "_predict_p") and len(X):  # VaLID's verifiers
            return final._predict_p(X)
        for step in self._middle:
            X = step.transform(self._named(X, step))
        if not len(X):
            return np.zeros(0)
        return np.asarray(final.predict_proba(self._named(X, final)))[:, 1].astype(np.float64)

    def _named(self, X, step):
        """``X`` with the feature names a step fitted on a DataFrame expects."""
        names = getattr(step, "feature_names_in_", None)
        if names is None or isinstance(X, pd.DataFrame) or len(names) != X.shape[1]:
            return X
        return pd.DataFrame(X, columns=names)

    # ------------------------------------------------------------------ detection tables
    def table_proba(self, table: pd.DataFrame) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`proba` of a validated detection table of a few frames, with the camera
        boxes of those frames (the FeatureBuilder's or PairFusion's own tables)."""
        present = table["frame"].cat.remove_unused_categories()  # not every frame read
        frames = pd.Index(present.cat.categories)
        frame_key = present.cat.codes.to_numpy().astype(np.int64)
        lidar = self._arrays(table)
        cameras, camera_frame_keys = [], []
        for name in self.camera_names:
            cam = self._camera_table(name)
            cam_key = codes(cam["frame"], frames)
            rows = np.flatnonzero(cam_key >= 0)
            cam = cam.iloc[rows]
            cameras.append((self._arrays(cam), cam["type"].to_numpy(dtype=str)))
            camera_frame_keys.append(cam_key[rows].astype(np.int64))
        sizes = self.features._frame_sizes(table) if self.normalised else np.ones((len(table), 2))
        return self.proba(
            lidar,
            table["type"].to_numpy(dtype=str),
            cameras,
            sizes,
            lambda pos: f"X row {pos} (index {table.index[pos]!r})",
            frame_key,
            camera_frame_keys,
        )

    def _camera_table(self, name: str) -> pd.DataFrame:
        from .tables import validate_table

        if self.pair_fusion:
            return validate_table(
                self.estimator.cameras[name], require_score=True, name=f"cameras[{name!r}]"
            )
        return self.features._cameras_[name]

    @staticmethod
    def _arrays(table: pd.DataFrame) -> dict[str, np.ndarray]:
        out = {c: table[c].to_numpy() for c in ("score", "x", "z", "ry", "h", "w", "l")}
        out["box"] = table[list(BOX_2D)].to_numpy()
        return out
