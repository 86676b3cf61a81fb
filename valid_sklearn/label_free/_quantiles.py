"""A detector's scores as quantiles: within its own outputs, or among a stored reference of
them (what the label-free model reads in place of a score)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd


def score_quantiles(table: pd.DataFrame) -> np.ndarray:
    """The mid-rank quantile of every row's ``score`` among the rows of its class.

    ``(n_below + n_equal / 2) / n`` of the rows of the same ``type``: in (0, 1), ties
    equal, the order within a class kept (KITTI AP, evaluated per class, is unchanged).
    Only ``type`` and ``score`` are read: no label column.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import score_quantiles
    >>> t = pd.DataFrame({"type": ["Car", "Car", "Car", "Car", "Cyclist"],
    ...                   "score": [0.9, 120.0, 0.9, 0.1, 0.3]})
    >>> score_quantiles(t).tolist()
    [0.5, 0.875, 0.5, 0.125, 0.5]
    """
    types = table["type"].astype(str).to_numpy()
    score = table["score"].to_numpy(dtype=np.float64)
    return quantiles_against(types, score, _sorted_by_class(types, score))


def _sorted_by_class(types: np.ndarray, score: np.ndarray) -> dict[str, np.ndarray]:
    """Each class's scores, sorted."""
    return {str(n): np.sort(score[types == n]) for n in np.unique(types)}


def with_quantiles(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with its scores replaced by :func:`score_quantiles`."""
    return table.assign(score=score_quantiles(table)) if len(table) else table


def quantiles_against(
    types: np.ndarray, scores: np.ndarray, reference: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Every score's mid-rank quantile among the sorted ``reference`` scores of its class:
    what :func:`score_quantiles` gives a box of the reference set, for a box of any frame.
    NaN for a class the reference lacks.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.label_free import quantiles_against
    >>> ref = {"Car": np.array([0.1, 0.9, 0.9, 120.0])}
    >>> quantiles_against(np.array(["Car", "Car", "Van"]), np.array([0.9, 200.0, 0.5]), ref)
    array([0.5, 1. , nan])
    """
    out = np.full(len(scores), np.nan)
    for name in np.unique(types):  # a handful of classes
        ref = reference.get(str(name))
        if ref is None:
            continue
        rows = types == name
        s = scores[rows]
        out[rows] = (np.searchsorted(ref, s, "left") + np.searchsorted(ref, s, "right")) / (
            2.0 * len(ref)
        )
    return out
