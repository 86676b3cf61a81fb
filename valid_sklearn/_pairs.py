"""Pairs of boxes that share a frame (or a frame and a class), without a loop over frames."""

from __future__ import annotations

import numpy as np
import pandas as pd


def codes(values: pd.Series, categories: pd.Index) -> np.ndarray:
    """Integer code of every value in ``categories`` (-1 when absent), fast for categoricals."""
    if isinstance(values.dtype, pd.CategoricalDtype):
        own = categories.get_indexer(values.cat.categories.astype(str))
        c = values.cat.codes.to_numpy()
        return np.where(c >= 0, own[c], -1)
    return categories.get_indexer(values.astype(str))


def same_key_pairs(key_a: np.ndarray, key_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every ``(i, j)`` with ``key_a[i] == key_b[j]``.

    Pairs come ``a``-major in ``a``'s order, and in ``b``'s order within each ``i``: the
    order of the devkit's nested loops.
    """
    key_a = np.asarray(key_a)
    key_b = np.asarray(key_b)
    order_b = np.argsort(key_b, kind="stable")
    sorted_b = key_b[order_b]
    lo = np.searchsorted(sorted_b, key_a, side="left")
    count = np.searchsorted(sorted_b, key_a, side="right") - lo
    ia = np.repeat(np.arange(len(key_a)), count)
    within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    return ia, order_b[np.repeat(lo, count) + within]


def table_pairs(
    a: pd.DataFrame, b: pd.DataFrame, same_class: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Row pairs of two box tables in the same frame (and of the same ``type`` if asked)."""
    frames = pd.Index(sorted(set(a["frame"].astype(str)) | set(b["frame"].astype(str))))
    ka, kb = codes(a["frame"], frames), codes(b["frame"], frames)
    if same_class:
        types = pd.Index(sorted(set(a["type"]) | set(b["type"])))
        ka = ka * len(types) + types.get_indexer(a["type"])
        kb = kb * len(types) + types.get_indexer(b["type"])
    return same_key_pairs(ka, kb)
