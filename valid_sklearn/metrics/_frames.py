"""Ground truth and detections of the evaluated frames as arrays sorted by frame, with the
box pairs that can match (formed in blocks, kept where some overlap can count)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from .._pairs import codes, same_key_pair_blocks
from ..geometry import pair_overlap, pair_overlaps
from ..tables import BOX_2D, BOX_3D
from ._devkit import CLASSES, MIN_HEIGHT, MIN_OVERLAP, NEIGHBOUR_CLASS


@dataclass
class _Frames:
    """Ground truth and detections sorted by frame (file order kept), with their pairs."""

    gt_type: np.ndarray  # class codes, see ``names``
    gt_alpha: np.ndarray
    gt_height: np.ndarray
    gt_occluded: np.ndarray
    gt_truncated: np.ndarray
    gt_frame: np.ndarray  # frame code (index into the evaluated frames)
    det_frame: np.ndarray
    det_type: np.ndarray
    det_alpha: np.ndarray
    det_height: np.ndarray
    det_score: np.ndarray
    pair_gt: np.ndarray
    pair_det: np.ndarray
    overlap: dict[str, np.ndarray]  # metric -> IoU per pair (0 where undefined)
    dontcare: np.ndarray  # 2D overlap over the detection's area with DontCare rows, per pair
    names: dict[str, int]  # lower-case class name -> code in gt_type and det_type
    det_order: np.ndarray  # row of the detection table behind each detection here
    gt_stratum: np.ndarray | None = None  # stratum codes (see ._strata), when stratified
    det_stratum: np.ndarray | None = None
    # memo of derived arrays (candidate sets, matching orders): both passes share them
    cache: dict = field(default_factory=dict)

    def code(self, name: str) -> int:
        """The code of a class name (any case); -1, which no box has, when absent."""
        return self.names.get(name.lower(), -1)

    def in_stratum(self, stratum: int | None):
        """Which ground truth and detections belong to ``stratum`` (``None``: all);
        detections without the attribute (code -1) belong to every stratum."""
        if stratum is None:
            return np.ones(len(self.gt_type), bool), np.ones(len(self.det_type), bool)
        return self.gt_stratum == stratum, (self.det_stratum == stratum) | (self.det_stratum == -1)


def _type_codes(*columns: pd.Series) -> tuple[list[np.ndarray], dict[str, int]]:
    """Integer codes of lower-cased class names, shared by the columns.

    A table has few distinct names: they are factorised first and only those lowered.
    """
    names: dict[str, int] = {}
    out = []
    for column in columns:
        code, uniques = pd.factorize(column)
        lowered = [names.setdefault(str(n).lower(), len(names)) for n in uniques]
        out.append(np.asarray(lowered, dtype=np.int64)[code] if len(code) else code)
    return out, names


def in_scope(table: pd.DataFrame, frames: pd.Index) -> pd.DataFrame:
    """The rows of the given frames (the table itself when that is all of them)."""
    inside = codes(table["frame"], frames) >= 0
    return table if inside.all() else table[inside]


def _rows(table: pd.DataFrame, rows: np.ndarray, cols: Sequence[str]) -> np.ndarray:
    """Some rows of some columns as one float array, no other copy of the table made."""
    return np.column_stack([table[c].to_numpy(dtype=np.float64)[rows] for c in cols])


def prepare(
    det: pd.DataFrame,
    gt: pd.DataFrame,
    frames: Sequence[str],
    geometric: Iterable[str],
    classes: Sequence[str] = CLASSES,
    max_pairs: int | None = None,
) -> _Frames:
    """A chunk of frames ready for both passes: its detections and ground truth in frame
    order, their class codes and, for the ``geometric`` metrics, their box pairs (formed in
    blocks of at most ``max_pairs``)."""
    index = pd.Index(frames)
    gt_code, det_code = codes(gt["frame"], index), codes(det["frame"], index)
    gt_order = np.argsort(gt_code, kind="stable")
    det_order = np.argsort(det_code, kind="stable")
    gt_code, det_code = gt_code[gt_order], det_code[det_order]
    (gt_type, det_type), names = _type_codes(gt["type"], det["type"])
    gt_type, det_type = gt_type[gt_order], det_type[det_order]

    def det_rows(cols, idx=None):  # detections in frame order, gathered block by block
        return _rows(det, det_order if idx is None else det_order[idx], cols)

    def gt_rows(cols):
        return _rows(gt, gt_order, cols)

    geometric = list(geometric)
    box_g = gt_rows(BOX_2D)
    b3_g = gt_rows(BOX_3D) if geometric else None
    det_height = np.trunc(np.abs(det_rows(["y2"])[:, 0] - det_rows(["y1"])[:, 0]))  # int32
    # BEV and 3D matter only between ground truth of an evaluated class (or its neighbour;
    # DontCare has no 3D extent) and a detection that can match it: one of that class, or
    # one too small for every difficulty, which is neutral whatever its class
    by_code = np.zeros(len(names) + 1, dtype=bool)  # the last slot for absent (-1)
    own = by_code.copy()
    own[[names[c.lower()] for c in classes if c.lower() in names]] = True
    can_match = own[det_type] | (det_height < max(MIN_HEIGHT))
    near = list(classes) + [NEIGHBOUR_CLASS[c] for c in classes if c in NEIGHBOUR_CLASS]
    gt_near = by_code.copy()
    gt_near[[names[c.lower()] for c in near if c.lower() in names]] = True
    dontcare_code = names.get("dontcare", -1)
    # a pair matters only where some overlap exceeds the lowest class threshold: the pairs
    # are formed in blocks and only those kept, so no frame's full pair list is ever held
    lowest = min((MIN_OVERLAP[c] for c in classes), default=1.0)
    kept: dict[str, list[np.ndarray]] = {k: [] for k in ["gt", "det", "2d", "dc", *geometric]}
    # ground truth by ground truth, detections in file order inside each: the devkit's loops
    for pg, pd_ in same_key_pair_blocks(gt_code, det_code, max_pairs):
        box_d = det_rows(BOX_2D, pd_)
        ov = {"2d": pair_overlap(box_d, box_g[pg], "2d")}
        dc = np.zeros(len(pg))
        is_dc = gt_type[pg] == dontcare_code
        dc[is_dc] = pair_overlap(box_d[is_dc], box_g[pg[is_dc]], "2d", criterion="a")
        keep = (ov["2d"] > lowest) | (dc > lowest)
        if geometric:
            geo = np.flatnonzero(can_match[pd_] & gt_near[gt_type[pg]])
            b3_d = det_rows(BOX_3D, pd_[geo])
            for metric, values in pair_overlaps(b3_d, b3_g[pg[geo]], geometric).items():
                ov[metric] = np.zeros(len(pg))
                ov[metric][geo] = values
                keep |= ov[metric] > lowest
        for name, values in (("gt", pg), ("det", pd_), ("dc", dc), *ov.items()):
            kept[name].append(values[keep])
    joined = {
        k: np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k in ("gt", "det") else float)
        for k, v in kept.items()
    }
    return _Frames(
        gt_type=gt_type,
        gt_alpha=gt_rows(["alpha"])[:, 0],
        gt_height=box_g[:, 3] - box_g[:, 1],
        gt_occluded=gt_rows(["occluded"])[:, 0],
        gt_truncated=gt_rows(["truncated"])[:, 0],
        gt_frame=gt_code,
        det_frame=det_code,
        det_type=det_type,
        det_alpha=det_rows(["alpha"])[:, 0],
        det_height=det_height,
        det_score=det_rows(["score"])[:, 0],
        pair_gt=joined["gt"],
        pair_det=joined["det"],
        overlap={m: joined[m] for m in ["2d", *geometric]},
        dontcare=joined["dc"],
        names=names,
        det_order=det_order,
        gt_stratum=gt_rows(["_stratum"])[:, 0].astype(np.int64) if "_stratum" in gt else None,
        det_stratum=(det_rows(["_stratum"])[:, 0].astype(np.int64) if "_stratum" in det else None),
    )


def _rescored(data: _Frames, scores: np.ndarray) -> _Frames:
    """The same boxes and pairs with other detection scores (in table row order): only the
    score-free part of the memo (candidate sets) carries over."""
    cache = {k: v for k, v in data.cache.items() if isinstance(k[0], str)}
    return replace(data, det_score=scores[data.det_order], cache=cache)


def _frame_chunks(det, gt, frames: Sequence[str], max_boxes: int | None) -> list[list[str]]:
    """Consecutive frames holding about ``max_boxes`` detections and labels each."""
    if max_boxes is None or len(det) + len(gt) <= max_boxes:
        return [list(frames)]
    index = pd.Index(frames)
    per_frame = np.bincount(codes(det["frame"], index), minlength=len(frames)) + np.bincount(
        codes(gt["frame"], index), minlength=len(frames)
    )
    cut = np.cumsum(per_frame) // max(int(max_boxes), 1)
    return [list(index[cut == k]) for k in np.unique(cut)]


def _chunk_data(det, gt, chunk: Sequence[str], geometric, classes, max_pairs) -> _Frames:
    """The arrays of one chunk of frames."""
    keep = pd.Index(chunk)
    return prepare(in_scope(det, keep), in_scope(gt, keep), chunk, geometric, classes, max_pairs)
