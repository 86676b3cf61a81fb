"""Any detection input by one name, ``PATH`` or ``FORMAT:PATH``: the grammar every command of
the command line reads (``--lidar``, ``--det``, ``--camera``), for Python callers too."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import pandas as pd

from ..tables import KittiFormatError

__all__ = ["FORMATS", "detection_format", "read_detections", "split_format"]

#: The format prefixes of a detection input (``FORMAT:PATH``); without one, a single .txt /
#: .txt.gz file is a one-list file, a .pkl / .pkl.gz a result pickle, anything else KITTI
#: per-frame files.
FORMATS = ("kitti", "list", "coco", "yolo", "openpcdet")


def split_format(spec: str) -> tuple[str, str]:
    """``'coco:results.json'`` -> ``('coco', 'results.json')``; no known prefix: ``'auto'``.

    Examples
    --------
    >>> from valid_sklearn.io import split_format
    >>> split_format("coco:results.json"), split_format("det/data")
    (('coco', 'results.json'), ('auto', 'det/data'))
    """
    fmt, colon, rest = spec.partition(":")
    return (fmt, rest) if colon and fmt in FORMATS else ("auto", spec)


def detection_format(path) -> str:
    """The format of a path without prefix: a one-list file is a single .txt / .txt.gz, a
    result pickle (OpenPCDet, mmdetection3d) a .pkl / .pkl.gz; anything else is per-frame
    KITTI files.

    Examples
    --------
    >>> from valid_sklearn.io import detection_format
    >>> detection_format("no/such/folder")
    'kitti'
    """
    p = Path(path)
    if p.is_file() and p.name.endswith((".pkl", ".pkl.gz")):
        return "openpcdet"
    return "list" if p.is_file() and p.name.endswith((".txt", ".txt.gz")) else "kitti"


def read_detections(
    spec: str,
    frames: Iterable[str] | None = None,
    *,
    class_map: Mapping[int, str] | None = None,
    image_sizes=None,
    calibration=None,
    lidar_origin: str = "centre",
    default: str = "auto",
) -> pd.DataFrame:
    """Detections of any format the package reads, named as the command line names them.

    Parameters
    ----------
    spec : str
        ``PATH`` or ``FORMAT:PATH`` with ``FORMAT`` one of :data:`FORMATS`: ``kitti``
        (per-frame files: a folder or archive), ``list`` (Frustum-PointNets' one-list file),
        ``coco`` (a results JSON; image ids are frame numbers, category ids through
        ``class_map``), ``yolo`` (normalised text results; needs ``class_map`` and
        ``image_sizes``), ``openpcdet`` (an OpenPCDet / mmdetection3d result pickle).
    frames : iterable of str, default=None
        The frames to read; a frame a KITTI folder or a pickle lacks is an error, one a
        one-list or COCO file lacks holds no box. ``None``: every frame the input holds.
    class_map : mapping of int to str, default=None
        Class ids to names (COCO categories, YOLO classes).
    image_sizes : DataFrame or dict, default=None
        The frames' image sizes (YOLO's boxes are fractions of the image; a pickle's 3D-only
        boxes are clipped to it).
    calibration : DataFrame, default=None
        :func:`read_kitti_calibration`'s table, for a pickle whose boxes are in 3D only.
    lidar_origin : {'centre', 'bottom'}, default='centre'
        As :func:`read_openpcdet_results`'s.
    default : str, default='auto'
        The format of a ``PATH`` without prefix (``'auto'``: :func:`detection_format`).

    Returns
    -------
    detections : DataFrame
        The box-table schema of :mod:`valid_sklearn.tables`.

    Raises
    ------
    KittiFormatError
        Naming the file, line or record and field of the first problem, or the frames a
        pickle lacks.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_detections
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> line = "Car -1 -1 -10 100 120 200 180 -1 -1 -1 -1000 -1000 -1000 -10 0.9"
    >>> _ = (folder / "000007.txt").write_text(line + "\\n")
    >>> read_detections(f"kitti:{folder}")[["frame", "type", "x1", "score"]]
        frame type     x1  score
    0  000007  Car  100.0    0.9
    """
    from ._coco import read_coco_detections
    from ._kitti import read_frame_list_detections, read_kitti_detections
    from ._yolo import read_yolo_detections

    fmt, path = split_format(spec)
    if fmt == "auto":
        fmt = detection_format(path) if default == "auto" else default
    if fmt == "openpcdet":
        return _result_pickle(path, frames, calibration, image_sizes, lidar_origin)
    if fmt == "list":
        return read_frame_list_detections(path, class_map=class_map, frames=frames)
    if fmt == "coco":
        return read_coco_detections(path, categories=class_map, frames=frames)
    if fmt == "yolo":
        if class_map is None or image_sizes is None:
            raise KittiFormatError(
                f"{path}: YOLO results need class_map (ID -> name) and image_sizes (their "
                "boxes are fractions of the image)"
            )
        return read_yolo_detections(path, image_sizes, class_map, frames)
    return read_kitti_detections(path, frames=frames)


def _result_pickle(path: str, frames, calibration, sizes, origin: str) -> pd.DataFrame:
    """An OpenPCDet / mmdetection3d result pickle, restricted to ``frames``."""
    from ._openpcdet import read_openpcdet_results

    table = read_openpcdet_results(path, calibration, sizes, lidar_origin=origin)
    if frames is not None:
        frames = list(frames)
        known = set(table["frame"].cat.categories)
        missing = sorted(set(frames) - known)
        if len(missing) > table.attrs.get("unnamed_empty_frames", 0):
            # as for KITTI folders: a frame the pickle does not hold is an error, not empty
            raise KittiFormatError(
                f"{path}: {len(missing)} of the requested frames are not in the pickle "
                f"({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}); expected "
                "an entry for every frame asked for (frames=, --frames)"
            )
        table = table[table["frame"].astype(str).isin(set(frames)).to_numpy()]
        table["frame"] = table["frame"].cat.set_categories(sorted(frames))
    return table
