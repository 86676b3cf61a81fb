"""KITTI calibration files (``calib/NNNNNN.txt``): the camera and LiDAR geometry of every
frame, read as data and checked like every other input (the boxes through it:
:mod:`valid_sklearn.io._projection`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import KittiFormatError, format_problem
from ._archive import read_members, read_regular

__all__ = [
    "CALIBRATION_FIELDS",
    "CalibrationLookup",
    "calibration_matrices",
    "read_kitti_calibration",
]

#: The matrices VaLID uses and their sizes: the left colour camera's projection ``P2``
#: (3x4), the rectifying rotation ``R0_rect`` (3x3) and the LiDAR-to-camera transform
#: ``Tr_velo_to_cam`` (3x4). The files' other matrices (``P0``, ``P1``, ``P3``,
#: ``Tr_imu_to_velo``) are read past.
CALIBRATION_FIELDS = {"P2": (3, 4), "R0_rect": (3, 3), "Tr_velo_to_cam": (3, 4)}
#: The frame id of a calibration given as one file for every frame.
EVERY_FRAME = "*"


def _columns() -> list[str]:
    return [f"{k}_{i}" for k, shape in CALIBRATION_FIELDS.items() for i in range(math.prod(shape))]


def _parse(where: str, data: bytes) -> list[float]:
    """The numbers of one calibration file, in :func:`_columns` order."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise KittiFormatError(f"{where}: not UTF-8 text ({exc.reason})") from None
    found: dict[str, list[float]] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        key, colon, rest = line.partition(":")
        key = key.strip()
        if not line.strip() or key not in CALIBRATION_FIELDS:
            continue  # P0, P1, P3, Tr_imu_to_velo, blank lines
        if not colon:
            raise KittiFormatError(f"{where}, line {number}: expected 'KEY: numbers'")
        if key in found:
            raise KittiFormatError(
                f"{where}, line {number}, field '{key}': given twice; expected it once"
            )
        size = math.prod(CALIBRATION_FIELDS[key])
        fields = rest.split()
        if len(fields) != size:
            raise KittiFormatError(
                f"{where}, line {number}, field '{key}': got {len(fields)} numbers; expected "
                f"{size} (a {'x'.join(map(str, CALIBRATION_FIELDS[key]))} matrix, row by row)"
            )
        values = []
        for i, field in enumerate(fields):
            try:
                value = float(field)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise KittiFormatError(
                    format_problem(f"{where}, line {number}", f"{key}[{i}]", field, "a number")
                )
            values.append(value)
        found[key] = values
    missing = [k for k in CALIBRATION_FIELDS if k not in found]
    if missing:
        raise KittiFormatError(
            f"{where}, field '{missing[0]}': missing; expected a line '{missing[0]}: ...'"
        )
    return [v for k in CALIBRATION_FIELDS for v in found[k]]


def read_kitti_calibration(path, frames=None) -> pd.DataFrame:
    """Read KITTI calibration files: a folder or archive of ``NNNNNN.txt``, or one file.

    Parameters
    ----------
    path : str or path-like
        A folder of ``calib/NNNNNN.txt`` files, a ``.zip`` / ``.tar.gz`` holding them, or
        one calibration file for every frame (frame id ``'*'``).
    frames : iterable of str, default=None
        Frames to read (every one must have a file); ``None``: every frame found.

    Returns
    -------
    calibration : DataFrame
        One row per frame (indexed by frame id), the numbers of ``P2``, ``R0_rect`` and
        ``Tr_velo_to_cam`` row by row (columns ``P2_0`` ... ``Tr_velo_to_cam_11``).

    Raises
    ------
    KittiFormatError
        A missing file or matrix, or a field that is not a number, naming the file, the
        line and the field.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.io import read_kitti_calibration
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "000001.txt").write_text(
    ...     "P2: 721.5 0 609.6 44.9 0 721.5 172.9 0.2 0 0 1 0.003\\n"
    ...     "R0_rect: 1 0 0 0 1 0 0 0 1\\n"
    ...     "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27\\n")
    >>> calib = read_kitti_calibration(folder)
    >>> calib.loc["000001", ["P2_0", "P2_2", "Tr_velo_to_cam_11"]].tolist()
    [721.5, 609.6, -0.27]
    """
    path = Path(path)
    if path.is_file() and not _is_archive(path):
        rows = {EVERY_FRAME: _parse(str(path), read_regular(path, "a calibration file"))}
    else:
        wanted = None if frames is None else {str(f) for f in frames}
        if not path.exists():
            raise KittiFormatError(f"{path}: no such file or folder; expected calibration files")
        members = read_members(path, wanted)
        missing = sorted((wanted or set()) - set(members))
        if missing:
            raise KittiFormatError(
                f"{path}: no calibration file for frame {missing[0]} ({len(missing)} frame(s) "
                f"missing); expected {missing[0]}.txt"
            )
        if not members:
            raise KittiFormatError(f"{path}: no NNNNNN.txt calibration file found")
        rows = {frame: _parse(where, data) for frame, (where, data) in sorted(members.items())}
    table = pd.DataFrame.from_dict(rows, orient="index", columns=_columns())
    table.index.name = "frame"
    return table


def _is_archive(path: Path) -> bool:
    import tarfile
    import zipfile

    return zipfile.is_zipfile(path) or tarfile.is_tarfile(path)  # else one file for all


class CalibrationLookup:
    """A calibration table's numbers as one array, looked up by frame (once, not per call:
    a reader asks frame by frame)."""

    def __init__(self, calibration: pd.DataFrame):
        if isinstance(calibration, CalibrationLookup):
            calibration = calibration.table
        if not isinstance(calibration, pd.DataFrame) or list(calibration.columns) != _columns():
            raise KittiFormatError(
                "calibration: expected the table read_kitti_calibration returns (columns "
                "P2_0 ... Tr_velo_to_cam_11, indexed by frame)"
            )
        self.table = calibration
        self.every = list(calibration.index) == [EVERY_FRAME]
        self.index = pd.Index(calibration.index.astype(str))
        self.values = calibration.to_numpy(dtype=np.float64)

    def rows(self, frames) -> np.ndarray:
        frames = np.asarray(frames, dtype=str).reshape(-1)
        if self.every:
            return np.zeros(len(frames), dtype=np.int64)
        pos = self.index.get_indexer(frames)
        if (pos < 0).any():
            missing = frames[np.flatnonzero(pos < 0)[0]]
            raise KittiFormatError(
                f"calibration: no calibration for frame {missing}; expected every frame's "
                "(its calib/NNNNNN.txt)"
            )
        return pos


def calibration_matrices(calibration, frames) -> dict[str, np.ndarray]:
    """``P2``, ``R0_rect``, ``Tr_velo_to_cam`` of every row's frame, shape ``(n, *shape)``;
    ``calibration`` a table or a :class:`CalibrationLookup` of one.

    Raises
    ------
    KittiFormatError
        For a frame the calibration does not hold (naming it).
    """
    lookup = calibration if isinstance(calibration, CalibrationLookup) else None
    lookup = lookup or CalibrationLookup(calibration)
    pos = lookup.rows(frames)
    values = lookup.values[pos]
    out, start = {}, 0
    for key, shape in CALIBRATION_FIELDS.items():
        size = math.prod(shape)
        out[key] = values[:, start : start + size].reshape(len(pos), *shape)
        start += size
    return out
