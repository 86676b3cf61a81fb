"""Image sizes: the width and height of every frame's image, one checked table indexed by
frame id (what normalises the VaLID features' boxes)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .tables import KittiFormatError

__all__ = ["MAX_IMAGE_SIDE", "bad_sides", "image_size_table", "side_rule"]

#: The largest image side, in pixels, any source of image sizes may give (a sizes file, a
#: folder's image headers, ``WIDTHxHEIGHT``, a record's or a call's ``image_size``): a
#: larger one is no camera's and would normalise every box to nearly 0.
MAX_IMAGE_SIDE = 1 << 20


def bad_sides(values) -> np.ndarray:
    """Where ``values`` are not a whole number of pixels in ``[1, MAX_IMAGE_SIDE]``.

    Examples
    --------
    >>> from valid_sklearn.image_sizes import bad_sides
    >>> bad_sides([1242, 0, 1e9, 375.5, float("nan")]).tolist()
    [False, True, True, True, True]
    """
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return ~(np.isfinite(v) & (v >= 1) & (v <= MAX_IMAGE_SIDE) & (v == np.round(v)))


def side_rule() -> str:
    """What :func:`bad_sides` expects, in the words of every refusal."""
    return f"a whole number of pixels in [1, {MAX_IMAGE_SIDE}]"


def image_size_table(image_sizes) -> pd.DataFrame:
    """Image sizes as a ``width, height`` table indexed by frame id, checked.

    Parameters
    ----------
    image_sizes : DataFrame or mapping
        ``frame, width, height`` columns (:func:`~valid_sklearn.io.read_image_sizes`), or
        ``{frame: (width, height)}``.

    Returns
    -------
    sizes : DataFrame
        Float ``width, height``, one row per frame.

    Raises
    ------
    KittiFormatError
        A missing column, a frame given twice, or a side that is not a whole number of
        pixels in ``[1, MAX_IMAGE_SIDE]``, naming the row and field.

    Examples
    --------
    >>> from valid_sklearn.image_sizes import image_size_table
    >>> image_size_table({"000001": (1242, 375)})
            width  height
    frame
    000001 1242.0   375.0
    """
    if isinstance(image_sizes, Mapping):
        items = list(image_sizes.items())
        bad = [k for k, v in items if np.ndim(v) != 1 or len(v) != 2]
        if bad:
            raise KittiFormatError(
                f"image_sizes[{bad[0]!r}]: got {image_sizes[bad[0]]!r}; expected a "
                "(width, height) pair"
            )
        image_sizes = pd.DataFrame(
            {
                "frame": [str(k) for k, _ in items],
                "width": [v[0] for _, v in items],
                "height": [v[1] for _, v in items],
            }
        )
    if not isinstance(image_sizes, pd.DataFrame):
        raise KittiFormatError(
            f"image_sizes: got a {type(image_sizes).__name__}; expected a DataFrame with "
            "columns frame, width, height"
        )
    missing = [c for c in ("frame", "width", "height") if c not in image_sizes.columns]
    if missing:
        raise KittiFormatError(
            f"image_sizes: missing column {missing[0]!r}; expected columns frame, width, height"
        )
    frames = image_sizes["frame"].astype(str)
    dup = frames.duplicated().to_numpy()
    if dup.any():
        pos = int(np.flatnonzero(dup)[0])
        raise KittiFormatError(
            f"image_sizes row {pos}, field 'frame': frame {frames.iloc[pos]!r} again; expected "
            "one size per frame"
        )
    out = image_sizes.set_index(frames.rename("frame"))[["width", "height"]]
    for col in ("width", "height"):
        values = pd.to_numeric(out[col], errors="coerce").to_numpy(dtype=float)
        bad = bad_sides(values)
        if bad.any():
            pos = int(np.flatnonzero(bad)[0])
            raise KittiFormatError(
                f"image_sizes row {pos} (frame {out.index[pos]!r}), field '{col}': got "
                f"{values[pos]:g}; expected {side_rule()}"
            )
    return out.astype(float)
