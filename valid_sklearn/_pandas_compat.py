"""The private name of pandas that VaLID uses, in one place (tested by name in
``tests/test_sklearn_compat.py``): a DataFrame's column as its array without building a
Series. A frame's table holds a few boxes, and pandas spends most of a column read making
the Series (8 us of about 9 a column); the per-frame path reads some 40 columns a frame."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

__all__ = ["column_arrays", "column_numbers"]


def column_arrays(frame: pd.DataFrame) -> Callable[[str], object]:
    """``name ->`` the column's values as pandas keeps them (an ndarray for numpy dtypes,
    the extension array otherwise: a Series or a frame made of them has the column's
    dtype), read through ``DataFrame._get_column_array`` where pandas has it and
    the names are unique; through ``frame[name]`` otherwise."""
    fast = getattr(frame, "_get_column_array", None) if frame.columns.is_unique else None
    if fast is None:
        return lambda name: frame[name].array
    get_loc = frame.columns.get_loc
    return lambda name: fast(get_loc(name))


def column_numbers(frame: pd.DataFrame) -> Callable[[str], np.ndarray]:
    """``name -> frame[name].to_numpy()``, without the Series where the column is numpy's."""
    if not frame.columns.is_unique:
        return lambda name: frame[name].to_numpy()
    raw = column_arrays(frame)

    def get(name):
        values = raw(name)  # an extension array converts as its Series would, without one
        return values if isinstance(values, np.ndarray) else values.to_numpy()

    return get
