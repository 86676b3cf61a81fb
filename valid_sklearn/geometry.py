"""Box overlaps in float64 on the CPU: 2D IoU, rotated bird's-eye-view IoU and 3D IoU.

Every function works elementwise and broadcasts, so ``iou_2d(a[:, None], b[None])`` is the
pairwise matrix and ``iou_2d(a, b)`` scores aligned pairs. 3D boxes are rows
``(h, w, l, x, y, z, ry)`` in KITTI's camera frame (x right, y down, z forward; ``(x, y, z)`` is
the bottom centre, so a box spans ``[y - h, y]``), the column order of
:data:`valid_sklearn.tables.BOX_3D`. NaN anywhere in a box gives a NaN overlap.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = [
    "bev_corners",
    "bev_intersection",
    "iou_2d",
    "iou_3d",
    "iou_bev",
    "pair_overlap",
    "pair_overlaps",
]

Criterion = Literal["union", "a"]


def _ratio(
    inter: np.ndarray, area_a: np.ndarray, area_b: np.ndarray, criterion: Criterion
) -> np.ndarray:
    if criterion == "union":
        denom = area_a + area_b - inter
    elif criterion == "a":
        denom = area_a
    else:
        raise ValueError(f"criterion must be 'union' or 'a'; got {criterion!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = inter / denom
    return np.where(denom > 0, out, np.where(np.isnan(denom), np.nan, 0.0))


def iou_2d(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """Overlap of axis-aligned image boxes ``(x1, y1, x2, y2)``.

    Parameters
    ----------
    a, b : array-like of shape (..., 4)
        Boxes in pixels, broadcast against each other.
    criterion : {'union', 'a'}, default='union'
        ``'union'``: intersection over union; ``'a'``: intersection over the area of ``a``
        (how KITTI tests a detection ``a`` against a DontCare region ``b``).

    Returns
    -------
    overlap : ndarray
        Broadcast shape of ``a[..., 0]`` and ``b[..., 0]``; 0 for disjoint or touching boxes.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import iou_2d
    >>> a = np.array([[0, 0, 10, 10], [0, 0, 2, 2]], dtype=float)
    >>> iou_2d(a[:, None], a[None])
    array([[1.  , 0.04],
           [0.04, 1.  ]])
    >>> float(iou_2d(a[1], a[0], criterion="a"))
    1.0
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    w = np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0])
    h = np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1])
    inter = np.where((w > 0) & (h > 0), w * h, 0.0)
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    inter = np.where(np.isnan(w) | np.isnan(h), np.nan, inter)
    return _ratio(inter, area_a, area_b, criterion)


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """Bird's-eye-view corners in the camera x-z plane, counter-clockwise.

    Parameters
    ----------
    boxes : array-like of shape (..., 7)
        Rows ``(h, w, l, x, y, z, ry)``; ``l`` runs along the heading, as in the devkit.

    Returns
    -------
    corners : ndarray of shape (..., 4, 2)
        ``(x, z)`` of the four corners.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import bev_corners
    >>> bev_corners(np.array([1.5, 2.0, 4.0, 0.0, 1.0, 10.0, 0.0]))
    array([[ 2., 11.],
           [-2., 11.],
           [-2.,  9.],
           [ 2.,  9.]])
    """
    boxes = np.asarray(boxes, dtype=np.float64)
    w, l, x, z, ry = (boxes[..., i] for i in (1, 2, 3, 5, 6))
    c, s = np.cos(ry), np.sin(ry)
    u = np.array([0.5, -0.5, -0.5, 0.5])  # along l
    v = np.array([0.5, 0.5, -0.5, -0.5])  # along w
    du = l[..., None] * u
    dv = w[..., None] * v
    # the devkit's rotation [[cos, sin], [-sin, cos]] applied to (l, w) offsets
    cx = x[..., None] + c[..., None] * du + s[..., None] * dv
    cz = z[..., None] - s[..., None] * du + c[..., None] * dv
    return np.stack([cx, cz], axis=-1)


