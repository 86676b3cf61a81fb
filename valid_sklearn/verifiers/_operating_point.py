"""What a verifier's probabilities become: thresholds per class for a true-positive-loss
target and the final-score rule per class, both chosen on out-of-fold predictions over whole
frames (the rule by KITTI AP against the training frames' ground truth).

:class:`OperatingPointMixin` holds this for every verifier (the skorch MLP and the tree
ensemble): a subclass trains one model with ``_fit_one`` and predicts with ``_proba_one``.
"""

from __future__ import annotations

import warnings
from numbers import Integral, Real

import numpy as np
import pandas as pd
from sklearn.model_selection import GroupKFold, check_cv
from sklearn.utils.validation import check_is_fitted, validate_data

from .._sklearn_compat import StrOptions
from ..fusion import (
    ADMISSIONS,
    FUSIONS,
    RACE_SIGMAS,
    RACE_TOLERANCE,
    REJECTED,
    choose_gamma,
    class_values,
    describe_blend,
    fuse_scores,
    race_blends,
    race_choice,
    row_gammas,
)
from ..tables import ValidSklearnWarning
from ._constraints import Number
from ._files import MAX_GAMMA, VerifierFiles
from ._fit_rows import FitRows, fit_rows

#: the KITTI metrics that may choose the blend, or guard it
RACE_METRICS = ("3d", "bev", "2d", "aos")
#: the weights ``a`` of the image model's probability in ``p = p_3d**(1 - a) * p_2d**a``
#: that the race tries when it guards 2D or orientation AP
WEIGHTS_2D = (0.0, 0.5)
#: ... and the floors ``k`` of ``p = max(p_3d, k * p_2d)`` it tries beside them: a box the
#: image model finds right keeps at least ``k`` of that probability, so that a box right in
#: the image but wrong in depth falls below the 3D model's true boxes and not below the
#: boxes wrong in the image too (2D AP kept where 3D AP gains)
FLOORS_2D = (0.5, 0.85)

__all__ = ["OperatingPointMixin", "class_tp_loss_thresholds", "mix_2d", "tp_loss_threshold"]


def mix_2d(p: np.ndarray, p_2d: np.ndarray, a: float, floor: float = 0.0) -> np.ndarray:
    """``max(p**(1 - a) * p_2d**a, floor * p_2d)``: the verifier's probability that a box is
    right in 3D, weighed with its image model's that the box is right in the image (``a``),
    and kept at least ``floor`` times the latter.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.verifiers import mix_2d
    >>> mix_2d(np.array([0.04, 0.9]), np.array([1.0, 0.9]), 0.5).round(6).tolist()
    [0.2, 0.9]
    >>> mix_2d(np.array([0.04, 0.9]), np.array([1.0, 0.9]), 0.0, floor=0.5).tolist()
    [0.5, 0.9]
    """
    mixed = p if a == 0 else np.power(p, 1.0 - a) * np.power(p_2d, a)
    return mixed if floor == 0 else np.maximum(mixed, floor * p_2d)


def tp_loss_threshold(p: np.ndarray, y: np.ndarray, max_tp_loss: float) -> float:
    """The largest threshold that rejects at most ``max_tp_loss`` of the positives.

    Boxes with ``p >= threshold`` are kept; ``floor(max_tp_loss * n_positives)`` positives
    (or fewer, with ties) fall below it. With no positive nothing is rejected (0.0).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.verifiers import tp_loss_threshold
    >>> p = np.array([0.1, 0.2, 0.3, 0.9, 0.05, 0.6])
    >>> y = np.array([1, 1, 1, 1, 0, 0])
    >>> float(tp_loss_threshold(p, y, 0.25)), float(tp_loss_threshold(p, y, 0.2))
    (0.2, 0.1)
    """
    pos = np.sort(np.asarray(p)[np.asarray(y) == 1])
    if pos.size == 0:
        return 0.0
    return float(pos[min(int(np.floor(max_tp_loss * pos.size + 1e-9)), pos.size - 1)])


def class_tp_loss_thresholds(
    p: np.ndarray, y: np.ndarray, classes: np.ndarray, max_tp_loss: float
) -> dict[str, float]:
    """:func:`tp_loss_threshold` for every class that has a positive.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.verifiers import class_tp_loss_thresholds
    >>> p = np.array([0.1, 0.2, 0.3, 0.9])
    >>> y = np.array([1, 1, 1, 0])
    >>> class_tp_loss_thresholds(p, y, np.array(["Car", "Car", "Van", "Van"]), 0.5)
    {'Car': 0.2, 'Van': 0.3}
    """
    classes = np.asarray(classes)
    return {
        str(c): tp_loss_threshold(p[classes == c], y[classes == c], max_tp_loss)
        for c in np.unique(classes)
        if (y[classes == c] == 1).any()
    }


