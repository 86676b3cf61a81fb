"""One frame's boxes as columns: in from a perception stack (a small DataFrame or a dict of
numpy arrays), checked as a detection table is; out with the rescored columns attached; and
detection tables replayed frame by frame as such columns."""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
import pandas as pd

from ._pandas_compat import column_arrays, column_numbers, frame_of
from .tables import (
    BOX_2D,
    NUMERIC_COLUMNS,
    STACK_ROWS,
    KittiFormatError,
    canonical_names,
    check_stack,
    frame_id,
)

__all__ = [
    "FRAME_COLUMNS",
    "attach_columns",
    "box_arrays",
    "frame_columns",
    "frame_id",
    "frame_record",
    "iter_frames",
    "json_columns",
]

_ABSENT = object()  # a column the table does not have (a column of None is refused)
_FLOAT64 = np.dtype(np.float64)
_ROWS = STACK_ROWS[True]  # the numeric columns as check_stack reads them (the score twice)
#: The columns a frame's box table must hold; the other numeric columns default to NaN,
#: as in a detection table.
REQUIRED = ("type", *BOX_2D, "score")
#: The columns :func:`iter_frames` hands over: what a detector emits per box.
FRAME_COLUMNS = ("type", "truncated", "occluded", "alpha", *BOX_2D, "h", "w", "l", "x", "y")
FRAME_COLUMNS += ("z", "ry", "score")


def iter_frames(lidar: pd.DataFrame, cameras=None, frames=None):
    """Replay detection tables frame by frame, as detectors emit them: one frame's LiDAR and
    camera boxes together, as dicts of numpy columns.

    Parameters
    ----------
    lidar : DataFrame
        LiDAR detection table.
    cameras : dict of str to DataFrame, default=None
        Camera detection tables.
    frames : list of str, default=None
        The frames, in order (those without boxes give empty columns); ``None``: every
        frame the LiDAR table knows.

    Yields
    ------
    frame : str
    lidar : dict of str to ndarray
        :data:`FRAME_COLUMNS` of the frame's LiDAR boxes, in table order.
    cameras : dict of str to dict of ndarray
        The same for every camera.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.frame_columns import iter_frames
    >>> data = load_kitti_val()
    >>> frame, boxes, cams = next(iter_frames(data.lidar["pointgnn"], data.cameras))
    >>> frame, len(boxes["score"]), sorted(cams), len(cams["yolo"]["score"])
    ('000001', 2, ['fpointnet', 'yolo'], 4)
    """
    from .tables import known_frames, validate_table

    lidar = validate_table(lidar, require_score=True, name="lidar")
    cameras = {
        n: validate_table(c, require_score=True, name=f"cameras[{n!r}]")
        for n, c in (cameras or {}).items()
    }
    frames = known_frames(lidar) if frames is None else [frame_id(f) for f in frames]
    split = {n: _by_frame(t, frames) for n, t in {"": lidar, **cameras}.items()}
    for k, frame in enumerate(frames):
        yield frame, split[""](k), {n: split[n](k) for n in cameras}


def _by_frame(table: pd.DataFrame, frames: list[str]):
    """``k -> the columns of frames[k]'s rows``, from one sort of the table."""
    own = table["frame"].astype(str).to_numpy()
    order = np.argsort(own, kind="stable")
    sorted_frames = own[order]
    starts = np.searchsorted(sorted_frames, frames, side="left")
    ends = np.searchsorted(sorted_frames, frames, side="right")
    cols = {c: table[c].to_numpy()[order] for c in FRAME_COLUMNS}
    cols["type"] = cols["type"].astype(str)
    return lambda k: {c: v[starts[k] : ends[k]] for c, v in cols.items()}


def frame_columns(table, frame: str, name: str) -> tuple[dict, np.ndarray]:
    """One frame's box table (DataFrame or mapping of columns) as float64 columns, checked
    as a detection table is, and its canonical class names."""
    get_or = None
    if isinstance(table, pd.DataFrame):
        get, has = column_numbers(table), table.columns.__contains__
    elif isinstance(table, Mapping):
        get, has = table.__getitem__, table.__contains__
        get_or = lambda c: table.get(c, _ABSENT)  # noqa: E731
    else:
        raise KittiFormatError(
            f"frame {frame}, {name}: got a {type(table).__name__}; expected a DataFrame or a "
            f"dict of columns ({', '.join(REQUIRED)})"
        )
    missing = [c for c in REQUIRED if not has(c)]
    if missing:
        raise KittiFormatError(
            f"frame {frame}, {name}: missing column(s) {', '.join(map(repr, missing))}; "
            f"expected the box-table columns {', '.join(REQUIRED)}"
        )
    types = np.asarray(get("type"))
    if types.ndim != 1:  # named before the numbers it would be measured against
        raise KittiFormatError(
            f"frame {frame}, {name}, field 'type': got {_short_repr(get('type'))}; expected "
            "a list of class names, one per box"
        )
    n = len(types)
    # a dict's column in one look-up (a frame pays this per table)
    lookup = (lambda c: get(c) if has(c) else _ABSENT) if get_or is None else get_or
    raws = [lookup(c) for c in _ROWS]
    absent, shape = False, (n,)
    for raw in raws:
        if raw is _ABSENT:
            absent = True
        elif not (type(raw) is np.ndarray and raw.dtype is _FLOAT64 and raw.shape == shape):
            raws = _converted(raws, table, get, frame, name, n)  # lists, ints, errors
            break
    else:  # what a stack hands over: float64 arrays, no conversion
        if absent:
            unknown = np.full(n, np.nan)
            raws = [unknown if raw is _ABSENT else raw for raw in raws]
    if types.dtype.kind not in "UO" and n:
        raise KittiFormatError(
            f"frame {frame}, {name}, field 'type': got {types!r}; expected one class name per box"
        )
    types = canonical_names(types.astype(str)) if n else np.zeros(0, dtype=str)
    stack = np.array(raws, dtype=np.float64)  # the one copy
    columns = dict(zip(_ROWS, stack))  # rows of the stack: each column a contiguous array
    check_stack(stack, columns, lambda pos: f"frame {frame}, {name} row {pos}", True)
    return columns, types


