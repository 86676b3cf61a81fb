"""YOLO text results: one file per frame, ``class cx cy w h conf`` normalised by image size."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..image_sizes import image_size_table
from ..tables import COLUMNS, KittiFormatError, format_problem
from ._text import _finish, _frame_files

__all__ = ["read_yolo_detections"]

_NAMES = ("cls", "cx", "cy", "w", "h", "score")


def read_yolo_detections(
    path, image_sizes: pd.DataFrame, class_map: Mapping[int, str], frames=None
) -> pd.DataFrame:
    """Read YOLO detection results (``--save-txt --save-conf``) as a 2D box table.

    Parameters
    ----------
    path : str or path-like
        A folder of ``NNNNNN.txt`` files (or a ``.zip`` / ``.tar.gz``), one line
        ``class cx cy w h conf`` per box, coordinates as fractions of the image size.
    image_sizes : DataFrame
        ``frame, width, height`` (:func:`~valid_sklearn.io.read_image_sizes`).
    class_map : mapping of int to str
        YOLO class id -> class name, e.g. ``{0: "Pedestrian", 1: "Cyclist", 2: "Car"}``.
    frames : iterable of str, default=None
        Frames to read; each must have a file (which may be empty).

    Returns
    -------
    table : DataFrame
        The box-table schema in pixels, NaN 3D fields.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import pandas as pd
    >>> from valid_sklearn.io import read_yolo_detections
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "000001.txt").write_text("2 0.5 0.5 0.1 0.2 0.87\\n")
    >>> sizes = pd.DataFrame({"frame": ["000001"], "width": [1000], "height": [400]})
    >>> read_yolo_detections(d, sizes, {2: "Car"})[["frame", "type", "x1", "y1", "x2", "y2"]]
        frame type     x1     y1     x2     y2
    0  000001  Car  450.0  160.0  550.0  240.0
    """
    order, buffer = _frame_files(path, frames)
    buffer.check_fields([6], _NAMES)
    raw = buffer.parse(_NAMES, _NAMES)
    row_frames = np.asarray(order, dtype=object)[buffer.row_blob]
    sizes = image_size_table(image_sizes)
    idx = sizes.index.get_indexer(row_frames)
    if (idx < 0).any():
        pos = int(np.flatnonzero(idx < 0)[0])
        raise KittiFormatError(
            format_problem(buffer.where(pos), "frame", row_frames[pos], "a frame in image_sizes")
        )
    cls = raw["cls"].to_numpy()
    known = np.isin(cls, list(class_map))
    if not known.all():
        pos = int(np.flatnonzero(~known)[0])
        raise KittiFormatError(
            format_problem(
                buffer.where(pos), "cls", cls[pos], f"a class id in {sorted(class_map)}"
            )
        )
    for col in ("cx", "cy", "w", "h"):
        v = raw[col].to_numpy()
        bad = ~(np.isfinite(v) & (v >= 0) & (v <= 1))
        if bad.any():
            pos = int(np.flatnonzero(bad)[0])
            raise KittiFormatError(
                format_problem(buffer.where(pos), col, v[pos], "a fraction of the image in [0, 1]")
            )
    w_img = sizes["width"].to_numpy(dtype=float)[idx]
    h_img = sizes["height"].to_numpy(dtype=float)[idx]
    cx, cy, w, h = (raw[c].to_numpy() for c in ("cx", "cy", "w", "h"))
    table = pd.DataFrame(
        {
            "type": np.array([class_map[int(c)] for c in cls], dtype=object),
            "x1": (cx - w / 2) * w_img,
            "y1": (cy - h / 2) * h_img,
            "x2": (cx + w / 2) * w_img,
            "y2": (cy + h / 2) * h_img,
            "score": raw["score"].to_numpy(),
        }
    )
    for col in COLUMNS[1:]:
        if col not in table:
            table[col] = np.nan
    table = table[list(COLUMNS[1:])]
    return _finish(table, row_frames, order, buffer, require_score=True, name=str(path))
