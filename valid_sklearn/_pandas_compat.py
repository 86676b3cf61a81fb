"""The low-level names of pandas that VaLID uses, in one place (tested by name in
``tests/test_sklearn_compat.py``): a DataFrame's column as its array without building a
Series, and a frame's answer built from its blocks. A frame's table holds a few boxes, and
pandas spends most of a column read making the Series (8 us of about 9 a column) and most of
a small DataFrame's construction checking each column (the per-frame path reads some 40
columns a frame and returns some 25)."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import pandas as pd

__all__ = ["column_arrays", "column_numbers", "frame_of"]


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


def _from_blocks():
    """pandas' ``create_dataframe_from_blocks`` (``pandas.api.internals``, pandas >= 3), or
    ``None``."""
    try:
        from pandas.api.internals import create_dataframe_from_blocks
    except ImportError:
        return None
    return create_dataframe_from_blocks


@lru_cache(maxsize=1)
def _string_dtype():
    """The dtype the constructor infers for a column of strings (pandas 3: ``str``)."""
    return pd.Series(np.array(["a"], dtype=object)).dtype


@lru_cache(maxsize=16)
def _columns(names: tuple) -> pd.Index:
    """The column index of these names (immutable: one per layout a stream hands over)."""
    return pd.Index(list(names))


def _inferred(values: np.ndarray):
    """An object or text column as the constructor infers it: strings (and missing values)
    as its string dtype, anything else as it is."""
    if pd.api.types.infer_dtype(values, skipna=True) == "string":
        dtype = _string_dtype()
        return pd.array(values, dtype=dtype) if isinstance(dtype, pd.StringDtype) else values
    return pd.Series(values, copy=False).array


def frame_of(columns: dict, index: pd.Index) -> pd.DataFrame:
    """``pd.DataFrame(columns, index=index)`` (the same dtypes, values and order) for columns
    of ``len(index)`` values, built from one block per numpy dtype where pandas has
    ``create_dataframe_from_blocks``: half the constructor's time for a frame's answer
    (its per-column checks and inference). A column of strings is given the dtype the
    constructor infers for one; a column of any other kind than numbers, booleans, objects
    or a pandas extension array goes through the constructor."""
    make = _from_blocks()
    if make is None:
        return pd.DataFrame(columns, index=index)
    numeric, blocks = {}, []
    n = len(index)
    for i, values in enumerate(columns.values()):
        if isinstance(values, np.ndarray) and values.dtype.kind in "OU":
            values = _inferred(values)
            if isinstance(values, pd.arrays.NumpyExtensionArray):
                values = values.to_numpy()
        if isinstance(values, np.ndarray) and values.dtype.kind in "fiubO":
            if values.shape != (n,):
                return pd.DataFrame(columns, index=index)
            numeric.setdefault(values.dtype, []).append((i, values))
        elif isinstance(values, pd.api.extensions.ExtensionArray) and len(values) == n:
            blocks.append((values.copy(), np.array([i])))  # its own, as the constructor's
        else:
            return pd.DataFrame(columns, index=index)
    for group in numeric.values():
        blocks.append((np.vstack([v for _, v in group]), np.array([i for i, _ in group])))
    return make(blocks, index=index, columns=_columns(tuple(columns)))
