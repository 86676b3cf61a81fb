"""OpenPCDet / mmdetection3d KITTI result pickles, read without running code from them.

The files are a list of per-frame dicts (``name``, ``bbox``, ``dimensions`` as l, h, w,
``location``, ``rotation_y``, ``score``, ``alpha``, ``frame_id`` or ``sample_idx``). The
unpickler admits numpy arrays, numpy scalars and plain containers only: any other global in
the file (a function, a class, ``os.system``) is refused by name before it is called.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import (
    COLUMNS,
    KittiFormatError,
    check_rows,
    empty_table,
    frame_id,
    is_frame_id,
    known_frames,
    validate_table,
)
from ._archive import decompress, read_regular
from ._calib import CalibrationLookup
from ._projection import camera_boxes_from_lidar
from ._unpickle import MIN_BOX_BYTES, ArraysOnly

__all__ = ["read_openpcdet_results", "write_openpcdet_results"]

_PER_BOX = ("name", "bbox", "dimensions", "location", "rotation_y", "score")


def _sized(value) -> bool:
    return isinstance(value, np.ndarray) and value.ndim >= 1


#: What a result for another dataset leaves out, given ``boxes_lidar`` and a calibration.
_CAMERA_BOX = ("bbox", "dimensions", "location", "rotation_y")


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
            if isinstance(value, bool) or not isinstance(value, int | str):
                raise KittiFormatError(  # never the value itself: it may nest 10**5 deep
                    f"{where}, field '{key}': got a {type(value).__name__}; expected a "
                    "six-digit frame id"
                )
            frame = frame_id(value) if isinstance(value, int) else str(value)
            if is_frame_id(frame):
                return frame
            raise KittiFormatError(
                f"{where}, field '{key}': got {frame[:20]!r}; expected a six-digit frame id"
            )
    raise KittiFormatError(f"{where}: no 'frame_id' or 'sample_idx'; expected the frame id")


def read_openpcdet_results(
    path, calibration=None, image_sizes=None, *, lidar_origin: str = "centre"
) -> pd.DataFrame:
    """Read an OpenPCDet / mmdetection3d KITTI result pickle as a LiDAR box table.

    Parameters
    ----------
    path : str or path-like
        ``result.pkl``: a list of per-frame dicts of numpy arrays (gzip-compressed or not).
    calibration : DataFrame, default=None
        :func:`~valid_sklearn.io.read_kitti_calibration`'s table, for entries that hold
        ``boxes_lidar`` only (no ``bbox``, ``location``, ``dimensions``, as OpenPCDet
        writes for other datasets): their boxes are placed in the camera frame
        (:func:`~valid_sklearn.projection.lidar_to_camera`) and their 2D boxes projected
        (:func:`~valid_sklearn.projection.image_boxes`). Entries with those fields are read
        as written.
    image_sizes : DataFrame or mapping, default=None
        Every frame's image size, with ``calibration`` (the projection's clipping).
    lidar_origin : {'centre', 'bottom'}, default='centre'
        Where ``boxes_lidar``'s ``z`` is (:data:`~valid_sklearn.projection.LIDAR_ORIGINS`):
        OpenPCDet's box centre, or the bottom (mmdetection3d, TED-S's shared result).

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
    data = read_regular(path, "a result pickle")
    if data[:2] == b"\x1f\x8b":
        data = decompress(path, data)
    unpickler = ArraysOnly(data)
    try:
        entries = unpickler.load()
    except RecursionError as exc:
        raise KittiFormatError(
            f"{path}: nested too deeply to be a result pickle; expected a list of per-frame "
            "dicts of numpy arrays"
        ) from exc
    except Exception as exc:  # unpickling raises many kinds for foreign or broken files
        raise KittiFormatError(
            f"{path}: not a plain result pickle ({type(exc).__name__}: {str(exc)[:200]}); "
            "expected a list of per-frame dicts of numpy arrays"
        ) from exc
    rest = unpickler.rest()
    if rest:
        raise KittiFormatError(
            f"{path}: {rest} bytes after the pickle's end (two pickles in one file?); "
            "expected one result list"
        )
    if not isinstance(entries, list):
        raise KittiFormatError(
            f"{path}: got a {type(entries).__name__}; expected a list of per-frame dicts"
        )
    if not entries:
        raise KittiFormatError(f"{path}: an empty list; expected one entry per frame")
    boxes = sum(len(e["name"]) for e in entries if isinstance(e, dict) and _sized(e.get("name")))
    if boxes * MIN_BOX_BYTES > len(data):
        raise KittiFormatError(
            f"{path}: {boxes} boxes in {len(data)} bytes, fewer than {MIN_BOX_BYTES} a box: "
            "frames share arrays through the pickle's memo; expected each frame's own boxes"
        )
    parts, frames, entry_of_box = [], [], []
    seen: dict[str, int] = {}
    sizes = None
    if calibration is not None:
        from ..image_sizes import image_size_table

        calibration = CalibrationLookup(calibration)  # converted once for every frame
        sizes = None if image_sizes is None else image_size_table(image_sizes)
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
        lidar_only = bool(missing) and set(missing) <= set(_CAMERA_BOX) and "boxes_lidar" in entry
        if lidar_only and calibration is None:
            raise KittiFormatError(
                f"{where}: 'boxes_lidar' without '{missing[0]}'; expected the frames' "
                "calibration (calibration=, --calib) to place the boxes in the image"
            )
        if missing and not lidar_only:
            raise KittiFormatError(f"{where}, field '{missing[0]}': missing; expected it present")
        if lidar_only:
            entry = {k: v for k, v in entry.items() if k not in _CAMERA_BOX}
        arrays = {}
        for k in (*_PER_BOX, "alpha", "boxes_lidar"):
            if k not in entry:
                continue
            if not isinstance(entry[k], np.ndarray):  # both tools write arrays, never lists
                raise KittiFormatError(
                    f"{where}, field '{k}': got a {type(entry[k]).__name__}; expected a numpy "
                    "array"
                )
            kind = entry[k].dtype.kind if entry[k].size else "empty"  # any dtype when empty
            if kind == "empty":
                pass
            elif k == "name" and kind == "O":  # pandas' .to_numpy() gives objects: strings only
                bad = [type(v).__name__ for v in entry[k].ravel() if not isinstance(v, str)]
                if bad:
                    raise KittiFormatError(
                        f"{where}, field 'name': holds a {bad[0]}; expected class names"
                    )
            elif (k == "name" and kind not in "US") or (k != "name" and kind not in "iuf"):
                raise KittiFormatError(
                    f"{where}, field '{k}': got an array of {entry[k].dtype}; expected "
                    + ("class names" if k == "name" else "numbers")
                )
            arrays[k] = entry[k]
        n = len(arrays["name"])
        shapes = {"bbox": (n, 4), "dimensions": (n, 3), "location": (n, 3), "boxes_lidar": (n, 7)}
        for key, array in arrays.items():
            want = shapes.get(key, (n,))
            if array.shape != want and not (n == 0 and array.size == 0):
                raise KittiFormatError(
                    f"{where}, field '{key}': got shape {array.shape}; expected {want}"
                )
        if n == 0:
            continue
        if lidar_only:
            arrays.update(
                camera_boxes_from_lidar(
                    arrays["boxes_lidar"], frame, calibration, sizes, lidar_origin
                )
            )
        alpha = arrays["alpha"] if "alpha" in arrays else np.full(n, np.nan)
        parts.append(  # one table at the end: a DataFrame per frame costs 1000s of frames
            (
                frame,
                arrays["name"].astype(str),
                np.asarray(alpha, dtype=np.float64).reshape(n),
                arrays["bbox"].astype(np.float64),
                arrays["dimensions"].astype(np.float64),
                arrays["location"].astype(np.float64),
                arrays["rotation_y"].astype(np.float64),
                arrays["score"].astype(np.float64),
            )
        )
        entry_of_box.append(np.full(n, i))
    known = sorted(set(frames))
    if not parts:
        table = empty_table(known)
    else:
        frame, name, alpha, box, dims, loc, ry, score = zip(*parts)
        box, dims, loc = np.concatenate(box), np.concatenate(dims), np.concatenate(loc)
        counts = [len(n) for n in name]
        table = pd.DataFrame(
            {
                "frame": pd.Categorical(np.repeat(frame, counts), categories=known),
                "type": np.concatenate(name).astype(object),
                "alpha": np.concatenate(alpha),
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
                "ry": np.concatenate(ry),
                "score": np.concatenate(score),
            }
        )
        entries_of_box = np.concatenate(entry_of_box)
        first_box = np.cumsum(counts) - counts

        def where(pos: int) -> str:
            k = int(np.searchsorted(np.cumsum(counts), pos, side="right"))
            return f"{path} entry {int(entries_of_box[pos])} box {pos - int(first_box[k])}"

        table = check_rows(table, require_score=True, name=str(path), where=where)[list(COLUMNS)]
    table.attrs["unnamed_empty_frames"] = anonymous
    return table


