"""Moved to :mod:`valid_sklearn.peers`; this path re-exports it until the next release."""

import warnings

from .peers import MAX_DISTANCE, SENTINEL, PairFusion, pair_features, pair_fusion_weights

__all__ = ["MAX_DISTANCE", "SENTINEL", "PairFusion", "pair_features", "pair_fusion_weights"]

warnings.warn(
    "valid_sklearn.pair_fusion is deprecated and will be removed in the next release; import "
    "from valid_sklearn.peers instead",
    FutureWarning,
    stacklevel=2,
)
