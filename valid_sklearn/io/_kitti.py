"""KITTI label and result files, one-list 2D detections and image sizes; the KITTI writer.

Each reader takes a folder of ``NNNNNN.txt`` files, a ``.zip`` or a ``.tar.gz`` holding one,
and returns the schema of :mod:`valid_sklearn.tables`. Every file is read in one pass: the
files of all frames are joined into one buffer, checked with numpy and parsed once by pandas,
so the cost does not grow with a Python loop per line.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ..image_sizes import MAX_IMAGE_SIDE, bad_sides, side_rule
from ..tables import (
    COLUMNS,
    NUMERIC_COLUMNS,
    KittiFormatError,
    empty_table,
    format_problem,
    is_frame_id,
    known_frames,
    validate_table,
)
from ._text import (
    _LABEL_COLUMNS,
    PLACEHOLDERS,
    PathLike,
    _Buffer,
    _check_frame_ids,
    _finish,
    _frame_set,
    _open_text,
    _read_per_frame,
    read_frame_list,
)

__all__ = [
    "DEFAULT_CLASS_MAP",
    "KittiFormatError",
    "MAX_IMAGE_SIDE",
    "read_frame_list",
    "read_frame_list_detections",
    "read_image_sizes",
    "read_kitti_detections",
    "read_kitti_labels",
    "write_kitti_detections",
]

DEFAULT_CLASS_MAP: dict[int, str] = {1: "Pedestrian", 2: "Car", 3: "Cyclist"}
#: No camera image is wider or taller than this (pixels); a larger size is a broken file.


# --------------------------------------------------------------------------- public readers
def read_kitti_labels(
    path: PathLike, frames: Iterable[str] | PathLike | None = None
) -> pd.DataFrame:
    """Read KITTI ground truth (15-column ``label_2`` files).

    Parameters
    ----------
    path : str or path-like
        A folder of ``NNNNNN.txt`` label files, or a ``.zip`` / ``.tar.gz`` holding them.
    frames : iterable of str or path-like, default=None
        Frame ids to read (or a split file such as ``val.txt``); every one must have a file.
        ``None`` reads every frame found.

    Returns
    -------
    table : DataFrame
        The box-table schema, one row per label line in file order; ``DontCare``, ``Van``,
        ``Person_sitting`` and the other classes are kept; placeholders become NaN, except
        ``alpha``, which the devkit uses as written (-10 included), and ``score`` is NaN.

    Raises
    ------
    KittiFormatError
        For a missing path or requested frame, a line without 15 fields, a non-number, or a
        box that breaks the schema; the message names file, line and field.

    See Also
    --------
    read_kitti_detections : The 16-column result files.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_kitti_labels
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "000001.txt").write_text(
    ...     "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\\n")
    >>> read_kitti_labels(d)[["frame", "type", "x1", "h", "w", "l"]]
      frame type      x1     h     w     l
    0  000001  Car  387.63  1.67  1.87  3.69
    """
    # the devkit compares ground-truth alpha as written, -10 included
    return _read_per_frame(path, frames, _LABEL_COLUMNS, require_score=False, literal=("alpha",))


def read_kitti_detections(
    path: PathLike, frames: Iterable[str] | PathLike | None = None
) -> pd.DataFrame:
    """Read KITTI detection results (16-column files, score last).

    Parameters
    ----------
    path : str or path-like
        A folder of ``NNNNNN.txt`` result files, or a ``.zip`` / ``.tar.gz`` holding them.
    frames : iterable of str or path-like, default=None
        Frame ids to read (or a split file); each must have a file, which may be empty.

    Returns
    -------
    table : DataFrame
        The box-table schema. The placeholders -1 (truncation, occlusion, sizes), -1000
        (location) and -10 (alpha, rotation) become NaN, so camera-only 2D detections carry
        NaN 3D fields. Frames whose file is empty stay known as categories of ``frame``.

    Raises
    ------
    KittiFormatError
        As :func:`read_kitti_labels`, for 16 fields; also a non-finite score.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_kitti_detections
    >>> from valid_sklearn.tables import known_frames
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "000001.txt").write_text(
    ...     "Car -1 -1 -10 599 156 629 189 -1 -1 -1 -1000 -1000 -1000 -10 0.949\\n\\n")
    >>> _ = (d / "000002.txt").write_text("")
    >>> det = read_kitti_detections(d)
    >>> det[["frame", "x1", "h", "z", "score"]]
        frame     x1   h   z  score
    0  000001  599.0 NaN NaN  0.949
    >>> known_frames(det)
    ['000001', '000002']
    """
    return _read_per_frame(path, frames, COLUMNS[1:], require_score=True)


def read_frame_list_detections(
    path: PathLike,
    class_map: Mapping[int, str] | None = None,
    frames: Iterable[str] | PathLike | None = None,
) -> pd.DataFrame:
    """Read 2D detections kept as one list, ``image_path cls score x1 y1 x2 y2`` a line.

    This is the format of the Frustum-PointNets 2D detections (plain text or gzip).

    Parameters
    ----------
    path : str or path-like
        The list file, plain or ``.gz``.
    class_map : mapping of int to str, default=None
        Class id -> class name; ``None`` means ``{1: 'Pedestrian', 2: 'Car', 3: 'Cyclist'}``.
    frames : iterable of str or path-like, default=None
        The frames the list covers, including frames it holds no line for; lines of other
        frames are left out on purpose. ``None``: the frames that appear in the file.

    Returns
    -------
    table : DataFrame
        The box-table schema with NaN 3D fields, alpha, truncation and occlusion.

    Raises
    ------
    KittiFormatError
        For a line without 7 fields, a non-number, an image name that is not ``NNNNNN.*``,
        a class id not in ``class_map``, or a box that breaks the schema.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_frame_list_detections
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "rgb_detection_val.txt"
    >>> _ = f.write_text("image_2/000001.png 2 0.998 389 181 424 202\\n"
    ...                  "image_2/000001.png 3 0.742 677 165 689 191\\n")
    >>> read_frame_list_detections(f)[["frame", "type", "score", "x1", "y2"]]
        frame     type  score     x1     y2
    0  000001      Car  0.998  389.0  202.0
    1  000001  Cyclist  0.742  677.0  191.0
    """
    class_map = dict(DEFAULT_CLASS_MAP if class_map is None else class_map)
    names = ("image", "cls", "score", "x1", "y1", "x2", "y2")
    buffer = _Buffer([_open_text(path)], [str(path)])
    buffer.check_fields([len(names)], names)
    if len(buffer.row_blob) == 0:  # no detection: valid only when the frames are known
        wanted = _frame_set(frames)
        if wanted is None:
            raise KittiFormatError(
                f"{path}: holds no detection line; expected 'image_path class score x1 y1 x2 "
                "y2' lines (or pass the frames it covers: it then reads as no detections)"
            )
        return empty_table(wanted)
    raw = buffer.parse(names, names[1:])
    image = raw.pop("image").to_numpy(dtype=str)
    frame = np.char.rpartition(np.char.rpartition(image, "/")[:, 2], ".")[:, 0]
    bad = ~is_frame_id(frame)
    if bad.any():
        pos = int(np.flatnonzero(bad)[0])
        raise KittiFormatError(
            format_problem(
                buffer.where(pos), "image_path", image[pos], "an image named NNNNNN.png"
            )
        )
    cls = raw.pop("cls").to_numpy()
    ids = np.array(sorted(class_map), dtype=float)
    known = np.isin(cls, ids)
    if not known.all():
        pos = int(np.flatnonzero(~known)[0])
        raise KittiFormatError(
            format_problem(
                buffer.where(pos), "cls", cls[pos], f"a class id in {sorted(class_map)}"
            )
        )
    names_by_id = np.array([class_map[int(i)] for i in ids], dtype=object)
    table = pd.DataFrame({"type": names_by_id[np.searchsorted(ids, cls)]})
    for col in NUMERIC_COLUMNS:
        table[col] = raw[col].to_numpy() if col in raw else np.nan
    wanted = _frame_set(frames)
    if wanted is None:
        wanted = sorted(set(frame))
    else:
        keep = np.isin(frame, wanted)
        table, frame = table[keep].reset_index(drop=True), frame[keep]
        buffer.row_line = buffer.row_line[keep]
        buffer.row_blob = buffer.row_blob[keep]
    return _finish(table, frame, wanted, buffer, require_score=True, name=str(path))


def read_image_sizes(path: PathLike) -> pd.DataFrame:
    """Read ``frame width height`` lines (image size in pixels per frame).

    Parameters
    ----------
    path : str or path-like
        Text file, plain or ``.gz``.

    Returns
    -------
    sizes : DataFrame
        Columns ``frame`` (str), ``width``, ``height`` (int64), one row per line.

    Raises
    ------
    KittiFormatError
        For a line without 3 fields, a frame id that is not six digits, a size that is not a
        positive integer, or a frame listed twice.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_image_sizes
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "image_sizes.txt"
    >>> _ = f.write_text("000000 1224 370\\n000001 1242 375\\n")
    >>> read_image_sizes(f)
        frame  width  height
    0  000000   1224     370
    1  000001   1242     375
    """
    names = ("frame", "width", "height")
    buffer = _Buffer([_open_text(path)], [str(path)])
    buffer.check_fields([3], names)
    table = buffer.parse(names, names[1:])
    frame = table["frame"].to_numpy(dtype=str)
    bad = ~is_frame_id(frame)
    if bad.any():
        pos = int(np.flatnonzero(bad)[0])
        raise KittiFormatError(
            format_problem(buffer.where(pos), "frame", frame[pos], "a six-digit frame id")
        )
    for col in names[1:]:
        v = table[col].to_numpy()
        bad = bad_sides(v)
        if bad.any():
            pos = int(np.flatnonzero(bad)[0])
            raise KittiFormatError(format_problem(buffer.where(pos), col, v[pos], side_rule()))
        table[col] = v.astype(np.int64)
    dup = pd.Series(frame).duplicated().to_numpy()
    if dup.any():
        pos = int(np.flatnonzero(dup)[0])
        raise KittiFormatError(
            format_problem(buffer.where(pos), "frame", frame[pos], "each frame listed once")
        )
    table["frame"] = frame.astype(object)
    return table


# --------------------------------------------------------------------------- writer
def kitti_lines(table: pd.DataFrame) -> np.ndarray:
    """Every row of a validated box table as its KITTI result line (newline included):
    NaN fields as KITTI's placeholders, floats with full precision.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.io._kitti import kitti_lines
    >>> from valid_sklearn.tables import validate_table
    >>> det = validate_table(pd.DataFrame({"frame": ["000003"], "type": ["Car"], "x1": [1.5],
    ...                                    "y1": [2.0], "x2": [30.25], "y2": [40.0],
    ...                                    "score": [0.9]}))
    >>> kitti_lines(det)[0].split()[4:8]
    ['1.5', '2.0', '30.25', '40.0']
    """
    body = table[list(COLUMNS[1:])].copy()
    for col, value in PLACEHOLDERS.items():
        body[col] = body[col].fillna(value)
    text = body.to_csv(sep=" ", header=False, index=False, lineterminator="\n")
    return np.array(text.splitlines(keepends=True), dtype=object)


def frame_lines(types: np.ndarray, columns: dict) -> str:
    """One frame's KITTI result text from numeric columns (``truncated`` to ``score``, in the
    table's order): what :func:`kitti_lines` writes, without a DataFrame, for a frame's few
    boxes (numbers in Python's shortest round-trip spelling, as pandas writes them).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.io._kitti import frame_lines
    >>> from valid_sklearn.tables import COLUMNS
    >>> cols = {c: np.array([np.nan]) for c in COLUMNS[2:]}
    >>> cols.update(x1=np.array([1.5]), y1=np.array([2.0]), x2=np.array([30.25]),
    ...             y2=np.array([40.0]), score=np.array([0.9]))
    >>> print(frame_lines(np.array(["Car"]), cols), end="")
    Car -1.0 -1.0 -10.0 1.5 2.0 30.25 40.0 -1.0 -1.0 -1.0 -1000.0 -1000.0 -1000.0 -10.0 0.9
    """
    fields = [types.tolist()]
    for col, values in columns.items():
        text = values.astype(str)
        if values.dtype.kind == "f":  # NaN: KITTI's placeholder, or blank as pandas leaves it
            text[np.isnan(values)] = str(PLACEHOLDERS.get(col, ""))
        fields.append(text.tolist())
    return "".join(" ".join(row) + "\n" for row in zip(*fields))


def write_kitti_detections(
    table: pd.DataFrame,
    folder: PathLike,
    frames: Iterable[str] | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write a box table as KITTI result files, one ``NNNNNN.txt`` per frame.

    NaN fields are written as KITTI's placeholders, floats with full precision, so
    ``read_kitti_detections(folder)`` gives the table back and the official devkit reads it.
    The files are written into a temporary folder beside ``folder`` and renamed into place
    when all are complete: interrupted, nothing changes.

    Parameters
    ----------
    table : DataFrame
        Detections in the box-table schema (a finite ``score`` on every row, class names
        without white space).
    folder : str or path-like
        A new or empty folder (created), or any folder with ``overwrite``.
    frames : iterable of str, default=None
        Frames to write; those without boxes get an empty file. ``None``: every frame the
        table knows (see :func:`~valid_sklearn.tables.known_frames`).
    overwrite : bool, default=False
        Replace a non-empty ``folder`` as a whole (stale files do not survive).

    Returns
    -------
    paths : list of Path
        The files written, in frame order.

    Raises
    ------
    KittiFormatError
        For a frame id that is not six digits, a class name with white space or a box of a
        frame not among ``frames``; checked before anything is written.
    FileExistsError
        For a non-empty ``folder`` without ``overwrite``, or a symbolic link.

    Examples
    --------
    >>> import tempfile
    >>> import pandas as pd
    >>> from valid_sklearn.io import read_kitti_detections, write_kitti_detections
    >>> det = pd.DataFrame({"frame": ["000003"], "type": ["Car"], "x1": [1.5], "y1": [2.0],
    ...                     "x2": [30.25], "y2": [40.0], "score": [0.9]})
    >>> folder = tempfile.mkdtemp()
    >>> [p.name for p in write_kitti_detections(det, folder, frames=["000003", "000004"])]
    ['000003.txt', '000004.txt']
    >>> read_kitti_detections(folder)[["frame", "x1", "x2", "score"]]
        frame   x1     x2  score
    0  000003  1.5  30.25    0.9
    """
    from .._atomic import atomic_folder

    table = validate_table(table, require_score=True, name="detections")
    frames = _check_frame_ids(known_frames(table) if frames is None else frames, "frames")
    spaced = table["type"].astype(str).str.contains(r"\s|^$", regex=True).to_numpy()
    if spaced.any():
        pos = int(np.flatnonzero(spaced)[0])
        raise KittiFormatError(
            format_problem(
                f"detections row {pos} (index {table.index[pos]!r})",
                "type",
                table["type"].iloc[pos],
                "a class name without white space (KITTI files are space-separated)",
            )
        )
    outside = set(map(str, pd.unique(table["frame"].astype(str)))) - set(frames)
    if outside:
        raise KittiFormatError(
            f"detections: frame {sorted(outside)[0]} has boxes but is not "
            "among the frames to write; expected every box to be written"
        )
    lines = kitti_lines(table)
    folder = Path(folder)
    row_frames = table["frame"].astype(str).to_numpy()
    order = np.argsort(row_frames, kind="stable")
    starts = np.searchsorted(row_frames[order], frames, side="left")
    ends = np.searchsorted(row_frames[order], frames, side="right")
    with atomic_folder(folder, overwrite=overwrite) as tmp:
        for frame, a, b in zip(frames, starts, ends):
            with open(tmp / f"{frame}.txt", "x") as f:  # a fresh folder: nothing to follow
                f.write("".join(lines[order[a:b]]))
    return [folder / f"{frame}.txt" for frame in frames]
