"""The private names of scikit-learn that VaLID uses, in one place (as imbalanced-learn keeps
its own): the fit-time parameter validation, the sample-weight check, the warning for
options passed by position that became keyword-only, and the histogram gradient boosting
internals the tree verifier reads and checks in model files. Each is tested by name
(``tests/test_sklearn_compat.py``), so a scikit-learn release that moves one fails one test
that says which."""

from __future__ import annotations

from types import SimpleNamespace

from sklearn.base import _fit_context
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_sample_weight, _deprecate_positional_args

__all__ = [
    "Interval",
    "StrOptions",
    "_check_sample_weight",
    "_deprecate_positional_args",
    "_fit_context",
    "hgb_binning",
    "hgb_parts",
]


def hgb_parts() -> SimpleNamespace:
    """The histogram gradient boosting's loss, bin mapper, node record and predictor types
    (imported when first needed: the ensemble's modules are large)."""
    from sklearn._loss.loss import HalfBinomialLoss
    from sklearn.ensemble._hist_gradient_boosting.binning import _BinMapper
    from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE
    from sklearn.ensemble._hist_gradient_boosting.predictor import TreePredictor

    return SimpleNamespace(
        HalfBinomialLoss=HalfBinomialLoss,
        BinMapper=_BinMapper,
        PREDICTOR_RECORD_DTYPE=PREDICTOR_RECORD_DTYPE,
        TreePredictor=TreePredictor,
    )


def hgb_binning():
    """The module that finds the ensemble's bin edges (see ``verifiers._binning``)."""
    from sklearn.ensemble._hist_gradient_boosting import binning

    return binning
