"""OpenPCDet / mmdetection3d KITTI result pickles, read without running code from them.

The files are a list of per-frame dicts (``name``, ``bbox``, ``dimensions`` as l, h, w,
``location``, ``rotation_y``, ``score``, ``alpha``, ``frame_id`` or ``sample_idx``). The
unpickler admits numpy arrays, numpy scalars and plain containers only: any other global in
the file (a function, a class, ``os.system``) is refused by name before it is called.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import COLUMNS, KittiFormatError, check_rows, empty_table
from ._archive import decompress

__all__ = ["read_openpcdet_results"]

#: The globals a pickle of numpy arrays in lists and dicts needs, and nothing else.
_ALLOWED = {
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("collections", "OrderedDict"),
}
_RECONSTRUCT = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
}


def _empty_array(subtype, shape, dtype):
    """numpy's ``_reconstruct`` as numpy's own pickles call it: an empty placeholder whose
    contents come with its state (and are checked against its shape). A shape declared here
    would be allocated before any data is read, so only ``(0,)`` is admitted."""
    if subtype is not np.ndarray or tuple(shape) != (0,):
        raise pickle.UnpicklingError(f"refused numpy _reconstruct of shape {shape!r}")
    return np.ndarray.__new__(np.ndarray, (0,), dtype)


def _plain_dtype(spec, align=False, copy=False):
    """``numpy.dtype`` for numbers and strings only: an object dtype would unpickle
    arbitrary contents into the array."""
    dt = np.dtype(spec, align, copy)
    if dt.hasobject:
        raise pickle.UnpicklingError(f"refused numpy dtype {spec!r} (objects)")
    return dt


_PER_BOX = ("name", "bbox", "dimensions", "location", "rotation_y", "score")


def _latin1_bytes(text: str, encoding: str = "latin1") -> bytes:
    """What protocol-2 pickles (mmcv, mmengine) call ``_codecs.encode`` for: the bytes of
    a numpy array, written as a latin-1 string. Only that codec is admitted."""
    if encoding.replace("-", "").lower() != "latin1" or not isinstance(text, str):
        raise pickle.UnpicklingError(f"refused _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


def _no_bytes(*args) -> bytes:
    """Protocol 2 writes an empty ``bytes`` as a call of ``bytes()``; anything else (such
    as ``bytes(10**10)``, which would allocate 10 GB) is refused."""
    if args:
        raise pickle.UnpicklingError("refused global bytes with arguments")
    return b""


class _ArraysOnly(pickle.Unpickler):
    """The Python docs' "Restricting Globals" pattern, for numpy arrays in containers."""

    def find_class(self, module: str, name: str):
        if (module, name) == ("_codecs", "encode"):
            return _latin1_bytes
        if (module, name) in (("__builtin__", "bytes"), ("builtins", "bytes")):
            return _no_bytes
        if (module, name) in _RECONSTRUCT:
            return _empty_array
        if (module, name) == ("numpy", "dtype"):
            return _plain_dtype
        if (module, name) not in _ALLOWED:
            raise pickle.UnpicklingError(f"refused global {module}.{name}")
        return super().find_class(module, name)


def _frame_id(entry: dict, where: str) -> str | None:
    """The entry's six-digit frame id; ``None`` for an mmdetection3d entry without boxes,
    whose ``sample_idx`` is an empty array."""
    for key in ("frame_id", "sample_idx", "image_idx"):
        if key in entry:
            value = entry[key]
            if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iu":
                # mmdetection3d: the frame index repeated once per box
                if value.size == 0:
                    return None
                if (value != value[0]).any():
                    raise KittiFormatError(
                        f"{where}, field '{key}': got several frame ids "
                        f"{np.unique(value)[:3].tolist()}; expected one frame per entry"
                    )
                value = value[0]
            value = value.item() if isinstance(value, np.generic) else value
            frame = f"{value:06d}" if isinstance(value, int) else str(value)
            if len(frame) == 6 and frame.isdigit():
                return frame
            raise KittiFormatError(
                f"{where}, field '{key}': got {value!r}; expected a six-digit frame id"
            )
    raise KittiFormatError(f"{where}: no 'frame_id' or 'sample_idx'; expected the frame id")