def bev_intersection(ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Area of the intersection of convex quadrilaterals, pair by pair.

    The boundary of the intersection is the part of each polygon's edges inside the other;
    Green's theorem sums ``x dy - y dx`` along those pieces. Each edge is clipped to the
    other polygon as a parameter interval, so every pair costs the same fixed-shape array
    work, with no vertex lists to compact. An edge lying on an edge of the other polygon
    counts once where both run the same way (identical boxes give back exactly their own
    area) and not at all where they touch from outside.

    Parameters
    ----------
    ca, cb : ndarray of shape (..., 4, 2)
        Counter-clockwise corners (see :func:`bev_corners`), broadcast against each other.

    Returns
    -------
    area : ndarray of shape (...)

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import bev_intersection
    >>> square = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    >>> diamond = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=float) * 1.5
    >>> float(bev_intersection(square, diamond))  # octagon: 4 - 4 * 0.5 * 0.5**2
    3.5
    >>> float(bev_intersection(square, square + [2, 0]))  # touching along an edge
    0.0
    """
    ca, cb = np.broadcast_arrays(np.asarray(ca, np.float64), np.asarray(cb, np.float64))
    shape = ca.shape[:-2]
    ca = ca.reshape(-1, 4, 2)
    origin = ca.mean(axis=1, keepdims=True)  # local coordinates keep the precision
    a = ca - origin
    b = cb.reshape(-1, 4, 2) - origin
    a_next, b_next = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    # corners carry rounding errors of their absolute coordinates: a point closer than
    # this to an edge line lies on it, so edges that meet on one line are seen as such
    tol = 64 * np.finfo(np.float64).eps * np.maximum(np.abs(ca).max(axis=(1, 2)), 1e-300)
    da = _line_distances(a, a_next, b, b_next, tol)  # a's edges against b's edge lines
    db = _line_distances(b, b_next, a, a_next, tol)
    # an edge along the other's edge line is on it whichever of the two says so: the
    # shorter edge's ends lie closer to the longer one's line than the other way round
    on_each = (da[0] == 0) & (da[1] == 0) | ((db[0] == 0) & (db[1] == 0)).transpose(0, 2, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        clip_a = _clip(a, a_next, b, b_next, da, on_each, shared=True)
        clip_b = _clip(b, b_next, a, a_next, db, on_each.transpose(0, 2, 1), shared=False)
        # where a's edge line and b's cross: one point for both polygons' pieces, so the
        # boundary closes there however ill-conditioned the crossing of near-parallel
        # lines; a corner on the other's line is that point itself
        cross = a[:, :, None, :] + clip_a[0][..., None] * (a_next - a)[:, :, None, :]
        for on, corner in ((da[1] == 0, a_next[:, :, None, :]), (da[0] == 0, a[:, :, None, :]),
                           ((db[1] == 0).transpose(0, 2, 1), b_next[:, None, :, :]),
                           ((db[0] == 0).transpose(0, 2, 1), b[:, None, :, :])):  # fmt: skip
            if on.any():  # rare: boxes in general position have no corner on a line
                cross[on] = np.broadcast_to(corner, cross.shape)[on]
        twice = _swept(a, a_next, cross, clip_a) + _swept(
            b, b_next, cross.transpose(0, 2, 1, 3), clip_b
        )
    area = np.maximum(0.5 * twice, 0.0)
    undefined = np.isnan(ca).any(axis=(1, 2)) | np.isnan(b).any(axis=(1, 2))
    return np.where(undefined, np.nan, area).reshape(shape)


def _line_distances(p0, p1, q0, q1, tol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distances (times the edge length) of both ends of every edge ``p0 -> p1`` to
    every edge line ``q0 -> q1``, shape (n, 4, 4); 0 where closer than ``tol`` (per pair)."""
    ex = (q1[..., 0] - q0[..., 0])[:, None, :]
    ey = (q1[..., 1] - q0[..., 1])[:, None, :]
    qx, qy = q0[..., 0][:, None, :], q0[..., 1][:, None, :]
    d0 = ex * (p0[..., 1][..., None] - qy) - ey * (p0[..., 0][..., None] - qx)
    d1 = ex * (p1[..., 1][..., None] - qy) - ey * (p1[..., 0][..., None] - qx)
    near = tol[:, None, None] * np.hypot(ex, ey)
    return np.where(np.abs(d0) <= near, 0.0, d0), np.where(np.abs(d1) <= near, 0.0, d1)


