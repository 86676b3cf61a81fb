"""``fit``'s rows, checked once for every verifier: the matrix, the labels as indices into
two classes, the sample weights, the frame of every row, and what the operating point reads
of each row (its class, LiDAR score and box height)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from sklearn.utils import check_random_state
from sklearn.utils.multiclass import check_classification_targets, type_of_target
from sklearn.utils.validation import validate_data

from .._sklearn_compat import _check_sample_weight

__all__ = ["FitRows", "fit_rows"]

#: Without frames (``groups``), rows fall into this many contiguous blocks for the folds.
FALLBACK_BLOCKS = 20


@dataclass(frozen=True)
class FitRows:
    """The rows a verifier trains on (see :func:`fit_rows`)."""

    X: np.ndarray
    y: np.ndarray
    sw: np.ndarray
    weighted: bool  # whether the caller gave sample weights (``sw`` is ones otherwise)
    groups: np.ndarray
    classes: np.ndarray | None = None
    scores: np.ndarray | None = None
    heights: np.ndarray | None = None

    def take(self, index=None, y: np.ndarray | None = None) -> FitRows:
        """The rows at ``index`` (``None``: all), with labels ``y`` in place of these (the
        image model's) if given; what only the operating point reads is left out."""
        labels = self.y if y is None else y
        if index is None:
            return replace(self, y=labels, classes=None, scores=None, heights=None)
        return FitRows(self.X[index], labels[index], self.sw[index], self.weighted,
                       self.groups[index])  # fmt: skip


def fit_rows(estimator, X, y, sample_weight, groups, classes, scores, heights):
    """``estimator.fit``'s arguments checked (``n_features_in_`` and ``classes_`` set on it):
    its :class:`FitRows` and the seed of this fit."""
    name = type(estimator).__name__
    X, y = validate_data(estimator, X, y, dtype=np.float64)
    check_classification_targets(y)
    y_type = type_of_target(y, input_name="y", raise_unknown=True)
    if y_type != "binary":
        raise ValueError(
            "Only binary classification is supported. The type of the target is "
            f"{y_type}. {name} tells real boxes (the larger label) from false ones."
        )
    estimator.classes_, y_index = np.unique(y, return_inverse=True)
    if len(estimator.classes_) != 2:
        raise ValueError(
            f"{name} needs both classes in y to train; got only one class: "
            f"{estimator.classes_.tolist()}"
        )
    n = len(y)
    rows = FitRows(
        X,
        y_index,
        _check_sample_weight(sample_weight, X, dtype=np.float64),
        sample_weight is not None,
        _row_groups(name, groups, n),
        _row_values(name, classes, n, "classes", dtype=str),
        _row_values(name, scores, n, "scores", dtype=np.float64),
        _row_values(name, heights, n, "heights", dtype=np.float64),
    )
    seed = int(check_random_state(estimator.random_state).randint(np.iinfo(np.int32).max - 64))
    return rows, seed


def _row_values(name: str, values, n: int, field: str, dtype=None) -> np.ndarray | None:
    """One value per row of X (``None`` passes through), or a ValueError naming it."""
    if values is None:
        return None
    values = np.asarray(values, dtype=dtype)
    if values.shape != (n,):
        raise ValueError(
            f"{name}.fit: '{field}' has shape {values.shape}; expected one value per row of X "
            f"({n},)"
        )
    return values


def _row_groups(name: str, groups, n: int) -> np.ndarray:
    """The frame of every row; without frames, contiguous blocks (a frame-sorted table
    keeps its frames together)."""
    if groups is None:
        return np.arange(n) * FALLBACK_BLOCKS // max(n, 1)
    return _row_values(name, groups, n, "groups")
