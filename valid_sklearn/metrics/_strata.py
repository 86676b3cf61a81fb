"""Strata of a KITTI evaluation: the distance band, occlusion level, truncation or height
of every ground-truth box and detection, or any column or function of the tables.

A stratum works as the devkit's difficulty levels already do: ground truth outside it is
neutral (a detection matched to it is neither a true nor a false positive), and an unmatched
detection is a false positive only in the stratum its own box falls in. A detection without
the attribute (a 2D detector's distance, a detector's occlusion) falls in every stratum, as
detections do for the devkit's occlusion and truncation limits.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..tables import KittiFormatError

__all__ = ["DEFAULT_BANDS", "STRATA", "Strata", "strata"]

#: The built-in strata.
STRATA = ("distance", "occlusion", "truncation", "height")
#: Band edges of the numeric strata: range in the ground plane (m; CLOCs' bands), KITTI's
#: truncation limits, and the 2D box heights of the difficulty levels (px).
DEFAULT_BANDS: dict[str, tuple[float, ...]] = {
    "distance": (0.0, 20.0, 40.0, np.inf),
    "truncation": (0.0, 0.15, 0.3, 0.5, 1.0),
    "height": (0.0, 25.0, 40.0, np.inf),
}
_UNITS = {"distance": " m", "height": " px", "truncation": ""}
#: a detection without the attribute: in every stratum
UNKNOWN = -1
#: a ground-truth box without it: in none
NOWHERE = -2


@dataclass
class Strata:
    """Stratum codes of every row of both tables (indices into ``names``)."""

    by: str
    names: list[str]
    gt: np.ndarray
    det: np.ndarray


def _values(by: str, table: pd.DataFrame) -> np.ndarray:
    if by == "distance":  # the box centre's range in the ground plane, as CLOCs bins it
        return np.hypot(
            table["x"].to_numpy(dtype=np.float64), table["z"].to_numpy(dtype=np.float64)
        )
    if by == "height":
        return (table["y2"] - table["y1"]).to_numpy(dtype=np.float64)
    column = {"occlusion": "occluded", "truncation": "truncated"}[by]
    values = table[column].to_numpy(dtype=np.float64)
    return np.where(values >= 0, values, np.nan)  # -1: the file said "not given"


def _band_names(by: str, edges: Sequence[float]) -> list[str]:
    unit = _UNITS.get(by, "")
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        out.append(f"{lo:g}+{unit}" if np.isinf(hi) else f"{lo:g}-{hi:g}{unit}")
    return out


def _banded(values: np.ndarray, edges: np.ndarray, missing: int) -> np.ndarray:
    code = np.searchsorted(edges, values, side="right") - 1
    code[np.isclose(values, edges[-1]) & np.isfinite(edges[-1])] = len(edges) - 2  # closed
    inside = np.isfinite(values) & (code >= 0) & (code < len(edges) - 1)
    return np.where(inside, code, np.where(np.isnan(values), missing, NOWHERE))


def _labelled(gt_labels, det_labels) -> tuple[list[str], np.ndarray, np.ndarray]:
    gt_labels, det_labels = pd.Series(gt_labels), pd.Series(det_labels)
    known = pd.concat([gt_labels, det_labels]).dropna()
    names = sorted(map(str, pd.unique(known)))
    index = pd.Index(names)
    gt = index.get_indexer(gt_labels.map(str).where(gt_labels.notna(), None))
    det = index.get_indexer(det_labels.map(str).where(det_labels.notna(), None))
    return names, np.where(gt >= 0, gt, NOWHERE), np.where(det >= 0, det, UNKNOWN)


def strata(
    by: str | Callable,
    detections: pd.DataFrame,
    ground_truth: pd.DataFrame,
    bands: Sequence[float] | None = None,
) -> Strata:
    """The stratum of every ground-truth row and detection (see the module).

    Parameters
    ----------
    by : {'distance', 'occlusion', 'truncation', 'height'}, str or callable
        A built-in stratum; a ground-truth column (its values are the strata; detections
        carry the column or fall in every stratum); or a function of a box table returning
        one label per row (``None`` / NaN: unknown).
    detections, ground_truth : DataFrame
    bands : sequence of float, default=None
        Increasing band edges of a numeric stratum (``distance``, ``truncation``,
        ``height``); ``None``: :data:`DEFAULT_BANDS`.

    Returns
    -------
    strata : Strata
    """
    if callable(by):
        labels = {}
        for table, what in ((ground_truth, "ground-truth"), (detections, "detection")):
            got = by(table)
            if np.ndim(got) != 1 or len(got) != len(table):
                raise KittiFormatError(
                    f"by: the function gave {len(got) if np.ndim(got) else 'a scalar'} labels "
                    f"for the {len(table)} {what} rows; expected one label per row"
                )
            labels[what] = got
        names, gt, det = _labelled(labels["ground-truth"], labels["detection"])
        return Strata(getattr(by, "__name__", "by"), _few(names, by), gt, det)
    if not isinstance(by, str):
        raise KittiFormatError(
            f"by: got {by!r}; expected one of {', '.join(STRATA)}, a ground-truth column or "
            "a function of a box table"
        )
    if bands is not None and by not in DEFAULT_BANDS:
        raise KittiFormatError(
            f"bands: given for by={by!r}; expected bands only with a numeric stratum "
            f"({', '.join(DEFAULT_BANDS)}): {by!r} has levels of its own"
        )
    if bands is not None and (isinstance(bands, str) or not np.ndim(bands)):
        raise KittiFormatError(
            f"bands: got {bands!r}; expected a sequence of increasing numbers, e.g. [0, 20, 40]"
        )
    if by == "occlusion":
        names = ["0", "1", "2", "3"]
        gt = _banded(_values(by, ground_truth), np.arange(5.0) - 0.5, NOWHERE)
        det = _banded(_values(by, detections), np.arange(5.0) - 0.5, UNKNOWN)
        return Strata(by, names, gt, det)
    if by in DEFAULT_BANDS:
        edges = np.asarray(DEFAULT_BANDS[by] if bands is None else bands, dtype=np.float64)
        if edges.ndim != 1 or len(edges) < 2 or not (np.diff(edges) > 0).all():
            raise KittiFormatError(
                f"bands: got {list(edges)}; expected two or more increasing band edges"
            )
        gt = _banded(_values(by, ground_truth), edges, NOWHERE)
        det = _banded(_values(by, detections), edges, UNKNOWN)
        return Strata(by, _band_names(by, edges), gt, det)
    if by not in ground_truth.columns:
        raise KittiFormatError(
            f"by: got {by!r}, which is neither a built-in stratum ({', '.join(STRATA)}) nor "
            "a ground-truth column; expected one of those or a function of a box table"
        )
    det_labels = detections[by] if by in detections.columns else [None] * len(detections)
    names, gt, det = _labelled(ground_truth[by], det_labels)
    return Strata(by, _few(names, by), gt, det)


#: More strata than this read as a column of values, not of levels: per-frame AP of KITTI
#: val (``by='frame'``, 3769 strata) is an analysis; one stratum per score is not.
MAX_STRATA = 10_000


def _few(names: list[str], by) -> list[str]:
    """Refuse a breakdown into thousands of strata (``by='score'``): a column of values needs
    bands, not one stratum per value."""
    if len(names) > MAX_STRATA:
        raise KittiFormatError(
            f"by: {getattr(by, '__name__', by)!r} gives {len(names)} strata; expected at most "
            f"{MAX_STRATA} levels (a numeric column needs a function that bins it, e.g. "
            "lambda t: pd.cut(t['score'], [0, 0.5, 1]))"
        )
    return names