def _clip(p0, p1, q0, q1, d, on_each, shared: bool):
    """The part of every edge ``p0 -> p1`` inside the convex polygon with edges ``q0 -> q1``
    (inside on their left): the crossing parameter of every (edge, line) pair, the
    parameters where each edge enters and leaves and through which lines, and whether any
    of it is inside.

    ``d``: :func:`_line_distances` of the edges to the polygon's edge lines; ``on_each``:
    where an edge lies along an edge line (either one on the other). ``shared``: whether
    an edge on one of the polygon's edge lines, running the same way, counts (one of the
    two polygons must say yes, the other no).
    """
    d0, d1 = np.where(on_each, 0.0, d[0]), np.where(on_each, 0.0, d[1])
    dd = d1 - d0
    t = -d0 / dd  # where the edge crosses the line
    enter, leave = np.where(dd > 0, t, -np.inf), np.where(dd < 0, t, np.inf)
    j_in, j_out = enter.argmax(axis=2), leave.argmin(axis=2)
    t_in = np.take_along_axis(enter, j_in[..., None], axis=2)[..., 0]
    t_out = np.take_along_axis(leave, j_out[..., None], axis=2)[..., 0]
    vx, vy = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1]
    on_line = (dd == 0) & (d0 == 0)
    if shared:
        ex, ey = (q1[..., 0] - q0[..., 0])[:, None, :], (q1[..., 1] - q0[..., 1])[:, None, :]
        on_line &= vx[..., None] * ex + vy[..., None] * ey <= 0
    outside = (((dd == 0) & (d0 < 0)) | on_line).any(axis=2)
    keep = (np.maximum(t_in, 0.0) < np.minimum(t_out, 1.0)) & ~outside
    return t, t_in, t_out, j_in, j_out, keep


def _swept(p0, p1, cross, clip) -> np.ndarray:
    """Twice the signed area swept from the origin by the clipped edges (:func:`_clip`),
    each piece from its entry to its exit: an edge's own end, or the crossing ``cross``
    (edges x lines x 2) of the line it enters or leaves through."""
    _, t_in, t_out, j_in, j_out, keep = clip
    v = p1 - p0

    def at(j, t):  # the shared crossing; the edge's own where the other saw the lines parallel
        point = np.take_along_axis(cross, j[..., None, None], axis=2)[:, :, 0, :]
        return np.where(np.isfinite(point), point, p0 + t[..., None] * v)

    start = np.where((t_in > 0)[..., None], at(j_in, t_in), p0)
    end = np.where((t_out < 1)[..., None], at(j_out, t_out), p1)
    swept = start[..., 0] * end[..., 1] - start[..., 1] * end[..., 0]
    return np.where(keep, swept, 0.0).sum(axis=1)