class OperatingPointMixin(VerifierFiles):
    """Thresholds and fusion exponent from out-of-fold predictions (see the module).

    Subclasses define ``_fit_one(rows, seed) -> model`` (``rows``: a :class:`FitRows`),
    ``_proba_one(model, X) -> p`` and ``_predict_p(X)`` (the fitted model's ``p``) and call
    :meth:`_fit_operating_point` at the end of ``fit``; the parameters below are theirs.
    """

    _operating_point_constraints: dict = {
        "threshold": [Number(Real, 0, 1, closed="both")],
        "max_tp_loss": [Number(Real, 0, 1, closed="left"), None],
        "cv": ["cv_object"],
        "fusion": [StrOptions(set(FUSIONS))],
        "gamma": [StrOptions({"auto"}), Number(Real, 0, MAX_GAMMA, closed="both")],
        "b": [StrOptions({"auto"}), Number(Real, 0, 1, closed="both")],
        "rejected": [StrOptions(set(REJECTED))],
        "ground_truth": [pd.DataFrame, None],
        "metric": [StrOptions(set(RACE_METRICS))],
        "metrics": [tuple, list, None],
        "admission": [StrOptions(set(ADMISSIONS))],
    }

    #: whether the verifier trains an image model (``model_2d_``) when 2D AP is guarded
    _IMAGE_MODEL = False

    def _set_model_2d(self, model) -> None:
        """Keep the image model (``None``: none); verifiers without one keep nothing."""
        if self._IMAGE_MODEL:
            self.model_2d_ = model

    def _fit_inputs(self, X, y, sample_weight, groups, classes, scores, heights):
        """``fit``'s arguments checked once for every verifier (:func:`fit_rows`): its rows
        and the seed of this fit."""
        return fit_rows(self, X, y, sample_weight, groups, classes, scores, heights)

    def _folds(self, X, y, groups):
        if isinstance(self.cv, Integral):
            n_groups = len(np.unique(groups))
            if n_groups < self.cv:
                raise ValueError(
                    f"{type(self).__name__} needs at least cv={self.cv} groups (frames) for its "
                    f"out-of-fold predictions; got {n_groups}"
                )
            return GroupKFold(n_splits=self.cv).split(X, y, groups)
        return check_cv(self.cv).split(X, y, groups)

    def _fit_operating_point(self, rows: FitRows, seed: int, detections=None) -> None:
        """Set ``threshold_``, ``class_thresholds_``, the final-score rule (``fusion_``,
        ``fusion_b_``, ``fusion_gamma_``) and ``oof_proba_``."""
        X, y, groups, classes = rows.X, rows.y, rows.groups, rows.classes
        self.class_thresholds_ = {}
        self.threshold_ = float(self.threshold)
        self.fusion_ = self.fusion
        self.weight_2d_ = self.floor_2d_ = 0.0
        self._set_model_2d(None)
        race = self.fusion == "blend" and self.b == "auto"
        self.fusion_b_ = {"": float(self.b)} if self.fusion == "blend" and not race else {}
        if race and (self.ground_truth is None or detections is None):
            if detections is not None:  # a pipeline's fit, without the labels to race on
                warnings.warn(
                    f"{type(self).__name__}: no ground_truth, so the final score is the "
                    f"safe default score * p**{self._fallback_gamma()} for every class; pass "
                    "ground_truth= (make_valid_pipeline, 'fit --gt') to choose it per class "
                    "by KITTI AP",
                    ValidSklearnWarning,
                    stacklevel=4,
                )
            race, self.fusion_ = False, "power"
        auto_gamma = self.fusion_ == "power" and self.gamma == "auto"
        self.fusion_gamma_ = {} if auto_gamma else {"": float(self._fixed_gamma())}
        if self.max_tp_loss is None and not auto_gamma and not race:
            return
        oof = np.zeros(len(y))
        for k, (tr, te) in enumerate(self._folds(X, y, groups)):
            model = self._fit_one(rows.take(tr), seed + 1 + k)
            oof[te] = self._proba_one(model, X[te])
        self.oof_proba_ = oof
        if auto_gamma:
            self._set_thresholds(oof, y, classes)
            if rows.scores is None:
                raise ValueError(
                    f"{type(self).__name__} with fusion='power', gamma='auto' needs the LiDAR "
                    "score of every row to choose gamma ('scores' in fit; VaLIDPipeline passes "
                    "the detection table's 'score' column)"
                )
            accepted = oof >= self.row_thresholds(classes)
            self.fusion_gamma_ = choose_gamma(
                rows.scores, oof, y, accepted, rows.heights, classes, rejected=self.rejected
            )
        elif race:
            self._race(rows, seed, detections, oof)
        else:
            self._set_thresholds(oof, y, classes)

    def _set_thresholds(self, p, y, classes) -> None:
        if self.max_tp_loss is not None:
            if classes is not None:
                self.class_thresholds_ = class_tp_loss_thresholds(p, y, classes, self.max_tp_loss)
            overall = tp_loss_threshold(p, y, self.max_tp_loss)
            self.threshold_ = min([overall, *self.class_thresholds_.values()])

    def _race_metrics(self) -> list[str]:
        """The objective ``metric`` and the ``metrics`` it may not lower, checked."""
        metrics = [self.metric] if self.metrics is None else list(self.metrics)
        bad = [m for m in metrics if m not in RACE_METRICS]
        if bad or not metrics:
            raise ValueError(
                f"The 'metrics' parameter of {type(self).__name__} must be KITTI metrics out "
                f"of {list(RACE_METRICS)}; got {self.metrics!r}"
            )
        return list(dict.fromkeys([self.metric, *metrics]))

    def _race(self, rows: FitRows, seed: int, detections, oof) -> None:
        """Choose the final score per class by KITTI AP of the out-of-fold rescored frames:
        the blend ``b``, and, where 2D or orientation AP is guarded and the verifier has an
        image model, how its ``p_2d`` (the box is right in the image) enters ``p``: the
        weight ``a`` or the floor ``k`` of :func:`mix_2d`."""
        if not isinstance(detections, pd.DataFrame) or len(detections) != len(rows.y):
            raise ValueError(
                f"{type(self).__name__}.fit: 'detections' must be the detection table of "
                f"the {len(rows.y)} rows of X (VaLIDPipeline passes it); got "
                f"{type(detections).__name__} of length {len(detections)}"
            )
        X, y, groups, classes = rows.X, rows.y, rows.groups, rows.classes
        metrics = self._race_metrics()
        y_2d, oof_2d = None, None
        if self._IMAGE_MODEL and {"2d", "aos"} & set(metrics):
            from ..labels import label_detections

            y_2d = np.asarray(label_detections(detections, self.ground_truth, metric="2d"))
            if len(np.unique(y_2d)) == 2:
                oof_2d = np.zeros(len(y))
                for k, (tr, te) in enumerate(self._folds(X, y_2d, groups)):
                    model = self._fit_one(rows.take(tr, y_2d), seed + 101 + k)
                    oof_2d[te] = self._proba_one(model, X[te])
        # the image model's variants: (a, k) of mix_2d, the 3D model alone (0, 0) first
        variants = [(0.0, 0.0)]
        if oof_2d is not None:
            variants = [(a, 0.0) for a in WEIGHTS_2D] + [(0.0, k) for k in FLOORS_2D]
        candidates = []  # per variant: p, its thresholds and verdicts
        for a, k in variants:
            p = mix_2d(oof, oof_2d, a, k)  # (0, 0): oof itself
            self.class_thresholds_, self.threshold_ = {}, float(self.threshold)
            self._set_thresholds(p, y, classes)
            candidates.append((p, dict(self.class_thresholds_), self.threshold_,
                               p >= self.row_thresholds(classes)))  # fmt: skip
        races = race_blends(
            detections,
            np.stack([c[0] for c in candidates]),
            np.stack([c[3] for c in candidates]),
            self.ground_truth,
            rejected=self.rejected,
            metric=self.metric,
            metrics=metrics,
            random_state=seed,
        )
        best = None
        for v, ((a, k), (p, thresholds, overall, _)) in enumerate(zip(variants, candidates)):
            race = races[races["variant"] == v].drop(columns="variant").reset_index(drop=True)
            choice = race_choice(race, self.metric, RACE_SIGMAS, RACE_TOLERANCE, self.admission)
            value = float(choice["value"].sum())
            if best is None or value > best[0] + 1e-12:  # ties keep the earlier variant
                # the thresholds each class raced with: the LiDAR ranking may set them to 0
                raced = race.assign(
                    weight_2d=a, floor_2d=k,
                    threshold=class_values(thresholds, race["class"], overall),
                )  # fmt: skip
                best = (value, (a, k), p, raced, choice, thresholds, overall)
        _, (a, k), self.oof_proba_, self.fusion_race_, choice, thresholds, self.threshold_ = best
        self.weight_2d_, self.floor_2d_ = float(a), float(k)
        self.class_thresholds_ = dict(thresholds)
        self._set_blends(choice)
        image = a > 0 or k > 0
        self._set_model_2d(self._fit_one(rows.take(None, y_2d), seed + 100) if image else None)

    def _set_blends(self, choice) -> None:
        """``fusion_b_`` from a :func:`~valid_sklearn.fusion.race_choice`; a class where no
        candidate gains without harm keeps the LiDAR ranking, nothing of it rejected."""
        fallback = self._fallback_gamma()
        self.fusion_b_ = {"": fallback / (1 + fallback)}  # classes KITTI does not evaluate
        for cls, b in zip(choice["class"], choice["b"]):
            if np.isnan(b):
                self.fusion_b_[cls], self.class_thresholds_[cls] = 0.0, 0.0
            else:
                self.fusion_b_[cls] = float(b)

    def _fallback_gamma(self) -> float:
        """The exponent of today's safe ``score * p**gamma`` (without ground truth)."""
        return 1.0 if self.gamma == "auto" else float(self.gamma)

    def _fixed_gamma(self) -> float:
        fusion = getattr(self, "fusion_", self.fusion)
        if fusion == "product":
            return 1.0
        if fusion == "lidar":
            return 0.0
        return self._fallback_gamma()

    def row_thresholds(self, classes=None) -> np.ndarray | float:
        """The acceptance threshold of every row: its class's, else ``threshold_``.

        Parameters
        ----------
        classes : array-like of str, default=None
            The class of every row; ``None`` gives ``threshold_``.

        Returns
        -------
        thresholds : ndarray of float or float
        """
        _check_fitted(self)
        if classes is None or not self.class_thresholds_:
            return self.threshold_
        return class_values(self.class_thresholds_, classes, self.threshold_)

    def fuse(self, scores, p, classes=None, accepted=None) -> np.ndarray:
        """The final score of every row by this verifier's ``fusion`` and ``rejected`` rules.

        Parameters
        ----------
        scores : array-like of shape (n,)
            LiDAR scores.
        p : array-like of shape (n,)
            This verifier's probabilities.
        classes : array-like of str, default=None
            For the class thresholds and class exponents.
        accepted : array-like of bool, default=None
            Verdicts; ``None``: ``p >= row_thresholds(classes)``.

        Returns
        -------
        fused : ndarray of shape (n,)
        """
        _check_fitted(self)
        p = np.asarray(p, dtype=np.float64)
        if accepted is None:
            accepted = p >= self.row_thresholds(classes)
        names = np.full(len(p), "") if classes is None else np.asarray(classes, dtype=str)
        fusion = getattr(self, "fusion_", self.fusion)
        if fusion == "blend":
            b = row_gammas(self.fusion_b_, names, 0.0)
            return fuse_scores(scores, p, accepted, "blend", rejected=self.rejected, b=b)
        gamma = row_gammas(self.fusion_gamma_, names, self._fixed_gamma())
        return fuse_scores(scores, p, accepted, fusion, gamma, self.rejected)

    def final_scores(self) -> dict[str, str]:
        """The final score of every class in words (``''``: any other class).

        Returns
        -------
        rules : dict of str to str
            E.g. ``{'Car': 'score**0.1 * p**0.9', 'Pedestrian': 'p', '': ...}``.
        """
        check_is_fitted(self)
        fusion = getattr(self, "fusion_", self.fusion)
        if fusion == "blend":
            return {c: describe_blend(b) for c, b in sorted(self.fusion_b_.items())}
        if fusion == "product":
            return {"": "score * p"}
        if fusion == "lidar":
            return {"": "score"}
        return {c: f"score * p**{g:g}" for c, g in sorted(self.fusion_gamma_.items())}

    def predict_proba(self, X) -> np.ndarray:
        """Probability of each class, ``[:, 1]`` being "real box".

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        proba : ndarray of shape (n_samples, 2)
        """
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        if len(X) == 0:
            return np.zeros((0, 2))
        p = self._predict_p(X)
        return np.column_stack([1 - p, p])

    def predict(self, X, classes=None) -> np.ndarray:
        """``classes_[1]`` where ``p`` reaches the (row class) threshold, else ``classes_[0]``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
        classes : array-like of str, default=None
            The object class of every row, for the class thresholds of ``max_tp_loss``.

        Returns
        -------
        y : ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        p = self.predict_proba(X)[:, 1]
        return self.classes_[(p >= self.row_thresholds(classes)).astype(int)]


def _check_fitted(verifier) -> None:
    """scikit-learn's ``check_is_fitted`` where the operating point is missing: per frame,
    its scan of every attribute costs more than the thresholds it guards."""
    if not hasattr(verifier, "threshold_"):
        check_is_fitted(verifier)