def _converted(raws: list, table, get, frame: str, name: str, n: int) -> list:
    """The columns of ``raws`` (by the rows of the stack) as float64 arrays, NaN where
    absent, or the first column's error (in the table's column order)."""
    out = dict(zip(_ROWS, raws))
    unknown = np.full(n, np.nan)
    for col in NUMERIC_COLUMNS:
        raw = out[col]
        if raw is _ABSENT:
            out[col] = unknown
            continue
        if type(raw) is np.ndarray and raw.dtype is _FLOAT64 and raw.shape == (n,):
            continue  # what a stack hands over: no conversion
        try:
            values = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            values = None
        if values is None or values.shape != (n,) or np.asarray(raw).dtype.kind in "bc":
            _names_agree(table, get, frame, name, n)
            raise KittiFormatError(_column_problem(frame, name, col, raw, n))
        out[col] = values
    return [out[c] for c in _ROWS]


def _names_agree(table, get, frame: str, name: str, n: int) -> None:
    """Before a column's error: a dict whose box columns agree among themselves and not with
    its class names is named by its names (a DataFrame's columns are of one length)."""
    if isinstance(table, pd.DataFrame):
        return
    boxes = {len(v) for v in (np.asarray(get(c)) for c in REQUIRED[1:]) if v.ndim == 1}
    if len(boxes) == 1 and n not in boxes:
        raise KittiFormatError(
            f"frame {frame}, {name}, field 'type': got {n} class names; expected "
            f"{boxes.pop()}, one per box of the other columns"
        )


def _short_repr(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _column_problem(frame: str, name: str, col: str, raw, n: int) -> str:
    values = np.asarray(raw)
    where = f"frame {frame}, {name}, field {col!r}"
    if values.ndim != 1 or (n >= 0 and len(values) != n):
        return (
            f"{where}: got {values.shape[0] if values.ndim else 'a scalar'} values; expected {n}"
        )
    if values.dtype.kind in "SUO":
        for pos, v in enumerate(values.tolist()):  # the error path only: find the culprit
            try:
                float(v)
            except (TypeError, ValueError):
                return (
                    f"frame {frame}, {name} row {pos}, field {col!r}: got {v!r}; expected a number"
                )
    return f"{where}: got {values.dtype} values; expected real numbers"


def box_arrays(columns: dict) -> dict:
    out = {c: columns[c] for c in ("score", "x", "z", "ry", "h", "w", "l")}
    out["box"] = np.column_stack([columns[c] for c in BOX_2D])
    return out


def attach_columns(lidar, out: dict, drop: bool):
    """The input rows with the rescored columns, as the input's kind."""
    keep = out["accepted"] if drop else None
    if isinstance(lidar, pd.DataFrame):
        column = column_arrays(lidar)
        data = {c: column(c) for c in lidar.columns if c not in out}  # dtypes kept
        table = frame_of({**data, **out}, lidar.index)
        return table[keep] if drop else table
    # copies: a caller that refills its input buffers for the next frame keeps this answer
    table = {k: np.array(v) for k, v in lidar.items() if k not in out}
    table.update({k: np.array(v) for k, v in out.items()})
    if drop:
        table = {
            k: (v[keep] if np.ndim(v) == 1 and len(v) == len(keep) else v)
            for k, v in table.items()
        }
    return table


def frame_record(frame, lidar, cameras, image_size=None) -> str:
    """One input line of ``valid-sklearn stream`` from a frame's columns (what
    :func:`iter_frames` yields).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.frame_columns import frame_record
    >>> frame_record("000001", {"type": np.array(["Car"]), "score": np.array([0.5])}, {})
    '{"frame": "000001", "lidar": {"type": ["Car"], "score": [0.5]}, "cameras": {}}'
    """
    record = {"frame": frame, "lidar": json_columns(lidar)}
    record["cameras"] = {name: json_columns(cols) for name, cols in cameras.items()}
    if image_size is not None:
        record["image_size"] = [float(v) for v in image_size]
    return json.dumps(record, allow_nan=False)


def json_columns(cols) -> dict:
    """numpy columns -> JSON lists, NaN as null (valid JSON for jq and friends)."""
    out = {}
    for name, values in cols.items():
        values = np.asarray(values)
        if values.dtype.kind == "f" and np.isnan(values).any():
            values = np.where(np.isnan(values), None, values.astype(object))
        out[name] = values.tolist()
    return out