def iou_bev(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """Rotated bird's-eye-view overlap of 3D boxes (camera x-z plane).

    Parameters
    ----------
    a, b : array-like of shape (..., 7)
        Rows ``(h, w, l, x, y, z, ry)``, broadcast against each other.
    criterion : {'union', 'a'}, default='union'
        Intersection over union, or over the footprint of ``a``.

    Returns
    -------
    overlap : ndarray

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import iou_bev
    >>> car = np.array([1.5, 1.6, 4.0, 2.0, 1.7, 20.0, 0.3])
    >>> turned = car.copy(); turned[6] += np.pi / 2
    >>> round(float(iou_bev(car, car)), 12), round(float(iou_bev(car, turned)), 4)
    (1.0, 0.25)
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    inter = bev_intersection(bev_corners(a), bev_corners(b))
    return _ratio(inter, a[..., 1] * a[..., 2], b[..., 1] * b[..., 2], criterion)


def iou_3d(a: np.ndarray, b: np.ndarray, criterion: Criterion = "union") -> np.ndarray:
    """3D overlap: BEV intersection times vertical overlap, over the union of volumes.

    Parameters
    ----------
    a, b : array-like of shape (..., 7)
        Rows ``(h, w, l, x, y, z, ry)``; a box spans ``[y - h, y]`` vertically (y down).
    criterion : {'union', 'a'}, default='union'
        Intersection over union, or over the volume of ``a``.

    Returns
    -------
    overlap : ndarray

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import iou_3d
    >>> car = np.array([1.5, 1.6, 4.0, 2.0, 1.7, 20.0, 0.3])
    >>> lifted = car.copy(); lifted[4] -= 0.75   # half its height higher
    >>> round(float(iou_3d(car, lifted)), 6)     # 0.5 / (2 - 0.5)
    0.333333
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    area = bev_intersection(bev_corners(a), bev_corners(b))
    top = np.maximum(a[..., 4] - a[..., 0], b[..., 4] - b[..., 0])
    bottom = np.minimum(a[..., 4], b[..., 4])
    inter = area * np.maximum(bottom - top, 0.0)
    vol_a = a[..., 0] * a[..., 1] * a[..., 2]
    vol_b = b[..., 0] * b[..., 1] * b[..., 2]
    return _ratio(inter, vol_a, vol_b, criterion)


def pair_overlap(
    a: np.ndarray, b: np.ndarray, metric: str, criterion: Criterion = "union"
) -> np.ndarray:
    """Overlap of aligned box pairs by metric name, 0 where undefined (NaN fields).

    Parameters
    ----------
    a, b : ndarray of shape (n, 4) for '2d', (n, 7) for 'bev' and '3d'
    metric : {'2d', 'bev', '3d'}
    criterion : {'union', 'a'}, default='union'

    Returns
    -------
    overlap : ndarray of shape (n,)

    Notes
    -----
    BEV and 3D skip pairs whose footprints lie farther apart than their half diagonals, the
    bulk of the pairs in a frame, before clipping polygons.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import pair_overlap
    >>> car = np.array([[1.5, 1.6, 4.0, 2.0, 1.7, 20.0, 0.3]])
    >>> far = car + [0, 0, 0, 30.0, 0, 0, 0]
    >>> pair_overlap(np.vstack([car, car]), np.vstack([car, far]), "3d").round(12)
    array([1., 0.])
    """
    if metric == "2d":
        return np.nan_to_num(iou_2d(a, b, criterion), nan=0.0)
    return pair_overlaps(a, b, [metric], criterion)[metric]


def pair_overlaps(
    a: np.ndarray, b: np.ndarray, metrics, criterion: Criterion = "union"
) -> dict[str, np.ndarray]:
    """:func:`pair_overlap` for several of ``'bev'``, ``'3d'`` with one polygon clipping.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.geometry import pair_overlaps
    >>> car = np.array([[1.5, 1.6, 4.0, 2.0, 1.7, 20.0, 0.3]])
    >>> lifted = car - [0, 0, 0, 0, 0.75, 0, 0]
    >>> {k: v.round(6).tolist() for k, v in pair_overlaps(car, lifted, ["bev", "3d"]).items()}
    {'bev': [1.0], '3d': [0.333333]}
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    reach = 0.5 * (np.hypot(a[:, 1], a[:, 2]) + np.hypot(b[:, 1], b[:, 2]))
    near = np.hypot(a[:, 3] - b[:, 3], a[:, 5] - b[:, 5]) <= reach
    an, bn = a[near], b[near]
    area = bev_intersection(bev_corners(an), bev_corners(bn)) if near.any() else np.zeros(0)
    out = {}
    for metric in metrics:
        if metric == "bev":
            value = _ratio(area, an[:, 1] * an[:, 2], bn[:, 1] * bn[:, 2], criterion)
        elif metric == "3d":
            top = np.maximum(an[:, 4] - an[:, 0], bn[:, 4] - bn[:, 0])
            height = np.maximum(np.minimum(an[:, 4], bn[:, 4]) - top, 0.0)
            vol_a = an[:, 0] * an[:, 1] * an[:, 2]
            vol_b = bn[:, 0] * bn[:, 1] * bn[:, 2]
            value = _ratio(area * height, vol_a, vol_b, criterion)
        else:
            raise ValueError(f"metric: got {metric!r}; expected 'bev' or '3d'")
        full = np.zeros(len(a))
        with np.errstate(invalid="ignore"):
            full[near] = np.nan_to_num(value, nan=0.0)
        out[metric] = full
    return out
