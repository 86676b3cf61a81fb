"""Pairs of boxes that share a frame (or a frame and a class), without a loop over frames."""

from __future__ import annotations

import numpy as np
import pandas as pd

#: Box pairs formed at once when matching a table's or a frame's boxes (about 100 MB of
#: temporaries).
PAIR_BLOCK = 1_000_000
#: Up to this many candidate pairs, pairs come from one comparison of every key with every
#: other (the same pairs in the same order as the sorted join, with less set-up).
_DENSE_PAIRS = 4096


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
    blocks = list(same_key_pair_blocks(key_a, key_b, None))
    if not blocks:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return blocks[0]


def same_key_pair_blocks(key_a: np.ndarray, key_b: np.ndarray, max_pairs: int | None):
    """:func:`same_key_pairs` in consecutive blocks of at most ``max_pairs`` pairs.

    The pairs of a frame with millions of boxes never exist all at once; joined, the blocks
    are the pairs of :func:`same_key_pairs`, in the same order. ``None``: one block.
    """
    key_a = np.asarray(key_a)
    key_b = np.asarray(key_b)
    if len(key_a) * len(key_b) <= _DENSE_PAIRS:  # a frame's few boxes: compare them all
        same = key_a[:, None] == key_b[None, :]
        if max_pairs is None or same.sum() <= max_pairs:
            if same.any():
                yield np.nonzero(same)  # a-major, b's order within each row, as below
            return
    order_b = np.argsort(key_b, kind="stable")
    sorted_b = key_b[order_b]
    lo = np.searchsorted(sorted_b, key_a, side="left")
    count = np.searchsorted(sorted_b, key_a, side="right") - lo
    ends = np.cumsum(count)
    total = int(ends[-1]) if len(ends) else 0
    step = max(total, 1) if max_pairs is None else max(int(max_pairs), 1)
    for start in range(0, total, step):
        stop = min(start + step, total)
        # the rows of a the block touches, and the part of each row's pairs inside it
        top = np.searchsorted(ends, stop - 1, side="right") + 1
        rows = np.arange(np.searchsorted(ends, start, side="right"), top)
        first = ends[rows] - count[rows]
        begin = np.maximum(first, start)
        n = np.minimum(ends[rows], stop) - begin
        row = np.repeat(rows, n)
        within = np.arange(stop - start) - np.repeat(np.cumsum(n) - n - (begin - first), n)
        yield row, order_b[lo[row] + within]


def table_pairs(
    a: pd.DataFrame, b: pd.DataFrame, same_class: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Row pairs of two box tables in the same frame (and of the same ``type`` if asked)."""
    return same_key_pairs(*_table_keys(a, b, same_class))


def table_pair_blocks(a: pd.DataFrame, b: pd.DataFrame, same_class: bool, max_pairs: int):
    """:func:`table_pairs` in consecutive blocks of at most ``max_pairs`` pairs."""
    return same_key_pair_blocks(*_table_keys(a, b, same_class), max_pairs)


def _table_keys(a: pd.DataFrame, b: pd.DataFrame, same_class: bool):
    frames = pd.Index(sorted(set(a["frame"].astype(str)) | set(b["frame"].astype(str))))
    ka, kb = codes(a["frame"], frames), codes(b["frame"], frames)
    if same_class:
        types = pd.Index(sorted(set(a["type"]) | set(b["type"])))
        ka = ka * len(types) + types.get_indexer(a["type"])
        kb = kb * len(types) + types.get_indexer(b["type"])
    return ka, kb
