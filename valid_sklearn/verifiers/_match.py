"""A non-learned verifier with VaLIDVerifier's interface, to see what learning adds."""

from __future__ import annotations

from numbers import Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from .._sklearn_compat import Interval, _fit_context

__all__ = ["MatchVerifier"]


class MatchVerifier(ClassifierMixin, BaseEstimator):
    """Accept a LiDAR box when some camera box matches it well enough; no training.

    Reads the ``<camera>_iou`` and ``<camera>_score`` columns of
    :class:`~valid_sklearn.FeatureBuilder`'s output: a box is real (``p = 1``) when, for at
    least one camera, the matched box has IoU ``>= min_iou`` and score ``>= min_score``.

    Parameters
    ----------
    min_iou : float, default=0.5
        Must be at least the FeatureBuilder's ``iou_threshold`` to have an effect.
    min_score : float, default=0.5
        Minimum camera score.
    threshold : float, default=0.5
        Kept for the verifier interface: ``p`` is 0 or 1, so any value in (0, 1] acts the same.

    Attributes
    ----------
    classes_ : ndarray of shape (2,)
    camera_columns_ : list of tuple of int
        ``(iou column, score column)`` per camera.
    n_features_in_ : int
    feature_names_in_ : ndarray of str

    Examples
    --------
    >>> from sklearn.pipeline import make_pipeline
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import FeatureBuilder, label_detections
    >>> from valid_sklearn.verifiers import MatchVerifier
    >>> data = load_kitti_val()
    >>> lidar = data.lidar["pointgnn"]
    >>> y = label_detections(lidar, data.ground_truth)
    >>> rule = make_pipeline(FeatureBuilder(data.cameras, data.image_sizes),
    ...                      MatchVerifier(min_score=0.3)).set_output(transform="pandas")
    >>> kept = rule.fit(lidar, y).predict(lidar) == 1
    >>> tp_kept, fp_kept = y[kept].sum() / y.sum(), (y[kept] == 0).sum() / (y == 0).sum()
    >>> f"kept {tp_kept:.1%} of TPs, {fp_kept:.1%} of FPs"
    'kept 100.0% of TPs, 61.7% of FPs'
    """

    _parameter_constraints: dict = {
        "min_iou": [Interval(Real, 0, 1, closed="both")],
        "min_score": [Real],
        "threshold": [Interval(Real, 0, 1, closed="right")],
    }

    def __init__(self, min_iou=0.5, min_score=0.5, threshold=0.5):
        self.min_iou = min_iou
        self.min_score = min_score
        self.threshold = threshold

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y):
        """Find the camera columns; nothing is learned.

        Parameters
        ----------
        X : DataFrame of shape (n_samples, n_features)
            FeatureBuilder output with its column names (``set_output(transform='pandas')``).
        y : array-like of shape (n_samples,)

        Returns
        -------
        self : MatchVerifier
        """
        names = list(getattr(X, "columns", []))
        X, y = validate_data(self, X, y)
        check_classification_targets(y)
        self.classes_ = np.unique(y)
        if len(self.classes_) != 2:
            raise ValueError(
                f"MatchVerifier needs both classes in y; got only one class: "
                f"{self.classes_.tolist()}"
            )
        cams = [n[: -len("_iou")] for n in names if n.endswith("_iou")]
        if not cams:
            raise ValueError(
                "MatchVerifier reads FeatureBuilder's '<camera>_iou' and '<camera>_score' "
                "columns; got none. Expected a DataFrame, e.g. from "
                "make_pipeline(FeatureBuilder(...), MatchVerifier())"
                ".set_output(transform='pandas')"
            )
        self.camera_columns_ = [(names.index(f"{c}_iou"), names.index(f"{c}_score")) for c in cams]
        return self

    def predict_proba(self, X) -> np.ndarray:
        """1 for boxes some camera confirms, else 0 (columns: ``classes_``).

        Parameters
        ----------
        X : DataFrame of shape (n_samples, n_features)

        Returns
        -------
        proba : ndarray of shape (n_samples, 2)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        ok = np.zeros(len(X), dtype=bool)
        for iou, score in self.camera_columns_:
            ok |= (X[:, iou] >= self.min_iou) & (X[:, iou] > 0) & (X[:, score] >= self.min_score)
        p = ok.astype(np.float64)
        return np.column_stack([1 - p, p])

    def predict(self, X) -> np.ndarray:
        """``classes_[1]`` for confirmed boxes."""
        return self.classes_[(self.predict_proba(X)[:, 1] >= self.threshold).astype(int)]
