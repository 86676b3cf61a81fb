"""A tree-ensemble verifier: scikit-learn's histogram gradient boosting with VaLID's class
weight and operating point."""

from __future__ import annotations

import weakref
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import HistGradientBoostingClassifier

from .. import _schema
from .._defaults import (
    DEFAULT_ADMISSION,
    DEFAULT_B,
    DEFAULT_FUSION,
    DEFAULT_GAMMA,
    DEFAULT_METRICS,
    DEFAULT_REJECTED,
)
from .._sklearn_compat import _fit_context
from .._threads import native_threads
from ._binning import fit_one_call
from ._constraints import Number
from ._operating_point import OperatingPointMixin, mix_2d
from ._trees import FlatTrees, check_tree_model

__all__ = ["FLAT_ROWS", "HGBVerifier"]

#: Up to this many rows, predictions walk the flattened trees in numpy (the same bits as
#: scikit-learn's predictor, without its per-call set-up); above it, scikit-learn's
#: compiled predictor.
FLAT_ROWS = 4096
_FLAT: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class HGBVerifier(OperatingPointMixin, ClassifierMixin, BaseEstimator):
    """Says whether a LiDAR box is real with a gradient-boosted tree ensemble.

    The same contract as :class:`~valid_sklearn.VaLIDVerifier` (class weight ``pos_weight``
    for real boxes, an operating point by true-positive loss chosen out of fold over frames,
    the fusion rule of the final score) with scikit-learn's
    :class:`~sklearn.ensemble.HistGradientBoostingClassifier` in place of the MLP. The trees
    bin every feature by its quantiles, so they see an IoU of 0 ("no camera box") and a
    LiDAR score at the top of its range the same way whatever the scales; no
    standardisation is needed. A fixed number of boosting iterations is trained: the
    estimator's own early stopping would hold out rows, not frames.

    Parameters
    ----------
    max_iter : int, default=100
        Boosting iterations.
    learning_rate : float, default=0.1
    max_leaf_nodes : int, default=31
    min_samples_leaf : int, default=20
    l2_regularization : float, default=0.0
    pos_weight : float, default=10.0
        Weight of real boxes relative to false ones (the paper's 1:10).
    threshold, max_tp_loss, cv, fusion, b, rejected, ground_truth, metric, metrics, admission
        As :class:`~valid_sklearn.VaLIDVerifier`'s. Where ``metrics`` holds ``'2d'`` or
        ``'aos'``, the race also trains an image model on the 2D label (the box's 2D IoU
        with a ground-truth box of its class >= 0.7 for Car, 0.5 otherwise) and tries
        ``p = p_3d**0.5 * p_2d**0.5`` and ``p = max(p_3d, k * p_2d)`` (``k`` 0.5, 0.85)
        beside ``p_3d``: a box right in the image but wrong in depth is then not pushed
        below the boxes wrong in the image.
    gamma : float or 'auto', default=0.25
        The exponent of ``fusion='power'`` and of the final score without ground truth: the
        largest that lowered no difficulty of any shared pair, class and frame split with
        this ensemble (``benchmarks/README.md``).
    random_state : int, RandomState instance or None, default=None
    n_threads : int or None, default=1
        OpenMP and BLAS threads during ``fit`` and prediction (the caller's limits are
        restored afterwards): scikit-learn's gradient boosting otherwise starts one thread
        per core whatever the machine's load. ``None`` leaves the pools alone. Run fits in
        parallel with joblib (``n_jobs``) instead.

    Attributes
    ----------
    classes_ : ndarray of shape (2,)
    model_ : HistGradientBoostingClassifier
    model_2d_ : HistGradientBoostingClassifier or None
        The image model, where the race chose to weigh it in (``weight_2d_ > 0`` or
        ``floor_2d_ > 0``).
    weight_2d_ : float
        ``a`` of ``p = p_3d**(1 - a) * p_2d**a`` (0: the 3D model alone);
        :func:`~valid_sklearn.verifiers.mix_2d`.
    floor_2d_ : float
        ``k`` of ``p = max(p_3d, k * p_2d)`` (0: no floor): a box the image model finds right
        keeps at least ``k`` of its probability.
    threshold_ : float
    class_thresholds_ : dict of str to float
    fusion_, fusion_b_, fusion_gamma_, fusion_race_
        As :class:`~valid_sklearn.VaLIDVerifier`'s.
    oof_proba_ : ndarray of shape (n_samples,)
        Only when out-of-fold predictions were made.
    n_features_in_ : int
    feature_names_in_ : ndarray of str

    See Also
    --------
    VaLIDVerifier : The paper's MLP.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn import HGBVerifier
    >>> rng = np.random.RandomState(0)
    >>> X = rng.normal(size=(400, 3))
    >>> y = (X[:, 0] + 0.3 * rng.normal(size=400) > 0).astype(int)
    >>> clf = HGBVerifier(pos_weight=1.0, random_state=0).fit(X, y)
    >>> bool(clf.score(X, y) > 0.9)
    True
    >>> tuned = HGBVerifier(max_tp_loss=0.02, random_state=0).fit(X, y)
    >>> bool(tuned.threshold_ < 0.5)
    True
    """

    _parameter_constraints: dict = {
        "max_iter": [Number(Integral, 1, None, closed="left")],
        "learning_rate": [Number(Real, 0, None, closed="neither")],
        "max_leaf_nodes": [Number(Integral, 2, None, closed="left")],
        "min_samples_leaf": [Number(Integral, 1, None, closed="left")],
        "l2_regularization": [Number(Real, 0, None, closed="left")],
        "pos_weight": [Number(Real, 0, None, closed="neither")],
        **OperatingPointMixin._operating_point_constraints,
        "random_state": ["random_state"],
        "n_threads": [Number(Integral, 1, None, closed="left"), None],
    }

    def __init__(
        self,
        max_iter=100,
        learning_rate=0.1,
        max_leaf_nodes=31,
        min_samples_leaf=20,
        l2_regularization=0.0,
        pos_weight=10.0,
        threshold=0.5,
        max_tp_loss=None,
        cv=3,
        fusion=DEFAULT_FUSION,
        gamma=DEFAULT_GAMMA["hgb"],
        b=DEFAULT_B,
        rejected=DEFAULT_REJECTED,
        ground_truth=None,
        metric="3d",
        metrics=DEFAULT_METRICS,
        admission=DEFAULT_ADMISSION,
        random_state=None,
        n_threads=1,
    ):
        self.max_iter = max_iter
        self.learning_rate = learning_rate
        self.max_leaf_nodes = max_leaf_nodes
        self.min_samples_leaf = min_samples_leaf
        self.l2_regularization = l2_regularization
        self.pos_weight = pos_weight
        self.threshold = threshold
        self.max_tp_loss = max_tp_loss
        self.cv = cv
        self.fusion = fusion
        self.gamma = gamma
        self.b = b
        self.rejected = rejected
        self.ground_truth = ground_truth
        self.metric = metric
        self.metrics = metrics
        self.admission = admission
        self.random_state = random_state
        self.n_threads = n_threads

    def _fit_one(self, rows, seed: int) -> HistGradientBoostingClassifier:
        y = rows.y
        model = HistGradientBoostingClassifier(
            max_iter=self.max_iter,
            learning_rate=self.learning_rate,
            max_leaf_nodes=self.max_leaf_nodes,
            min_samples_leaf=self.min_samples_leaf,
            l2_regularization=self.l2_regularization,
            early_stopping=False,
            random_state=seed,
        )
        weights = rows.sw * np.where(y == 1, self.pos_weight, 1.0)
        return fit_one_call(model, rows.X, y, weights)  # the same bins, in one call a feature

    @staticmethod
    def _proba_one(model, X) -> np.ndarray:
        return model.predict_proba(X)[:, 1]

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(
        self,
        X,
        y,
        sample_weight=None,
        groups=None,
        classes=None,
        scores=None,
        heights=None,
        detections=None,
    ):
        """Train the ensemble (and pick the operating point and fusion exponent).

        Parameters
        ----------
        X, y, sample_weight, groups, classes, scores, heights, detections
            As :meth:`VaLIDVerifier.fit <valid_sklearn.VaLIDVerifier.fit>`.

        Returns
        -------
        self : HGBVerifier
        """
        rows, seed = self._fit_inputs(X, y, sample_weight, groups, classes, scores, heights)
        with native_threads(self.n_threads):
            self.model_ = self._fit_one(rows, seed)
            self.n_iter_ = int(self.model_.n_iter_)
            self._fit_operating_point(rows, seed, detections)
        return self

    _KIND = "hgb"
    _SAVED_PARTS = ("model",)
    _OPTIONAL_PARTS = ("model_2d",)
    _SAVED_OPTIONAL = ("weight_2d_",)
    _SAVED_NONZERO = ("floor_2d_",)
    _IMAGE_MODEL = True

    def _saved_parts(self) -> dict:
        image = {} if self.model_2d_ is None else {"model_2d": self.model_2d_}
        return {"model": self.model_, **image}

    def _restore(self, fitted: dict, arrays: dict, where: str, n_features: int) -> None:
        for part in ("model", "model_2d"):
            model = arrays.get(part)
            if part == "model_2d" and model is None:
                continue
            if (
                not isinstance(model, HistGradientBoostingClassifier)
                or getattr(model, "n_features_in_", None) != n_features
            ):
                raise ValueError(
                    f"{where}, field '{part}': expected a fitted "
                    f"HistGradientBoostingClassifier on {n_features} features"
                )
            # before predicting; a damaged part is named by its own field
            check_tree_model(model, n_features, int(self.max_iter), where, part)
        self.model_, self.model_2d_ = arrays["model"], arrays.get("model_2d")
        self.n_iter_ = int(self.model_.n_iter_)
        if self.model_2d_ is not None and "weight_2d_" not in fitted:
            raise ValueError(  # the image model would be silently ignored
                f"{where} fitted, field 'weight_2d_': missing; expected the weight of the image "
                "model the file holds (model_2d)"
            )
        self.weight_2d_ = _schema.number(
            fitted.get("weight_2d_", 0.0), f"{where} fitted, field 'weight_2d_'", 0.0, 1.0
        )
        self.floor_2d_ = _schema.number(
            fitted.get("floor_2d_", 0.0), f"{where} fitted, field 'floor_2d_'", 0.0, 1.0
        )
        for name in ("weight_2d_", "floor_2d_"):
            if getattr(self, name) > 0 and self.model_2d_ is None:
                raise ValueError(
                    f"{where}, field 'model_2d': missing; expected the image model that "
                    f"{name}={getattr(self, name):g} weighs in"
                )

    def _predict_p(self, X: np.ndarray) -> np.ndarray:
        if not (self.weight_2d_ > 0 or self.floor_2d_ > 0):
            return self._model_p(self.model_, X)
        if len(X) <= FLAT_ROWS:  # both ensembles in one walk
            p, p_2d = _flat_trees(self.model_, self.model_2d_).predict_p(X).T
        else:
            p, p_2d = self._model_p(self.model_, X), self._model_p(self.model_2d_, X)
        return mix_2d(p, p_2d, self.weight_2d_, self.floor_2d_)

    def _model_p(self, model, X: np.ndarray) -> np.ndarray:
        if len(X) <= FLAT_ROWS:  # a frame's boxes: set-up would cost more than the trees
            return _flat_trees(model).predict_p(X)
        with native_threads(self.n_threads):
            return self._proba_one(model, X)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        return tags


def _flat_trees(*models) -> FlatTrees:
    """Fitted ensembles' trees as flat arrays, laid out once per ensemble or pair (kept beside
    the first, not in it: predicting leaves the estimator as it was)."""
    laid = _FLAT.get(models[0])
    if laid is None:
        laid = _FLAT[models[0]] = []
    for others, flat in laid:  # by identity: a refitted image model is another ensemble
        if len(others) == len(models) - 1 and all(a is b for a, b in zip(others, models[1:])):
            return flat
    flat = FlatTrees(*models)
    laid.append((models[1:], flat))
    return flat
