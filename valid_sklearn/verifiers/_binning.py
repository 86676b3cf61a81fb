"""The tree ensemble's weighted bin edges, computed in one call instead of 254.

scikit-learn's histogram gradient boosting (1.8 and later) finds the bin edges of every
feature from weighted quantiles when it is given sample weights, as VaLID's class weight
gives it, with a Python loop over the 254 percentiles of each feature; the loop is most of
a verifier's fit. The same arithmetic (``_weighted_percentile``'s averaged inverted CDF:
one sort, one cumulative sum, a search per percentile) runs here for every percentile at
once and gives the same edges, bit for bit (``tests/test_verifier.py``).
:func:`one_call_bin_edges` swaps it in while a block runs and restores scikit-learn's own
afterwards; where the private function is not the one expected it changes nothing.
"""

from __future__ import annotations

import inspect
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

__all__ = ["one_call_bin_edges"]

_LOCK = threading.Lock()
_ACTIVE = [0]  # blocks inside the swap, across threads


def _expected(binning) -> bool:
    """The private function this module replaces looks as written against: weighted
    bins by ``_weighted_percentile(..., average=True)`` (scikit-learn 1.8 and later)."""
    own = getattr(binning, "_find_binning_thresholds", None)
    if own is None or not hasattr(binning, "ALMOST_INF"):
        return False
    if list(inspect.signature(own).parameters) != ["col_data", "max_bins", "sample_weight"]:
        return False
    source = inspect.getsource(own)
    return "_weighted_percentile(" in source and "average=True" in source


def _edges(own):
    from .._sklearn_compat import hgb_binning

    binning = hgb_binning()

    eps = np.finfo(np.float64).eps

    def find_binning_thresholds(col_data, max_bins, sample_weight=None):
        if sample_weight is None:
            return own(col_data, max_bins, sample_weight)
        missing = np.isnan(col_data)
        if missing.any():
            col_data, sample_weight = col_data[~missing], sample_weight[~missing]
        nonzero = sample_weight != 0
        col_data, sample_weight = col_data[nonzero], sample_weight[nonzero]
        order = np.argsort(col_data)
        col_data, sample_weight = col_data[order], sample_weight[order]
        if len(np.unique(col_data)) <= max_bins:  # midpoints of the values: no quantiles
            return own(col_data, max_bins, sample_weight)
        values = np.asarray(col_data, dtype=np.float64)
        # as _weighted_percentile(values, weights, p, average=True) for each p: its own
        # (unstable) sort of the column, weights cumulated in that order
        ranked = np.argsort(values.reshape(-1, 1), axis=0)[:, 0]
        cdf = np.cumsum(np.asarray(sample_weight, dtype=np.float64)[ranked])
        percentiles = np.linspace(0, 100, num=max_bins + 1)[1:-1]
        target = percentiles / 100 * cdf[-1]
        last = len(values) - 1
        at = np.clip(np.searchsorted(cdf, target), 0, last)
        above = cdf[at] - target > eps
        low = values[ranked[at]]
        high = values[ranked[np.clip(at + 1, 0, last)]]
        edges = np.where(above, low, (low + high) / 2)
        unique = np.unique(edges)
        if unique.shape[0] != edges.shape[0]:
            edges = unique
        np.clip(edges, a_min=None, a_max=binning.ALMOST_INF, out=edges)
        return edges

    return find_binning_thresholds


@contextmanager
def one_call_bin_edges() -> Iterator[None]:
    """Inside the block, weighted bin edges come from one ``_weighted_percentile`` call per
    feature (the same edges as scikit-learn's loop)."""
    from .._sklearn_compat import hgb_binning

    binning = hgb_binning()

    with _LOCK:
        swap = _ACTIVE[0] == 0 and _expected(binning)
        if swap:
            own = binning._find_binning_thresholds
            binning._find_binning_thresholds = _edges(own)
            binning._own_find_binning_thresholds = own
        _ACTIVE[0] += 1
    try:
        yield
    finally:
        with _LOCK:
            _ACTIVE[0] -= 1
            if _ACTIVE[0] == 0 and hasattr(binning, "_own_find_binning_thresholds"):
                binning._find_binning_thresholds = binning._own_find_binning_thresholds
                del binning._own_find_binning_thresholds
