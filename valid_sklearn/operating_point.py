"""Moved to :mod:`valid_sklearn.verifiers`; this path re-exports it until the next release."""

import warnings

from .verifiers import OperatingPointMixin, class_tp_loss_thresholds, tp_loss_threshold

__all__ = ["OperatingPointMixin", "class_tp_loss_thresholds", "tp_loss_threshold"]

warnings.warn(
    "valid_sklearn.operating_point is deprecated and will be removed in the next release; import "
    "from valid_sklearn.verifiers instead",
    FutureWarning,
    stacklevel=2,
)
