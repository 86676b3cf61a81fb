"""3D boxes through a frame's calibration, vectorised over boxes: LiDAR-frame boxes into
KITTI's camera frame, a camera-frame box's 2D box in the image, a table's missing 2D boxes
filled (public as :mod:`valid_sklearn.projection`)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..tables import BOX_2D, KittiFormatError
from ._calib import calibration_matrices

__all__ = [
    "LIDAR_ORIGINS",
    "NEAR_PLANE",
    "camera_boxes_from_lidar",
    "fill_image_boxes",
    "image_boxes",
    "lidar_to_camera",
    "with_image_boxes",
]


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
    given = out[list(BOX_2D)].to_numpy(dtype=np.float64, copy=True)
    todo = np.ones(len(out), dtype=bool) if replace else np.isnan(given).any(axis=1)
    if not todo.any():
        return out
    pos = np.flatnonzero(todo)
    frames = out["frame"].astype(str).to_numpy()[todo]
    matrices = calibration_matrices(calibration, frames)
    sizes = image_size_table(image_sizes)
    at = sizes.index.get_indexer(frames)
    if (at < 0).any():
        raise KittiFormatError(
            f"image_sizes: no size for frame {frames[np.flatnonzero(at < 0)[0]]}; expected "
            "every projected frame's image size"
        )
    wh = sizes.to_numpy(dtype=np.float64)[at]
    box3d = {c: out[c].to_numpy(dtype=np.float64)[todo] for c in _BOX_3D if c in out}
    given[todo] = fill_image_boxes(
        np.full((len(pos), 4), np.nan), box3d, matrices["P2"], wh[:, 0], wh[:, 1],
        where=lambda k: f"lidar row {int(pos[k])} (index {out.index[int(pos[k])]!r})",
    )  # fmt: skip
    for i, col in enumerate(BOX_2D):
        out[col] = given[:, i]
    return out


#: A camera-frame 3D box's columns, in :func:`image_boxes`'s order.
_BOX_3D = ("h", "w", "l", "x", "y", "z", "ry")


def fill_image_boxes(boxes, box3d, P2, width, height, where) -> np.ndarray:
    """``boxes`` (n, 4; NaN where unknown) with every row that has a NaN projected from its
    3D box (``box3d``: the :data:`_BOX_3D` columns, a missing one unknown) through ``P2``
    ((n, 3, 4) or (3, 4)) and clipped to ``width, height`` (per row or one); the rows that
    have their 2D box are kept as given. ``where(pos)`` names a row in errors.

    Raises
    ------
    KittiFormatError
        A row to project whose 3D box is not finite, naming the row and field.
    """
    boxes = np.array(boxes, dtype=np.float64)
    n = len(boxes)
    todo = np.isnan(boxes).any(axis=1)
    if not todo.any():
        return boxes
    pos = np.flatnonzero(todo)
    cols = []
    for c in _BOX_3D:
        values = np.asarray(box3d[c], dtype=np.float64) if c in box3d else np.full(n, np.nan)
        bad = ~np.isfinite(values[todo])
        if bad.any():
            k = int(pos[np.flatnonzero(bad)[0]])
            raise KittiFormatError(
                f"{where(k)}, field '{c}': got {values[k]!r}; expected the 3D box of a row "
                "without a 2D box (projected through the calibration)"
            )
        cols.append(values[todo])
    P2 = np.broadcast_to(np.asarray(P2, dtype=np.float64), (n, 3, 4))[todo]
    width = np.broadcast_to(np.asarray(width, dtype=np.float64), (n,))[todo]
    height = np.broadcast_to(np.asarray(height, dtype=np.float64), (n,))[todo]
    boxes[todo] = image_boxes(*cols, P2, width, height, where=lambda k: where(int(pos[k])))
    return boxes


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