def write_openpcdet_results(table: pd.DataFrame, path, frames=None) -> None:
    """Write a box table as an OpenPCDet / mmdetection3d KITTI result pickle, atomically.

    One dict per frame, in frame order, as OpenPCDet's ``kitti_eval`` and mmdetection3d's
    ``KittiMetric`` read them: ``name``, ``truncated``, ``occluded``, ``alpha``, ``bbox``
    (n, 4), ``dimensions`` (n, 3, as l, h, w), ``location`` (n, 3), ``rotation_y``,
    ``score``, ``frame_id`` and ``sample_idx``; plain lists, strings and numpy arrays only,
    so :func:`read_openpcdet_results` (and the tools) read it back to the same table.

    Parameters
    ----------
    table : DataFrame
        Detections in the box-table schema.
    path : str or path-like
        The file to write (replaced only when complete).
    frames : iterable of str, default=None
        Frames to write (those without boxes get an empty entry); ``None``: every frame the
        table knows.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import pandas as pd
    >>> from valid_sklearn.io import read_openpcdet_results, write_openpcdet_results
    >>> det = pd.DataFrame({"frame": ["000003"], "type": ["Car"], "x1": [1.5], "y1": [2.0],
    ...                     "x2": [30.25], "y2": [40.0], "h": [1.5], "w": [1.6], "l": [3.9],
    ...                     "x": [1.0], "y": [1.7], "z": [20.0], "ry": [0.3], "score": [0.9]})
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "result.pkl"
    >>> write_openpcdet_results(det, path, frames=["000003", "000004"])
    >>> read_openpcdet_results(path)[["frame", "type", "l", "score"]]
        frame type    l  score
    0  000003  Car  3.9    0.9
    """
    from .._atomic import atomic_file

    table = validate_table(table, require_score=True, name="detections")
    frames = known_frames(table) if frames is None else sorted(set(map(str, frames)))
    own = table["frame"].astype(str).to_numpy()
    order = np.argsort(own, kind="stable")
    starts = np.searchsorted(own[order], frames, side="left")
    ends = np.searchsorted(own[order], frames, side="right")
    cols = {c: table[c].to_numpy(dtype=np.float64)[order] for c in COLUMNS[2:]}
    names = table["type"].to_numpy(dtype=str)[order]
    entries = []
    for frame, a, b in zip(frames, starts, ends):  # one dict per frame, as the tools want
        c = {k: v[a:b] for k, v in cols.items()}
        entries.append(
            {
                "name": names[a:b],
                "truncated": c["truncated"],
                "occluded": c["occluded"],
                "alpha": c["alpha"],
                "bbox": np.column_stack([c["x1"], c["y1"], c["x2"], c["y2"]]),
                "dimensions": np.column_stack([c["l"], c["h"], c["w"]]),
                "location": np.column_stack([c["x"], c["y"], c["z"]]),
                "rotation_y": c["ry"],
                "score": c["score"],
                "frame_id": frame,
                "sample_idx": np.full(b - a, int(frame) if frame.isdigit() else -1),
            }
        )
    with atomic_file(path, "wb") as f:
        pickle.dump(entries, f, protocol=4)
