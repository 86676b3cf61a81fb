"""Parameter constraints in scikit-learn's declarative table, with one change: a bool is not
a number here (``b=True`` or ``ensemble_size=True`` is a mistake, not 1)."""

from __future__ import annotations

import numpy as np

from .._sklearn_compat import Interval

__all__ = ["Number"]


class Number(Interval):
    """:class:`~sklearn.utils._param_validation.Interval` that no bool satisfies.

    Examples
    --------
    >>> from numbers import Real
    >>> from valid_sklearn.verifiers._constraints import Number
    >>> Number(Real, 0, 1, closed="both").is_satisfied_by(True)
    False
    >>> Number(Real, 0, 1, closed="both").is_satisfied_by(0.5)
    True
    """

    def is_satisfied_by(self, val):
        return not isinstance(val, (bool, np.bool_)) and super().is_satisfied_by(val)
