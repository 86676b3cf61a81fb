"""Checks of the fields a saved model holds: each names the field and what was expected.

A model file is data from outside: every field is checked for its type, shape and range
against what the fitted estimator needs before anything is built from it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from numbers import Integral, Real

import numpy as np

#: no feature vector of this package is wider; a larger count is a damaged or crafted file
MAX_FEATURES = 10_000


def fields(value, where: str, allowed: Iterable[str], required: Iterable[str] = ()) -> dict:
    """A dict with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: got a {type(value).__name__}; expected a dict")
    allowed = set(allowed)
    unknown = sorted(str(k) for k in value if k not in allowed)
    if unknown:
        raise ValueError(
            f"{where}, field '{unknown[0]}': unknown; expected only {sorted(allowed)}"
        )
    missing = [k for k in required if k not in value]
    if missing:
        raise ValueError(f"{where}, field '{missing[0]}': missing; expected it present")
    return dict(value)


def count(value, where: str, low: int = 1, high: int = MAX_FEATURES) -> int:
    """An integer in ``[low, high]``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral | np.integer):
        raise ValueError(f"{where}: got {value!r}; expected an integer")
    if not low <= int(value) <= high:
        raise ValueError(f"{where}: got {value!r}; expected an integer in [{low}, {high}]")
    return int(value)


def number(value, where: str, low: float = 0.0, high: float = np.inf) -> float:
    """A finite real number in ``[low, high]``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, Real | np.floating):
        raise ValueError(f"{where}: got {value!r}; expected a number")
    v = float(value)
    if not (np.isfinite(v) and low <= v <= high):
        raise ValueError(f"{where}: got {value!r}; expected a finite number in [{low}, {high}]")
    return v


def number_map(value, where: str, low: float = 0.0, high: float = np.inf) -> dict[str, float]:
    """A dict of str to :func:`number`."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}: got a {type(value).__name__}; expected a dict")
    return {str(k): number(v, f"{where}['{k}']", low, high) for k, v in value.items()}


def array(value, where: str, shape: tuple[int, ...], positive: bool = False) -> np.ndarray:
    """A finite float array of exactly ``shape`` (all entries > 0 with ``positive``)."""
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
        raise ValueError(
            f"{where}: got a {type(value).__name__}; expected a numeric array of shape {shape}"
        )
    if value.shape != shape:
        raise ValueError(f"{where}: got shape {value.shape}; expected {shape}")
    out = value.astype(np.float64)
    if not np.isfinite(out).all() or (positive and not (out > 0).all()):
        kind = "positive finite" if positive else "finite"
        raise ValueError(f"{where}: holds values that are not {kind}; expected {kind} numbers")
    return out


def layer_weights(value, where: str, sizes: list[int]) -> dict[str, np.ndarray]:
    """A ``relu_stack`` state dict for layer ``sizes``: every key present, every shape
    checked (before any layer is built: sizes in a file are no allocation request)."""
    want = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        want[f"layers.{2 * i}.weight"], want[f"layers.{2 * i}.bias"] = (b, a), (b,)
    weights = fields(value, where, want, want)
    return {k: array(v, f"{where}, field '{k}'", want[k]) for k, v in weights.items()}


def machine_threads(params: dict) -> dict:
    """``params`` with ``n_threads`` at most this machine's cores: a model file's thread
    count is a setting of the machine it was written on, and 100,000 threads are no model.

    Examples
    --------
    >>> import os
    >>> from valid_sklearn._schema import machine_threads
    >>> machine_threads({"n_threads": 10**5})["n_threads"] == (os.cpu_count() or 1)
    True
    """
    import os

    n = params.get("n_threads")
    if isinstance(n, (int, np.integer)) and not isinstance(n, bool):
        params = {**params, "n_threads": min(int(n), os.cpu_count() or 1)} if n > 1 else params
    return params
