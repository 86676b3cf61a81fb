"""The tree ensemble's weighted bin edges, computed in one call instead of 254.

scikit-learn's histogram gradient boosting (1.8 and later) finds the bin edges of every
feature from weighted quantiles when it is given sample weights, as VaLID's class weight
gives it, with a Python loop over the 254 percentiles of each feature; the loop is most of
a verifier's fit. The same arithmetic (``_weighted_percentile``'s averaged inverted CDF:
one sort, one cumulative sum, a search per percentile) runs here for every percentile at
once and gives the same edges, bit for bit (``tests/test_verifier.py``).
:func:`fit_one_call` fits a subclass of the ensemble whose bin mapper finds them so, then
hands back a plain ``HistGradientBoostingClassifier``, attribute for attribute: nothing of
scikit-learn's module state is changed. Where its private function is not the one this was
written against, or its bin mapper would subsample, scikit-learn's own binning runs.
"""

from __future__ import annotations

import inspect
from functools import lru_cache

import numpy as np

__all__ = ["fit_one_call"]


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


def _one_call_edges(col_data, max_bins: int, sample_weight, own, almost_inf: float):
    """``own(col_data, max_bins, sample_weight)`` (scikit-learn's weighted edges), with the
    percentiles found at once."""
    eps = np.finfo(np.float64).eps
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
    np.clip(edges, a_min=None, a_max=almost_inf, out=edges)
    return edges


@lru_cache(maxsize=1)
def _one_call_classes():
    """The ensemble and bin mapper that find weighted edges by :func:`_one_call_edges`
    (made when first needed: scikit-learn's ensemble modules are large)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from .._sklearn_compat import hgb_binning, hgb_parts

    binning, BinMapper = hgb_binning(), hgb_parts().BinMapper
    own = binning._find_binning_thresholds
    expected = _expected(binning)

    class OneCallBinMapper(BinMapper):
        def fit(self, X, y=None, sample_weight=None):
            plain = (
                sample_weight is None
                or not expected
                or not 3 <= self.n_bins <= 256
                or self.is_categorical is not None
                or self.known_categories is not None
                or (self.subsample is not None and X.shape[0] > self.subsample)
            )
            if plain:  # scikit-learn's own fit: subsampling, categories, no weights
                return super().fit(X, y, sample_weight)
            X = np.asarray(X, dtype=np.float64)
            self.is_categorical_ = np.zeros(X.shape[1], dtype=np.uint8)
            self.missing_values_bin_idx_ = self.n_bins - 1
            self.bin_thresholds_ = [
                _one_call_edges(X[:, f], self.n_bins - 1, sample_weight, own, binning.ALMOST_INF)
                for f in range(X.shape[1])
            ]
            self.n_bins_non_missing_ = np.array(
                [len(t) + 1 for t in self.bin_thresholds_], dtype=np.uint32
            )
            return self

    class OneCallEnsemble(HistGradientBoostingClassifier):
        def _bin_data(self, X, sample_weight, is_training_data):
            if is_training_data and type(self._bin_mapper) is BinMapper:
                self._bin_mapper = OneCallBinMapper(**self._bin_mapper.get_params())
            return super()._bin_data(X, sample_weight, is_training_data)

    return HistGradientBoostingClassifier, BinMapper, OneCallEnsemble


def fit_one_call(model, X, y, sample_weight):
    """``model.fit(X, y, sample_weight=...)`` with the weighted bin edges found in one call
    per feature: the same edges, trees and predictions, as a plain
    ``HistGradientBoostingClassifier`` (its bin mapper a plain one too)."""
    Ensemble, BinMapper, OneCallEnsemble = _one_call_classes()
    fast = OneCallEnsemble(**model.get_params()).fit(X, y, sample_weight=sample_weight)
    plain = Ensemble(**fast.get_params())
    vars(plain).update(vars(fast))
    mapper = BinMapper(**fast._bin_mapper.get_params())
    vars(mapper).update(vars(fast._bin_mapper))
    vars(plain)["_bin_mapper"] = mapper
    return plain
