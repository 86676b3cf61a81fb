"""Moved to :mod:`valid_sklearn.verifiers`; this path re-exports it until the next release."""

import warnings

from .verifiers import MatchVerifier

__all__ = ["MatchVerifier"]

warnings.warn(
    "valid_sklearn.baselines is deprecated and will be removed in the next release; import "
    "from valid_sklearn.verifiers instead",
    FutureWarning,
    stacklevel=2,
)
