"""KITTI calibration files (``calib/NNNNNN.txt``): the camera and LiDAR geometry of every
frame, read as data and checked like every other input, and 3D boxes through it: LiDAR-frame
boxes into KITTI's camera frame, a camera-frame box's 2D box in the image, vectorised over
boxes (public as :mod:`valid_sklearn.projection`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import BOX_2D, KittiFormatError, format_problem
from ._archive import read_members, read_regular

__all__ = [
    "CALIBRATION_FIELDS",
    "LIDAR_ORIGINS",
    "NEAR_PLANE",
    "image_boxes",
    "lidar_to_camera",
    "read_kitti_calibration",
    "with_image_boxes",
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


#: Where a LiDAR-frame box's ``z`` is: ``'centre'`` of the box (OpenPCDet's ``boxes_lidar``)
#: or its ``'bottom'`` (mmdetection3d's ``LiDARInstance3DBoxes``, and the TED-S result
#: shared with the project, whose ``boxes_lidar`` sit half a height below OpenPCDet's).
LIDAR_ORIGINS = ("centre", "bottom")

#: Depth (m, rectified camera frame) of the plane a box is cut at before it is projected:
#: the part of a box behind it is not in the image, and a point at depth 0 has no image.
NEAR_PLANE = 0.1

# corner i of a KITTI box: (x, y, z) = (+-l/2, 0 or -h, +-w/2) before the yaw about y
_CORNERS = 0.5 * np.array([[1, 0, 1], [1, 0, -1], [-1, 0, -1], [-1, 0, 1], [1, -2, 1],
                           [1, -2, -1], [-1, -2, -1], [-1, -2, 1]], dtype=np.float64)  # fmt: skip
_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6],
     [3, 7]]
)  # fmt: skip


def _corners(h, w, l, x, y, z, ry) -> np.ndarray:
    """The 8 corners of every box, shape (n, 8, 3), in the camera frame."""
    size = np.stack([l, h, w], axis=-1)[:, None, :]  # (n, 1, 3)
    local = _CORNERS[None] * size  # x along l, y down from the bottom, z along w
    c, s = np.cos(ry)[:, None], np.sin(ry)[:, None]
    out = np.empty_like(local)
    out[..., 0] = c * local[..., 0] + s * local[..., 2] + x[:, None]
    out[..., 1] = local[..., 1] + y[:, None]
    out[..., 2] = -s * local[..., 0] + c * local[..., 2] + z[:, None]
    return out


def image_boxes(h, w, l, x, y, z, ry, P2, width, height, where=None) -> np.ndarray:
    """The 2D box ``x1, y1, x2, y2`` of every camera-frame 3D box, shape (n, 4).

    The 8 corners go through the frame's ``P2`` (the homogeneous projection, divided by
    its third row), the box's extent is clipped to the image (``[0, width - 1] x [0,
    height - 1]``, as KITTI's tools do). A box partly behind the camera is cut at
    :data:`NEAR_PLANE` (its edges' crossings with that plane stand in for the corners
    behind it); a box wholly behind it is refused, naming its row.

    Parameters
    ----------
    h, w, l, x, y, z, ry : array-like of shape (n,)
        KITTI's camera-frame box: dimensions (m), the bottom centre and the yaw about y.
    P2 : ndarray of shape (n, 3, 4) or (3, 4)
        Every box's frame's projection matrix.
    width, height : array-like of shape (n,) or float
        Every box's frame's image size (pixels).
    where : callable, default=None
        Row position -> how an error names that row.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.projection import image_boxes
    >>> P2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    >>> one = [np.array([v]) for v in (1.5, 1.6, 3.9, 1.0, 1.7, 20.0, 0.3)]
    >>> image_boxes(*one, P2, 1242, 375).round(1).tolist()
    [[571.7, 179.6, 722.5, 238.6]]
    """
    h, w, l, x, y, z, ry = (
        np.asarray(v, dtype=np.float64).reshape(-1) for v in (h, w, l, x, y, z, ry)
    )
    n = len(h)
    P2 = np.broadcast_to(np.asarray(P2, dtype=np.float64), (n, 3, 4))
    corners = _corners(h, w, l, x, y, z, ry)
    front = corners[..., 2] >= NEAR_PLANE
    a, b = corners[:, _EDGES[:, 0]], corners[:, _EDGES[:, 1]]  # (n, 12, 3)
    cross = (a[..., 2] >= NEAR_PLANE) != (b[..., 2] >= NEAR_PLANE)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, (NEAR_PLANE - a[..., 2]) / (b[..., 2] - a[..., 2]), 0.0)
    cut = a + t[..., None] * (b - a)
    points = np.concatenate([corners, cut], axis=1)  # (n, 20, 3)
    seen = np.concatenate([front, cross], axis=1)
    behind = ~seen.any(axis=1)
    if behind.any():
        pos = int(np.flatnonzero(behind)[0])
        name = where(pos) if where is not None else f"row {pos}"
        raise KittiFormatError(
            f"{name}: the 3D box (x {x[pos]:g}, y {y[pos]:g}, z {z[pos]:g}) lies wholly "
            f"behind the camera (depth < {NEAR_PLANE} m); expected boxes the camera can see"
        )
    uvw = points @ P2[:, :, :3].transpose(0, 2, 1) + P2[:, None, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[..., 0] / uvw[..., 2], uvw[..., 1] / uvw[..., 2]
    inf = np.inf
    x1, x2 = np.where(seen, u, inf).min(axis=1), np.where(seen, u, -inf).max(axis=1)
    y1, y2 = np.where(seen, v, inf).min(axis=1), np.where(seen, v, -inf).max(axis=1)
    right = np.broadcast_to(np.asarray(width, dtype=np.float64), (n,)) - 1
    bottom = np.broadcast_to(np.asarray(height, dtype=np.float64), (n,)) - 1
    return np.column_stack(
        [np.clip(x1, 0, right), np.clip(y1, 0, bottom), np.clip(x2, 0, right),
         np.clip(y2, 0, bottom)]
    )  # fmt: skip


def lidar_to_camera(
    boxes_lidar, R0_rect, Tr_velo_to_cam, origin: str = "centre"
) -> dict[str, np.ndarray]:
    """OpenPCDet's ``boxes_lidar`` (``x y z dx dy dz heading``: the box's centre, its length,
    width and height, its yaw, in the LiDAR frame) as KITTI camera-frame boxes (``h w l x y
    z ry``: the bottom centre in the rectified camera frame, the yaw about its y axis).

    Parameters
    ----------
    boxes_lidar : ndarray of shape (n, 7)
    R0_rect : ndarray of shape (n, 3, 3) or (3, 3)
    Tr_velo_to_cam : ndarray of shape (n, 3, 4) or (3, 4)
    origin : {'centre', 'bottom'}, default='centre'
        Where ``z`` is (:data:`LIDAR_ORIGINS`).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.projection import lidar_to_camera
    >>> Tr = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]], dtype=float)
    >>> box = lidar_to_camera(np.array([[20.0, -1.0, -0.8, 3.9, 1.6, 1.5, 0.0]]), np.eye(3), Tr)
    >>> {k: round(float(v[0]), 3) for k, v in box.items()}
    {'h': 1.5, 'w': 1.6, 'l': 3.9, 'x': 1.0, 'y': 1.55, 'z': 20.0, 'ry': -1.571}
    """
    if origin not in LIDAR_ORIGINS:
        raise ValueError(f"origin: got {origin!r}; expected one of {list(LIDAR_ORIGINS)}")
    boxes = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
    n = len(boxes)
    R0 = np.broadcast_to(np.asarray(R0_rect, dtype=np.float64), (n, 3, 3))
    Tr = np.broadcast_to(np.asarray(Tr_velo_to_cam, dtype=np.float64), (n, 3, 4))
    bottom = boxes[:, :3].copy()
    if origin == "centre":
        bottom[:, 2] -= boxes[:, 5] / 2  # the centre of the box's floor, which KITTI locates
    cam = np.einsum("nij,nj->ni", Tr[:, :, :3], bottom) + Tr[:, :, 3]
    rect = np.einsum("nij,nj->ni", R0, cam)
    # the LiDAR's yaw is about its z (up) from its x (forward); KITTI's about the camera's
    # y (down) from its x (right)
    return {
        "h": boxes[:, 5], "w": boxes[:, 4], "l": boxes[:, 3],
        "x": rect[:, 0], "y": rect[:, 1], "z": rect[:, 2],
        "ry": -boxes[:, 6] - np.pi / 2,
    }  # fmt: skip


def with_image_boxes(
    table: pd.DataFrame, calibration, image_sizes, *, replace: bool = False
) -> pd.DataFrame:
    """``table`` with the 2D box of every row that has none (``x1`` to ``y2`` NaN) projected
    from its 3D box through its frame's calibration (:func:`image_boxes`).

    Parameters
    ----------
    table : DataFrame
        A LiDAR box table (``frame``, ``h w l x y z ry``; ``x1`` to ``y2`` where known).
    calibration : DataFrame
        :func:`~valid_sklearn.io.read_kitti_calibration`'s table.
    image_sizes : DataFrame or mapping
        Every frame's image size (:func:`~valid_sklearn.image_sizes.image_size_table`).
    replace : bool, default=False
        Project every row, the 2D boxes it has included.

    Raises
    ------
    KittiFormatError
        A row to project without its 3D box, or a frame without calibration or image size,
        naming the row and field.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> from valid_sklearn.io._calib import _columns
    >>> from valid_sklearn.projection import with_image_boxes
    >>> P2 = [721.5, 0, 609.6, 44.9, 0, 721.5, 172.9, 0.2, 0, 0, 1, 0.003]
    >>> calib = pd.DataFrame([P2 + [1, 0, 0, 0, 1, 0, 0, 0, 1] + [0] * 12],
    ...                      index=pd.Index(["000001"], name="frame"), columns=_columns())
    >>> boxes = pd.DataFrame({"frame": ["000001"], "type": ["Car"], "h": [1.5], "w": [1.6],
    ...                       "l": [3.9], "x": [1.0], "y": [1.7], "z": [20.0], "ry": [0.3],
    ...                       "score": [0.9]})
    >>> placed = with_image_boxes(boxes, calib, {"000001": (1242, 375)})
    >>> placed[["x1", "y1", "x2", "y2"]].round(1).to_numpy().tolist()
    [[571.7, 179.6, 722.5, 238.6]]
    """
    from ..image_sizes import image_size_table

    missing = [c for c in BOX_2D if c not in table.columns]
    out = table.assign(**{c: np.nan for c in missing}) if missing else table.copy()
    todo = np.ones(len(out), dtype=bool)
    if not replace:
        todo = out[list(BOX_2D)].isna().any(axis=1).to_numpy()
    if not todo.any():
        return out
    rows = out[todo]
    pos = np.flatnonzero(todo)
    for col in ("h", "w", "l", "x", "y", "z", "ry"):
        values = (
            rows[col].to_numpy(dtype=np.float64) if col in rows else np.full(len(rows), np.nan)
        )
        bad = ~np.isfinite(values)
        if bad.any():
            k = int(pos[np.flatnonzero(bad)[0]])
            raise KittiFormatError(
                f"lidar row {k} (index {out.index[k]!r}), field '{col}': got "
                f"{values[bad][0]!r}; expected the 3D box of a row without a 2D box "
                "(projected through the calibration)"
            )
    frames = rows["frame"].astype(str).to_numpy()
    matrices = calibration_matrices(calibration, frames)
    sizes = image_size_table(image_sizes)
    at = sizes.index.get_indexer(frames)
    if (at < 0).any():
        raise KittiFormatError(
            f"image_sizes: no size for frame {frames[np.flatnonzero(at < 0)[0]]}; expected "
            "every projected frame's image size"
        )
    wh = sizes.to_numpy(dtype=np.float64)[at]
    boxes = image_boxes(
        *(rows[c].to_numpy(dtype=np.float64) for c in ("h", "w", "l", "x", "y", "z", "ry")),
        matrices["P2"], wh[:, 0], wh[:, 1],
        where=lambda k: f"lidar row {int(pos[k])} (index {out.index[int(pos[k])]!r})",
    )  # fmt: skip
    for i, col in enumerate(BOX_2D):
        values = out[col].to_numpy(dtype=np.float64, copy=True)
        values[todo] = boxes[:, i]
        out[col] = values
    return out


def camera_boxes_from_lidar(
    boxes_lidar: np.ndarray, frame: str, calibration, sizes, origin
) -> dict:
    """An entry's ``bbox``, ``dimensions`` (l, h, w), ``location`` and ``rotation_y`` from
    its ``boxes_lidar`` through the frame's calibration."""
    if sizes is None:
        raise KittiFormatError(
            f"frame {frame}: boxes_lidar only; expected image sizes with the calibration (the "
            "2D boxes are clipped to the image)"
        )
    n = len(boxes_lidar)
    m = calibration_matrices(calibration, [frame])
    cam = lidar_to_camera(boxes_lidar, m["R0_rect"][0], m["Tr_velo_to_cam"][0], origin)
    if frame not in sizes.index:
        raise KittiFormatError(f"image_sizes: no size for frame {frame}; expected every frame's")
    width, height = sizes.loc[frame].to_numpy(dtype=np.float64)
    box = image_boxes(
        *(cam[c] for c in ("h", "w", "l", "x", "y", "z", "ry")), m["P2"][0], width, height,
        where=lambda k: f"frame {frame}, box {k}",
    )  # fmt: skip
    return {
        "bbox": box,
        "dimensions": np.column_stack([cam["l"], cam["h"], cam["w"]]),
        "location": np.column_stack([cam["x"], cam["y"], cam["z"]]),
        "rotation_y": cam["ry"].reshape(n),
    }
