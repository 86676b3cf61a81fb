"""Moved to :mod:`valid_sklearn.verifiers`; this path re-exports it until the next release."""

import warnings

from .verifiers import PAPER_RECIPE, VaLIDVerifier, class_tp_loss_thresholds, tp_loss_threshold

__all__ = ["PAPER_RECIPE", "VaLIDVerifier", "class_tp_loss_thresholds", "tp_loss_threshold"]

warnings.warn(
    "valid_sklearn.verifier is deprecated and will be removed in the next release; import "
    "from valid_sklearn.verifiers instead",
    FutureWarning,
    stacklevel=2,
)