def read_openpcdet_results(path) -> pd.DataFrame:
    """Read an OpenPCDet / mmdetection3d KITTI result pickle as a LiDAR box table.

    Parameters
    ----------
    path : str or path-like
        ``result.pkl``: a list of per-frame dicts of numpy arrays (gzip-compressed or not).

    Returns
    -------
    table : DataFrame
        The box-table schema; ``dimensions`` (l, h, w in those tools) become KITTI's ``h, w,
        l`` columns; every frame of the list is known, empty ones included -- except
        mmdetection3d's entries without boxes, whose ``sample_idx`` is an empty array: they
        are counted in ``table.attrs['unnamed_empty_frames']``.

    Raises
    ------
    KittiFormatError
        For a pickle that needs anything but numpy arrays and containers (refused, never
        run), a frame entry without a field or with arrays of unequal lengths, or a box
        that breaks the schema; the message names the file, the entry and the field.

    Examples
    --------
    >>> import pickle, tempfile, pathlib
    >>> import numpy as np
    >>> from valid_sklearn.io import read_openpcdet_results
    >>> frame = {"frame_id": "000001", "name": np.array(["Car"]),
    ...          "bbox": np.array([[599.0, 156.0, 629.0, 189.0]]),
    ...          "dimensions": np.array([[3.9, 1.5, 1.6]]),  # l, h, w
    ...          "location": np.array([[1.0, 1.7, 20.0]]), "rotation_y": np.array([0.3]),
    ...          "alpha": np.array([0.25]), "score": np.array([0.95])}
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "result.pkl"
    >>> _ = f.write_bytes(pickle.dumps([frame]))
    >>> read_openpcdet_results(f)[["frame", "type", "h", "w", "l", "z", "score"]]
        frame type    h    w    l     z  score
    0  000001  Car  1.5  1.6  3.9  20.0   0.95
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise KittiFormatError(f"{path}: {exc}; expected a result pickle") from exc
    if data[:2] == b"\x1f\x8b":
        data = decompress(path, data)
    try:
        entries = _ArraysOnly(io.BytesIO(data)).load()
    except Exception as exc:  # unpickling raises many kinds for foreign or broken files
        raise KittiFormatError(
            f"{path}: not a plain result pickle ({type(exc).__name__}: {exc}); expected a "
            "list of per-frame dicts of numpy arrays"
        ) from exc
    if not isinstance(entries, list):
        raise KittiFormatError(
            f"{path}: got a {type(entries).__name__}; expected a list of per-frame dicts"
        )
    parts, frames, where_rows = [], [], []
    seen: dict[str, int] = {}
    anonymous = 0  # mmdetection3d entries without boxes carry no frame id
    for i, entry in enumerate(entries):
        where = f"{path} entry {i}"
        if not isinstance(entry, dict):
            raise KittiFormatError(f"{where}: got a {type(entry).__name__}; expected a dict")
        frame = _frame_id(entry, where)
        if frame is None:
            if len(entry.get("name", ())):
                raise KittiFormatError(
                    f"{where}, field 'sample_idx': empty, but the entry holds boxes; expected "
                    "the frame index once per box"
                )
            anonymous += 1
            continue
        if frame in seen:
            raise KittiFormatError(
                f"{where}, field 'frame_id': frame {frame} again (first at entry {seen[frame]}); "
                "expected each frame once"
            )
        seen[frame] = i
        frames.append(frame)
        missing = [k for k in _PER_BOX if k not in entry]
        if missing:
            raise KittiFormatError(f"{where}, field '{missing[0]}': missing; expected it present")
        arrays = {}
        for k in (*_PER_BOX, "alpha"):
            if k not in entry:
                continue
            if not isinstance(entry[k], np.ndarray):  # both tools write arrays, never lists
                raise KittiFormatError(
                    f"{where}, field '{k}': got a {type(entry[k]).__name__}; expected a numpy "
                    "array"
                )
            arrays[k] = entry[k]
        n = len(arrays["name"])
        shapes = {"bbox": (n, 4), "dimensions": (n, 3), "location": (n, 3)}
        for key, array in arrays.items():
            want = shapes.get(key, (n,))
            if array.shape != want and not (n == 0 and array.size == 0):
                raise KittiFormatError(
                    f"{where}, field '{key}': got shape {array.shape}; expected {want}"
                )
        if n == 0:
            continue
        dims = arrays["dimensions"].astype(float)
        loc = arrays["location"].astype(float)
        box = arrays["bbox"].astype(float)
        parts.append(
            pd.DataFrame(
                {
                    "frame": frame,
                    "type": arrays["name"].astype(str).astype(object),
                    "alpha": arrays["alpha"].astype(float) if "alpha" in arrays else np.nan,
                    "x1": box[:, 0],
                    "y1": box[:, 1],
                    "x2": box[:, 2],
                    "y2": box[:, 3],
                    "h": dims[:, 1],
                    "w": dims[:, 2],
                    "l": dims[:, 0],
                    "x": loc[:, 0],
                    "y": loc[:, 1],
                    "z": loc[:, 2],
                    "ry": arrays["rotation_y"].astype(float),
                    "score": arrays["score"].astype(float),
                }
            )
        )
        where_rows += [f"{where} box {j}" for j in range(n)]
    known = sorted(set(frames))
    if not parts:
        table = empty_table(known)
    else:
        table = pd.concat(parts, ignore_index=True)
        table["frame"] = pd.Categorical(table["frame"], categories=known)
        table = check_rows(
            table, require_score=True, name=str(path), where=lambda pos: where_rows[pos]
        )[list(COLUMNS)]
    table.attrs["unnamed_empty_frames"] = anonymous
    return table
