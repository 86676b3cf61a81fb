"""The detection table: one pandas schema for ground truth, LiDAR and camera boxes.

Every reader returns this schema and every estimator accepts it, so the checks live here once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from numbers import Integral

import numpy as np
import pandas as pd

__all__ = [
    "COLUMNS",
    "NUMERIC_COLUMNS",
    "BOX_2D",
    "BOX_3D",
    "KITTI_CLASSES",
    "KittiFormatError",
    "ValidSklearnWarning",
    "canonical_names",
    "canonical_types",
    "check_numbers",
    "check_stack",
    "empty_table",
    "frame_id",
    "is_frame_id",
    "known_frames",
    "validate_table",
]

#: Column order of every box table; KITTI-native names, dimensions in KITTI's h, w, l order.
COLUMNS: tuple[str, ...] = (
    "frame",
    "type",
    "truncated",
    "occluded",
    "alpha",
    "x1",
    "y1",
    "x2",
    "y2",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "ry",
    "score",
)
NUMERIC_COLUMNS: tuple[str, ...] = COLUMNS[2:]
BOX_2D: tuple[str, ...] = ("x1", "y1", "x2", "y2")
DIMENSIONS: tuple[str, ...] = ("h", "w", "l")
#: 3D box columns in KITTI's file order, the row layout of :mod:`valid_sklearn.geometry`.
BOX_3D: tuple[str, ...] = ("h", "w", "l", "x", "y", "z", "ry")
#: The rows of the stack :func:`check_stack` reduces, with the score and without: the box's
#: low corner (and the score), its high corner (and the score again), the sizes, then the
#: other fields; ``(x1, y1, score, x2, y2, score, h, w, l, ...)``, so that one comparison
#: of two slices checks both sides and the score.
STACK_ROWS = {
    with_score: (*BOX_2D[:2], *score, *BOX_2D[2:], *score, *DIMENSIONS)
    + tuple(c for c in NUMERIC_COLUMNS if c not in (*BOX_2D, *DIMENSIONS, "score"))
    for with_score, score in ((False, ()), (True, ("score",)))
}


#: KITTI's class names. Names are matched as the devkit matches them (``strcasecmp``): a
#: table's ``type`` that equals one of these but for case is spelled this way on input, so
#: 'car' and 'CAR' are 'Car' everywhere (evaluation, labels, features). Other names are kept
#: as given and matched exactly.
KITTI_CLASSES: tuple[str, ...] = (
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "Tram",
    "Misc",
    "DontCare",
)
_CANONICAL = {c.lower(): c for c in KITTI_CLASSES}


def canonical_types(types: pd.Series) -> pd.Series:
    """``types`` with KITTI class names in their canonical spelling (see
    :data:`KITTI_CLASSES`), one look-up per distinct name.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.tables import canonical_types
    >>> canonical_types(pd.Series(["car", "PEDESTRIAN", "Car", "bus"])).tolist()
    ['Car', 'Pedestrian', 'Car', 'bus']
    """
    names = pd.unique(types)
    mapping = {n: _CANONICAL.get(str(n).lower(), n) for n in names}
    if all(k == v for k, v in mapping.items()):
        return types
    return types.map(mapping)


#: Up to this many names (one frame's boxes) are spelled one by one instead of per distinct
#: name.
_FEW = 256


def canonical_names(names: np.ndarray) -> np.ndarray:
    """:func:`canonical_types` of a numpy array of class names (a str array back).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.tables import canonical_names
    >>> canonical_names(np.array(["car", "Car", "bus"])).tolist()
    ['Car', 'Car', 'bus']
    """
    names = np.asarray(names, dtype=str)
    if len(names) <= _FEW:  # a frame's boxes: a look-up per name beats sorting them
        given = names.tolist()
        spelled = [_CANONICAL.get(n.lower(), n) for n in given]
        return names if spelled == given else np.array(spelled, dtype=str)
    distinct, row = np.unique(names, return_inverse=True)
    spelled = np.array([_CANONICAL.get(n.lower(), n) for n in distinct], dtype=str)
    if (spelled == distinct).all():
        return names
    return spelled[row.reshape(-1)]


class KittiFormatError(ValueError):
    """Input that does not follow the KITTI formats or the box-table schema.

    The message names where (file and line, or table column and row), the field, what was
    found and what was expected.
    """


class ValidSklearnWarning(UserWarning):
    """Input that is valid but probably not what was meant (filter it by this class)."""


def format_problem(where: str, field: str, got: object, expected: str) -> str:
    """The one error wording used by readers and table checks."""
    if isinstance(got, np.generic):
        got = got.item()
    return f"{where}, field '{field}': got {got!r}; expected {expected}"


def frame_id(value) -> str:
    """A KITTI frame id in its six-digit spelling (``7``, ``'7'`` and ``'000007'`` alike).

    Examples
    --------
    >>> from valid_sklearn.tables import frame_id
    >>> frame_id(7), frame_id("000123"), frame_id("left_0001")
    ('000007', '000123', 'left_0001')
    """
    if isinstance(value, Integral) and not isinstance(value, bool) and value >= 0:
        return f"{int(value):06d}"
    text = str(value)
    return text.zfill(6) if text.isdigit() and len(text) < 6 else text


def is_frame_id(frames) -> np.ndarray:
    """Whether each id is spelled as KITTI spells a frame in its files: six digits.

    Examples
    --------
    >>> from valid_sklearn.tables import is_frame_id
    >>> is_frame_id(["000007", "7", "left_0001"]).tolist()
    [True, False, False]
    """
    if isinstance(frames, str):  # a stray huge token is never copied
        return np.bool_(len(frames) == 6 and frames.isdigit())
    frames = np.asarray(frames, dtype=str)
    return np.char.isdigit(frames) & (np.char.str_len(frames) == 6)


def empty_table(frames: Iterable[str] = ()) -> pd.DataFrame:
    """A box table with no rows that still knows its frames.

    Parameters
    ----------
    frames : iterable of str, default=()
        Frame ids the table covers (kept as the categories of ``frame``).

    Returns
    -------
    table : DataFrame
        Columns :data:`COLUMNS`, zero rows.

    Examples
    --------
    >>> from valid_sklearn.tables import empty_table, known_frames
    >>> t = empty_table(["000001", "000002"])
    >>> len(t), known_frames(t)
    (0, ['000001', '000002'])
    """
    frames = sorted(set(frames))
    data = {c: np.empty(0, dtype=np.float64) for c in NUMERIC_COLUMNS}
    table = pd.DataFrame(
        {
            "frame": pd.Categorical([], categories=frames),
            "type": pd.Series([], dtype=object),
            **data,
        }
    )
    return table[list(COLUMNS)]


def known_frames(table: pd.DataFrame, with_rows: bool = False) -> list[str]:
    """Frame ids a table covers, including frames that hold no box.

    A categorical ``frame`` column (what the readers return) remembers frames whose file was
    empty; a plain string column only knows the frames it has rows for.

    Parameters
    ----------
    table : DataFrame
        A box table.
    with_rows : bool, default=False
        Only the frames that hold a box.

    Returns
    -------
    frames : list of str
        Sorted frame ids.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.tables import known_frames
    >>> known_frames(pd.DataFrame({"frame": ["000007", "000003", "000007"]}))
    ['000003', '000007']
    >>> read = pd.DataFrame({"frame": pd.Categorical(["000003"], ["000003", "000009"])})
    >>> known_frames(read), known_frames(read, with_rows=True)
    (['000003', '000009'], ['000003'])
    """
    col = table["frame"]
    if isinstance(col.dtype, pd.CategoricalDtype):
        cats = (
            col.cat.remove_unused_categories().cat.categories if with_rows else col.cat.categories
        )
        return sorted(map(str, cats))
    return sorted(map(str, pd.unique(col)))


def validate_table(
    table: pd.DataFrame,
    *,
    require_score: bool = False,
    name: str = "table",
) -> pd.DataFrame:
    """Check a box table against the schema and return it with canonical dtypes.

    Parameters
    ----------
    table : DataFrame
        Box table with at least the columns in :data:`COLUMNS`; extra columns are kept.
    require_score : bool, default=False
        Detections need a finite ``score``; ground truth carries NaN there.
    name : str, default="table"
        How error messages call this table.

    Returns
    -------
    table : DataFrame
        A copy: ``frame`` categorical of six-digit strings, ``type`` strings, numeric columns
        float64, row order and index unchanged.

    Raises
    ------
    KittiFormatError
        Naming the column and row of the first offending value and what was expected: a
        missing column, a frame id that is not six digits, a non-numeric or non-finite 2D box,
        ``x2 < x1`` or ``y2 < y1``, a negative size, a missing score where one is required.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.tables import KittiFormatError, validate_table
    >>> bad = pd.DataFrame({"frame": ["000001"], "type": ["Car"], "x1": [10.0], "y1": [0.0],
    ...                     "x2": [5.0], "y2": [8.0]})
    >>> try:
    ...     validate_table(bad, name="dets")
    ... except KittiFormatError as err:
    ...     print(err)
    dets row 0 (index 0), field 'x2': got 5.0; expected x2 >= x1 (10.0)
    """
    if not isinstance(table, pd.DataFrame):
        raise KittiFormatError(
            f"{name}: got {type(table).__name__}; expected a pandas DataFrame with columns "
            f"{', '.join(COLUMNS)}"
        )
    return check_rows(
        table,
        require_score=require_score,
        name=name,
        where=lambda pos: f"{name} row {pos} (index {table.index[pos]!r})",
    )


def check_numbers(
    columns: Mapping[str, np.ndarray], where: Callable[[int], str], require_score: bool
) -> None:
    """The schema's checks of the numeric columns (float64 arrays, one per name of
    :data:`NUMERIC_COLUMNS`), shared by tables and the per-frame path.

    Raises
    ------
    KittiFormatError
        At the first offending value, naming ``where(row)`` and the field: an infinity
        anywhere, a box coordinate that is not finite, ``x2 < x1`` or ``y2 < y1``, a
        negative size, a score that is not finite (with ``require_score``).
    """
    rows = STACK_ROWS[bool(require_score)]
    stack = np.array([columns[c] for c in rows], dtype=np.float64)
    check_stack(stack, columns, where, require_score)


def check_stack(
    values: np.ndarray,
    columns: Mapping[str, np.ndarray],
    where: Callable[[int], str],
    require_score: bool,
) -> None:
    """:func:`check_numbers` of the columns stacked by the rows of
    :data:`STACK_ROWS` (``values``; ``columns`` the same arrays by name, for the error)."""
    k = 3 if require_score else 2
    # four reductions (a frame pays them per table) and no copy of the stack: no infinity
    # anywhere (NaN marks a placeholder); the high corner at or above the low one (a NaN
    # fails) and the score at or above itself (fails for NaN only); no size below 0
    if not (
        np.fmax.reduce(values, axis=None, initial=-np.inf) < np.inf
        and np.fmin.reduce(values, axis=None, initial=np.inf) > -np.inf
        and np.logical_and.reduce(np.greater_equal(values[k : 2 * k], values[:k]), axis=None)
        and not np.fmin.reduce(values[2 * k : 2 * k + 3], axis=None, initial=np.inf) < 0
    ):
        _raise_first(columns, where)


def _raise_first(columns, where) -> None:
    """:func:`check_numbers`'s error: the first offending row, then the first field of that
    row, as a reader meets them; the fields before the score."""
    fields = [c for c in NUMERIC_COLUMNS if c != "score"]
    for cols, bad, expected in (
        (fields, np.isinf, "a finite number or NaN"),  # NaN marks a placeholder
        (BOX_2D, lambda v: ~np.isfinite(v), "a finite pixel coordinate"),
    ):
        hit = _first_offence(columns, cols, bad)
        if hit is not None:
            pos, col = hit
            raise KittiFormatError(format_problem(where(pos), col, columns[col][pos], expected))
    for lo, hi in (("x1", "x2"), ("y1", "y2")):
        inverted = columns[hi] < columns[lo]
        if inverted.any():
            pos = int(np.flatnonzero(inverted)[0])
            expected = f"{hi} >= {lo} ({columns[lo][pos]})"
            raise KittiFormatError(format_problem(where(pos), hi, columns[hi][pos], expected))
    hit = _first_offence(columns, DIMENSIONS, lambda v: v < 0)
    if hit is not None:
        pos, col = hit
        raise KittiFormatError(format_problem(where(pos), col, columns[col][pos],
                                              "a size >= 0 m or NaN"))  # fmt: skip
    score = columns["score"]
    pos = int(np.flatnonzero(~np.isfinite(score))[0])
    raise KittiFormatError(
        format_problem(where(pos), "score", score[pos], "a finite detection score")
    )


def _first_offence(columns, names, bad) -> tuple[int, str] | None:
    """The first (row, column name) where ``bad`` holds, row by row."""
    flags = np.column_stack([bad(columns[c]) for c in names])
    if not flags.any():
        return None
    pos, j = (int(v[0]) for v in np.nonzero(flags))
    return pos, names[j]


def check_rows(
    table: pd.DataFrame,
    *,
    require_score: bool,
    name: str,
    where: Callable[[int], str],
) -> pd.DataFrame:
    """:func:`validate_table` with the row description supplied by the caller.

    Readers pass ``where`` so that errors name the file and line instead of the row.
    """
    required = ["frame", "type", *BOX_2D] + (["score"] if require_score else [])
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise KittiFormatError(
            f"{name}: missing column(s) {', '.join(map(repr, missing))}; expected the box-table "
            f"columns {', '.join(COLUMNS)}"
        )
    out = table.copy(deep=False)  # columns are replaced, never written into
    for col in NUMERIC_COLUMNS:
        if col not in out.columns:
            out[col] = np.nan
            continue
        if out[col].dtype == np.float64:
            continue  # already numbers
        if out[col].dtype.kind in "bc":  # True is no score, 1+2j no size
            raise KittiFormatError(
                format_problem(where(0), col, out[col].iloc[0], "a real number")
            )
        values = pd.to_numeric(out[col], errors="coerce")
        bad = values.isna().to_numpy() & out[col].notna().to_numpy()
        if bad.any():
            pos = int(np.flatnonzero(bad)[0])
            raise KittiFormatError(format_problem(where(pos), col, out[col].iloc[pos], "a number"))
        out[col] = values.astype(np.float64)

    col = out["frame"]
    if isinstance(col.dtype, pd.CategoricalDtype):
        cats = np.asarray(col.cat.categories.astype(str), dtype=str)
        frame = pd.Categorical.from_codes(col.cat.codes.to_numpy(), categories=cats)
    else:
        values = col.astype(str).to_numpy(dtype=str)
        cats = np.unique(values)
        frame = pd.Categorical(values, categories=cats)
    ok = is_frame_id(cats)
    if not ok.all():
        bad_id = str(cats[~ok][0])
        rows = np.flatnonzero(np.asarray(frame.astype(str)) == bad_id)
        where = where(int(rows[0])) if rows.size else f"{name} frame list"
        raise KittiFormatError(format_problem(where, "frame", bad_id, "a six-digit frame id"))
    out["frame"] = frame
    out["type"] = out["type"].astype(object)
    if out["type"].isna().any():
        pos = int(np.flatnonzero(out["type"].isna().to_numpy())[0])
        raise KittiFormatError(format_problem(where(pos), "type", None, "a class name"))
    out["type"] = canonical_types(out["type"])
    check_numbers({c: out[c].to_numpy() for c in NUMERIC_COLUMNS}, where, require_score)
    ordered = list(COLUMNS) + [c for c in out.columns if c not in COLUMNS]
    return out[ordered]
