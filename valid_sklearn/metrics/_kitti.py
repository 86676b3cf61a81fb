"""KITTI object-detection average precision, as the official devkit computes it.

Semantics follow ``evaluate_object.cpp`` (2019, 41 recall positions). The devkit walks every
frame 42 times per (class, metric, difficulty) and matches detections greedily, ground truth
by ground truth. Here the same greedy matching runs as a *wavefront*: step ``r`` handles the
``r``-th matchable ground-truth box of every frame at once, for all 41 score thresholds at
once, so Python loops over ranks (a few dozen), never over boxes or frames.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from .._pairs import codes, same_key_pair_blocks
from .._progress import progress_bar
from ..geometry import pair_overlap, pair_overlaps
from ..tables import BOX_2D, BOX_3D, KittiFormatError, known_frames, validate_table

__all__ = ["kitti_evaluate", "kitti_evaluate_scorings", "METRICS", "CLASSES", "DIFFICULTIES"]

CLASSES: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")
METRICS: tuple[str, ...] = ("2d", "bev", "3d", "aos")
DIFFICULTIES: tuple[str, ...] = ("easy", "moderate", "hard")
#: Minimum 2D box height in pixels, maximum occlusion level and truncation per difficulty.
MIN_HEIGHT: tuple[int, ...] = (40, 25, 25)
MAX_OCCLUSION: tuple[int, ...] = (0, 1, 2)
MAX_TRUNCATION: tuple[float, ...] = (0.15, 0.3, 0.5)
#: Overlap a match must exceed (strictly), per class, the same for 2D, BEV and 3D.
MIN_OVERLAP: dict[str, float] = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}
#: Ground-truth classes that neither count nor penalise a detection of the key class.
NEIGHBOUR_CLASS: dict[str, str] = {"Car": "Van", "Pedestrian": "Person_sitting"}
#: Ground-truth columns the difficulties are read from.
_GT_DIFFICULTY = ("truncated", "occluded")
N_SAMPLE_PTS = 41
R40 = slice(1, N_SAMPLE_PTS)
R11 = slice(0, N_SAMPLE_PTS, 4)
RESULT_COLUMNS = [
    "class",
    "metric",
    "difficulty",
    "ap_r11",
    "ap_r40",
    "n_gt",
    "tp",
    "fp",
    "fn",
    "precision",
]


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
    # memo of derived arrays (candidate sets, matching orders): both passes share them
    cache: dict = field(default_factory=dict)

    def code(self, name: str) -> int:
        """The code of a class name (any case); -1, which no box has, when absent."""
        return self.names.get(name.lower(), -1)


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


def _in_scope(table: pd.DataFrame, frames: pd.Index) -> pd.DataFrame:
    """The rows of the given frames (the table itself when that is all of them)."""
    inside = codes(table["frame"], frames) >= 0
    return table if inside.all() else table[inside]


def _rows(table: pd.DataFrame, rows: np.ndarray, cols: Sequence[str]) -> np.ndarray:
    """Some rows of some columns as one float array, no other copy of the table made."""
    return np.column_stack([table[c].to_numpy(dtype=np.float64)[rows] for c in cols])


def _prepare(
    det: pd.DataFrame,
    gt: pd.DataFrame,
    frames: Sequence[str],
    geometric: Iterable[str],
    classes: Sequence[str] = CLASSES,
    max_pairs: int | None = None,
) -> _Frames:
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
    )


def _rescored(data: _Frames, scores: np.ndarray) -> _Frames:
    """The same boxes and pairs with other detection scores (in table row order): only the
    score-free part of the memo (candidate sets) carries over."""
    cache = {k: v for k, v in data.cache.items() if isinstance(k[0], str)}
    return replace(data, det_score=scores[data.det_order], cache=cache)


def _ignored(data: _Frames, cls: str, difficulty: int) -> tuple[np.ndarray, np.ndarray]:
    """The devkit's ``cleanData``: -1 other class, 1 neutral, 0 evaluated."""
    own = data.gt_type == data.code(cls)
    neighbour = data.gt_type == data.code(NEIGHBOUR_CLASS.get(cls, "\0"))
    hard = (
        (data.gt_occluded > MAX_OCCLUSION[difficulty])
        | (data.gt_truncated > MAX_TRUNCATION[difficulty])
        | (data.gt_height <= MIN_HEIGHT[difficulty])
    )
    ignored_gt = np.where(own & ~hard, 0, np.where(neighbour | own, 1, -1)).astype(np.int8)
    # a too-small box is neutral whatever its class, as in the devkit
    own_det = np.where(data.det_type == data.code(cls), 0, -1)
    ignored_det = np.where(data.det_height < MIN_HEIGHT[difficulty], 1, own_det)
    return ignored_gt, ignored_det.astype(np.int8)


def _wavefront(pair_gt, pair_det, key, avail, gt_frame, n_det):
    """Greedy assignment, ground truth by ground truth in each frame, for T settings at once.

    Each ground-truth box takes, among its still unassigned candidates available at a
    setting, the one with the largest ``key`` (the first in file order on ties).

    Returns the chosen pair per (setting, candidate group) or -1, and the group's gt index.
    """
    n_set = avail.shape[0]
    starts = (
        np.flatnonzero(np.r_[True, pair_gt[1:] != pair_gt[:-1]])
        if len(pair_gt)
        else np.empty(0, dtype=np.int64)
    )
    group_gt = pair_gt[starts]
    group = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(pair_gt)]))
    frame = gt_frame[group_gt]
    first_of_frame = (
        np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
        if len(frame)
        else np.empty(0, dtype=np.int64)
    )
    rank = np.arange(len(frame)) - np.repeat(
        first_of_frame, np.diff(np.r_[first_of_frame, len(frame)])
    )
    pair_rank = rank[group]
    chosen = np.full((n_set, len(starts)), -1)
    assigned = np.zeros((n_set, n_det), dtype=bool)
    by_rank = np.argsort(pair_rank, kind="stable")
    bounds = np.searchsorted(pair_rank[by_rank], np.arange(rank.max(initial=-1) + 2))
    for r in range(len(bounds) - 1):
        p = by_rank[bounds[r] : bounds[r + 1]]  # pairs of rank-r gt boxes, grouped by gt
        g = group[p]
        seg = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
        free = avail[:, p] & ~assigned[:, pair_det[p]]
        k = np.where(free, key[p], -np.inf)
        best = np.maximum.reduceat(k, seg, axis=1)
        seg_of = np.repeat(np.arange(len(seg)), np.diff(np.r_[seg, len(p)]))
        hit = free & (k == best[:, seg_of])
        pos = np.where(hit, np.arange(len(p)), len(p))
        win = np.minimum.reduceat(pos, seg, axis=1)
        ok = win < len(p)
        t_idx, s_idx = np.nonzero(ok)
        winner = p[win[t_idx, s_idx]]
        chosen[t_idx, g[seg[s_idx]]] = winner
        assigned[t_idx, pair_det[winner]] = True
    return chosen, group_gt


def _thresholds(scores: np.ndarray, n_gt: int) -> np.ndarray:
    """The devkit's ``getThresholds``: scores closest to recall 0, 1/40, ..., 1."""
    v = np.sort(scores)[::-1]
    n = len(v)
    if n == 0 or n_gt == 0:
        return v[:0]
    idx = np.arange(n)
    left = (idx + 1) / float(n_gt)
    right = np.where(idx < n - 1, (idx + 2) / float(n_gt), left)
    out, i, current = [], 0, 0.0
    while i < n and len(out) < N_SAMPLE_PTS:
        take = ~((right[i:] - current) < (current - left[i:])) | (idx[i:] == n - 1)
        i += int(np.argmax(take))
        out.append(v[i])
        current += 1.0 / (N_SAMPLE_PTS - 1.0)
        i += 1
    return np.array(out)


def _interpolated(values: np.ndarray, n_thresholds: int) -> np.ndarray:
    curve = np.zeros(N_SAMPLE_PTS)
    curve[:n_thresholds] = np.nan_to_num(values)
    # interpolated precision: the running maximum from the right
    curve[:n_thresholds] = np.maximum.accumulate(curve[::-1])[::-1][:n_thresholds]
    return curve


@dataclass
class _Candidates:
    """The pairs one (class, metric, difficulty) may match, and who counts.

    ``group`` names the pair set: moderate and hard share it (same minimum height), and so
    do 2D and AOS, so their matchings are ordered once.
    """

    ignored_gt: np.ndarray
    ignored_det: np.ndarray
    n_gt: int
    overlap: np.ndarray  # per candidate pair
    pg: np.ndarray
    pd: np.ndarray
    group: tuple


def _candidates(data: _Frames, cls: str, metric: str, difficulty: int) -> _Candidates:
    ov_metric = "2d" if metric == "aos" else metric
    key = ("candidates", cls, ov_metric, difficulty)
    if key not in data.cache:
        ignored_gt, ignored_det = _ignored(data, cls, difficulty)
        # which pairs may match depends on the class and the minimum height only
        group = ("pairs", cls, ov_metric, MIN_HEIGHT[difficulty])
        if group not in data.cache:
            ov = data.overlap[ov_metric]
            cand = np.flatnonzero(
                (ov > MIN_OVERLAP[cls])
                & (ignored_gt[data.pair_gt] != -1)
                & (ignored_det[data.pair_det] != -1)
            )
            data.cache[group] = (data.pair_gt[cand], data.pair_det[cand], ov[cand])
        pg, pd_, ov = data.cache[group]
        n_gt = int((ignored_gt == 0).sum())
        data.cache[key] = _Candidates(ignored_gt, ignored_det, n_gt, ov, pg, pd_, group)
    return data.cache[key]


@dataclass
class _Order:
    """The level-free part of a greedy matching (see :func:`_matches`)."""

    score: np.ndarray  # per exclusive record: its score, the running maximum before it
    before: np.ndarray  # (-inf for a gt's first record)
    gt: np.ndarray
    det: np.ndarray
    contested: np.ndarray  # candidate pairs of ground truth sharing a candidate
    key: np.ndarray  # their keys


def _order(data: _Frames, c: _Candidates, by: str) -> _Order:
    """Candidates ordered for matching by score (pass 1) or by overlap (pass 2), once."""
    cache_key = (c.group, by)
    if cache_key in data.cache:
        return data.cache[cache_key]
    pg, pd_ = c.pg, c.pd
    score = data.det_score
    # largest overlap among evaluated detections, else any too-small one (it absorbs the
    # ground truth without counting)
    key = score[pd_] if by == "score" else np.where(c.ignored_det[pd_] == 0, c.overlap, -1.0)
    shared = np.bincount(pd_, minlength=len(score))[pd_] > 1
    contested = np.zeros(len(data.gt_frame), dtype=bool)
    contested[pg[shared]] = True
    mine = ~contested[pg]
    # the exclusive part: candidates by gt, best key first, file order on ties (the pairs
    # come in file order and lexsort is stable)
    sub = np.flatnonzero(mine)
    order = sub[np.lexsort((-key[sub], pg[sub]))]
    g, s = pg[order], score[pd_[order]]
    first = np.r_[True, g[1:] != g[:-1]] if len(g) else np.zeros(0, dtype=bool)
    values, rank = np.unique(s, return_inverse=True)
    # running maximum of the score rank inside each gt: gt-major offsets keep gts apart
    tagged = np.cumsum(first) * (len(values) + 1) + rank.ravel()
    best = np.maximum.accumulate(tagged) if len(tagged) else tagged
    before = np.r_[-1, best[:-1]]
    record = first | (tagged > before)
    prev = values[(before[record] % (len(values) + 1)).clip(0, len(values) - 1)]
    out = _Order(
        score=s[record],
        before=np.where(first[record], -np.inf, prev),
        gt=g[record],
        det=pd_[order[record]],
        contested=np.flatnonzero(~mine),
        key=key[~mine],
    )
    data.cache[cache_key] = out
    return out


def _matches(data: _Frames, c: _Candidates, by: str, levels: np.ndarray):
    """Greedy matching of one candidate set at every score level, as sparse records.

    At level ``j`` only detections scoring ``>= levels[j]`` (non-increasing) take part.
    Returns ``lo, hi, gt, det``: ground truth ``gt`` holds detection ``det`` at the levels
    ``lo <= j < hi``.

    A ground truth whose candidates no other ground truth shares (nearly all) takes the first
    of them in (key, file order) that is available, so it changes hands only where the
    running maximum of the scores in that order rises: each such candidate is one record
    holding from its score down to that running maximum. Ground truth sharing a candidate
    runs the wavefront.
    """
    o = _order(data, c, by)
    falling = -np.asarray(levels, dtype=np.float64)  # ascending, for searchsorted
    lo = np.searchsorted(falling, -o.score, side="left")
    # held down to the levels the earlier candidates reach; a gt's first: every level
    hi = np.where(o.before == -np.inf, len(levels), np.searchsorted(falling, -o.before, "left"))
    parts = [(lo, hi, o.gt, o.det)]
    if len(o.contested):
        p = o.contested
        avail = data.det_score[c.pd[p]][None, :] >= np.asarray(levels)[:, None]
        dets, local = np.unique(c.pd[p], return_inverse=True)
        chosen, group_gt = _wavefront(
            c.pg[p], local.ravel(), o.key, avail, data.gt_frame, len(dets)
        )
        j, k = np.nonzero(chosen >= 0)
        parts.append((j, j + 1, group_gt[k], c.pd[p[chosen[j, k]]]))
    return tuple(np.concatenate(x) for x in zip(*parts))


def _at_levels(lo: np.ndarray, hi: np.ndarray, n_levels: int) -> np.ndarray:
    """Which records hold at each level: a (levels, records) mask."""
    j = np.arange(n_levels)[:, None]
    return (lo[None, :] <= j) & (j < hi[None, :])


def _tp_scores(data: _Frames, cls: str, metric: str, difficulty: int) -> tuple[np.ndarray, int]:
    """Pass 1: each ground truth keeps its highest-scoring candidate; the scores of the true
    positives (they give the thresholds) and the evaluated ground-truth count."""
    c = _candidates(data, cls, metric, difficulty)
    _, _, gt, det = _matches(data, c, "score", np.array([-np.inf]))
    tp = (c.ignored_gt[gt] == 0) & (c.ignored_det[det] == 0)
    return data.det_score[det[tp]], c.n_gt


def _threshold_counts(
    data: _Frames,
    cls: str,
    metric: str,
    difficulty: int,
    thresholds: np.ndarray,
    aos: bool,
    n_frames: int | None = None,
) -> dict[str, np.ndarray]:
    """Pass 2 at every threshold and once more with every detection (the counts reported).

    Returns additive counts: ``tp``, ``fp``, ``found`` (length T + 1), ``sim`` (AOS
    similarity sums, length T) and ``n_gt``: sums over frame chunks give the whole. With
    ``n_frames``, also ``tp_frame`` and ``fp_frame``: the same ``tp`` and ``fp`` split by
    frame, shape (T + 1, n_frames), for resampling frames.
    """
    c = _candidates(data, cls, metric, difficulty)
    score = data.det_score
    levels = np.r_[thresholds, -np.inf]
    lo, hi, gt, det = _matches(data, c, "overlap", levels)
    held = _at_levels(lo, hi, len(levels))
    evaluated = c.ignored_gt[gt] == 0
    is_tp = evaluated & (c.ignored_det[det] == 0)
    # DontCare regions have no 3D extent: the devkit's placeholder boxes overlap nothing in
    # BEV or 3D, so they rescue detections only on the image
    in_dontcare = np.zeros(len(score), dtype=bool)
    if metric in ("2d", "aos"):
        in_dontcare[data.pair_det[data.dontcare > MIN_OVERLAP[cls]]] = True
    open_det = (c.ignored_det == 0) & ~in_dontcare
    # a detection goes to one ground truth at most per level: open ones not held are FPs
    falling = np.sort(-score[open_det])
    n_open = np.searchsorted(falling, -levels, side="right")
    out = {
        "tp": (held & is_tp).sum(axis=1),
        "fp": n_open - (held & open_det[det]).sum(axis=1),
        "found": (held & evaluated).sum(axis=1),
        "n_gt": np.int64(c.n_gt),
    }
    if aos:
        with np.errstate(invalid="ignore"):
            sim = (1.0 + np.cos(data.gt_alpha[gt] - data.det_alpha[det])) / 2.0
        out["sim"] = np.where(held[:-1] & is_tp, sim, 0.0).sum(axis=1)
    if n_frames is not None:
        shape = (len(levels), n_frames)

        def per_frame(level, frame):
            return np.bincount(level * n_frames + frame, minlength=len(levels) * n_frames)

        level, rec = np.nonzero(held & is_tp)
        out["tp_frame"] = per_frame(level, data.gt_frame[gt[rec]]).reshape(shape)
        # an open detection counts from the first level its score reaches, down to -inf
        mine = np.flatnonzero(open_det)
        first = np.searchsorted(-levels, -score[mine], side="left")
        opened = per_frame(first, data.det_frame[mine]).reshape(shape).cumsum(axis=0)
        level, rec = np.nonzero(held & open_det[det])
        out["fp_frame"] = opened - per_frame(level, data.det_frame[det[rec]]).reshape(shape)
    return out


def _curves(totals: Mapping[str, np.ndarray], metric: str, n_thresholds: int) -> dict:
    """Precision (and AOS) curves, and the devkit's counts, from summed pass-2 counts."""
    tps, fps = totals["tp"][:-1], totals["fp"][:-1]
    curves = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        if "sim" in totals:
            curves["aos"] = _interpolated(totals["sim"] / (tps + fps), n_thresholds)
        if metric != "aos":
            curves[metric] = _interpolated(tps / (tps + fps), n_thresholds)
    n_gt = int(totals["n_gt"])
    counts = {
        "tp": int(totals["tp"][-1]),
        "fp": int(totals["fp"][-1]),
        "fn": n_gt - int(totals["found"][-1]),
    }
    return {"curves": curves, "n_gt": n_gt, "counts": counts}


@dataclass
class _Plan:
    """What one evaluation computes: the requested rows and the matchings behind them.

    A unit ``(class, metric, difficulty, aos)`` is one matching; AOS matches exactly as 2D
    does, so a 2D unit with ``aos`` gives both curves.
    """

    classes: list[str]
    jobs: list[tuple[str, str, int]]
    units: list[tuple[str, str, int, bool]]
    geometric: list[str]


def _detection_flags(det: pd.DataFrame, classes: Sequence[str]) -> dict:
    """What the detections allow: per class and metric, and whether AOS is defined."""
    return {
        "wanted": _evaluated_classes(det, classes),
        "alpha_finite": bool(np.isfinite(det["alpha"].to_numpy()).all()),
        "n_det": len(det),
    }


def _merge_flags(parts: Sequence[dict]) -> dict:
    """Flags of a whole table from those of its chunks."""
    first = parts[0]["wanted"]
    wanted = {
        cls: {m: any(p["wanted"][cls][m] for p in parts) for m in first[cls]} for cls in first
    }
    return {
        "wanted": wanted,
        "alpha_finite": all(p["alpha_finite"] for p in parts),
        "n_det": sum(p["n_det"] for p in parts),
    }


def _plan(flags: dict, classes: Sequence[str], metrics: Sequence[str]) -> _Plan:
    compute_aos = flags["alpha_finite"] and flags["n_det"] > 0
    jobs = []
    for cls in classes:
        for m in metrics:
            wanted = flags["wanted"][cls]
            if (wanted["2d"] and compute_aos) if m == "aos" else wanted[m]:
                jobs.extend((cls, m, d) for d in range(len(DIFFICULTIES)))
    asked = set(jobs)
    units = []
    for cls, m, d in jobs:
        both = (cls, "2d", d) in asked and (cls, "aos", d) in asked
        if m == "aos" and both:
            continue  # computed with 2D
        units.append((cls, m, d, m == "aos" or (m == "2d" and both)))
    geometric = [m for m in ("bev", "3d") if any(j[1] == m for j in jobs)]
    return _Plan(list(classes), jobs, units, geometric)


def _pass1(data: _Frames, plan: _Plan) -> list[tuple[np.ndarray, int]]:
    return [_tp_scores(data, cls, m, d) for cls, m, d, _ in plan.units]


def _pass2(
    data: _Frames, plan: _Plan, thresholds: Sequence[np.ndarray], n_frames: int | None = None
) -> list[dict]:
    return [
        _threshold_counts(data, cls, m, d, t, aos, n_frames)
        for (cls, m, d, aos), t in zip(plan.units, thresholds)
    ]


def _add(a: list[dict], b: list[dict]) -> list[dict]:
    """Counts of two chunks: sums, and per-frame counts side by side (chunks are disjoint)."""
    return [
        {k: np.hstack([x[k], y[k]]) if k.endswith("_frame") else x[k] + y[k] for k in x}
        for x, y in zip(a, b)
    ]


def _frame_counts(plan: _Plan, thresholds, totals, frames: Sequence[str]) -> dict:
    """Per-frame TP/FP counts of every non-AOS row: (class, metric, difficulty) ->
    ``{'tp', 'fp'}`` of shape (T + 1, n_frames) and the evaluated ``frames``."""
    out = {}
    for (cls, m, d, _), t, tot in zip(plan.units, thresholds, totals):
        if m != "aos" and "tp_frame" in tot:
            out[(cls, m, DIFFICULTIES[d])] = {
                "tp": tot["tp_frame"],
                "fp": tot["fp_frame"],
                "n_thresholds": len(t),
                "frames": list(frames),
            }
    return out


def _thresholds_of(parts: Sequence[list[tuple[np.ndarray, int]]]) -> list[np.ndarray]:
    """The 41 thresholds of every unit from the TP scores of all chunks (order-free)."""
    out = []
    for unit in zip(*parts):
        scores = np.concatenate([s for s, _ in unit]) if unit else np.zeros(0)
        out.append(_thresholds(scores, sum(n for _, n in unit)))
    return out


def _results(plan: _Plan, thresholds: Sequence[np.ndarray], totals: Sequence[dict]):
    done = {}
    for (cls, m, d, _), t, tot in zip(plan.units, thresholds, totals):
        res = _curves(tot, m, len(t))
        for metric, curve in res["curves"].items():
            done[(cls, metric, d)] = (curve, res["n_gt"], res["counts"])
    rows = []
    for cls, m, d in plan.jobs:
        curve, n_gt, counts = done[(cls, m, d)]
        rows.append(
            {
                "class": cls,
                "metric": m,
                "difficulty": DIFFICULTIES[d],
                "ap_r11": 100.0 * curve[R11].mean(),
                "ap_r40": 100.0 * curve[R40].mean(),
                "n_gt": n_gt,
                **counts,
                "precision": curve,
            }
        )
    return pd.DataFrame(rows, columns=RESULT_COLUMNS)


def _evaluated_classes(det: pd.DataFrame, classes: Sequence[str]) -> dict[str, dict[str, bool]]:
    """Which metrics each class gets: the devkit evaluates only what was detected."""
    (typ,), names = _type_codes(det["type"])
    x, y, z = (det[c].to_numpy() for c in ("x", "y", "z"))
    h, w, l = (det[c].to_numpy() for c in ("h", "w", "l"))
    ground = np.isfinite(x) & np.isfinite(z) & (w > 0) & (l > 0)
    box3d = ground & np.isfinite(y) & (h > 0)
    out = {}
    for cls in classes:
        mine = typ == names.get(cls.lower(), -1)
        out[cls] = {
            "2d": bool((mine & (det["x1"].to_numpy() >= 0)).any()),
            "bev": bool((mine & ground).any()),
            "3d": bool((mine & box3d).any()),
        }
    return out


def kitti_evaluate(
    detections: pd.DataFrame,
    ground_truth: pd.DataFrame,
    frames: Iterable[str] | None = None,
    classes: Iterable[str] | None = None,
    metrics: Iterable[str] = METRICS,
    *,
    progress: bool | None = None,
    max_boxes: int | None = 500_000,
) -> pd.DataFrame:
    """KITTI average precision of detections, as the official devkit computes it.

    Parameters
    ----------
    detections : DataFrame
        Box table with scores (see :mod:`valid_sklearn.tables`). 2D boxes are needed; BEV and
        3D need ``h, w, l, x, y, z, ry``; AOS needs ``alpha`` on every row.
    ground_truth : DataFrame
        KITTI labels as box table (DontCare, Van, Person_sitting rows included).
    frames : iterable of str, default=None
        The evaluated frames: their ground truth counts, found or missed, and detections of
        other frames are out of scope. ``None``: every frame the ground truth knows.
    classes : iterable of str, default=None
        Among ``'Car', 'Pedestrian', 'Cyclist'``; ``None`` means all three. A class is
        evaluated for a metric only when some detection of it is valid for that metric.
    metrics : iterable of str, default=('2d', 'bev', '3d', 'aos')
        AOS is reported only when every detection carries an orientation (``alpha``).
    progress : bool, default=None
        Show a progress bar over the chunks (when there are several); ``None``: as
        ``$VALID_SKLEARN_PROGRESS`` says (``0`` or ``1``), else on a terminal only.
    max_boxes : int or None, default=500_000
        Bounded memory: frames are evaluated in chunks of about this many detections and
        labels, in two passes (the true positives' scores give the 41 thresholds, then the
        counts at those thresholds are summed), and the box pairs of a frame are formed in
        blocks of at most this many, keeping only pairs that overlap enough to match. A
        single frame with millions of boxes therefore runs in bounded memory too. The
        result is the same as in one piece (integer counts; AOS similarity sums may differ
        in the last bits). ``None``: one piece.

    Returns
    -------
    results : DataFrame
        One row per evaluated (class, metric, difficulty), columns ``class, metric,
        difficulty, ap_r11, ap_r40`` (percent, as the devkit prints), ``n_gt`` (the
        ground-truth count behind the recall), ``tp, fp, fn`` (the devkit's counts with every
        detection kept, whatever its score) and ``precision`` (the 41 interpolated
        precisions, or orientation similarities for AOS, at recall 0, 1/40, ..., 1).

    Raises
    ------
    KittiFormatError
        If a table breaks the schema, the ground truth lacks ``truncated`` or ``occluded``,
        a requested frame has no ground truth, or an unknown class or metric is asked for.

    See Also
    --------
    KittiAPScorer : The same evaluation as a scikit-learn scorer.

    Notes
    -----
    Difficulty filters (minimum height 40/25/25 px, occlusion 0/1/2, truncation
    0.15/0.3/0.5), neighbouring classes (Van for Car, Person_sitting for Pedestrian) that
    neither count nor penalise, DontCare regions that absorb detections they cover by more
    than the class overlap (intersection over detection area), strict ``overlap >
    min_overlap`` (Car 0.7, Pedestrian and Cyclist 0.5), score thresholds taken from the true
    positives at 41 recall positions and precision interpolated as a running maximum. AP R40
    averages positions 1..40, AP R11 positions 0, 4, ..., 40.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.metrics import kitti_evaluate
    >>> data = load_kitti_val()
    >>> res = kitti_evaluate(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"])
    >>> res[["class", "metric", "difficulty", "ap_r11", "ap_r40"]].round(2)
      class metric difficulty  ap_r11  ap_r40
    0   Car     3d       easy   87.89   90.85
    1   Car     3d   moderate   78.34   82.29
    2   Car     3d       hard   77.38   77.72
    """
    return _evaluate(detections, ground_truth, frames, classes, metrics, progress, max_boxes)[0][0]


def kitti_evaluate_scorings(
    detections: pd.DataFrame,
    ground_truth: pd.DataFrame,
    scorings: Sequence[np.ndarray],
    frames: Iterable[str] | None = None,
    classes: Iterable[str] | None = None,
    metrics: Iterable[str] = ("3d",),
    *,
    max_boxes: int | None = 500_000,
) -> list[pd.DataFrame]:
    """:func:`kitti_evaluate` of the same boxes ranked by several scorings.

    The box pairs and their overlaps do not depend on the scores, so they are formed once
    (when the table fits in one chunk of ``max_boxes``) and every scoring only reruns the
    matching: the fusion rules a verifier chooses between are raced this way.

    Parameters
    ----------
    detections, ground_truth, frames, classes, metrics, max_boxes
        As :func:`kitti_evaluate` (``detections['score']`` is not used).
    scorings : sequence of ndarray of shape (n_detections,)
        Finite scores, one per row of ``detections``, for each ranking.

    Returns
    -------
    results : list of DataFrame
        ``kitti_evaluate(detections.assign(score=s), ...)`` for every ``s`` in ``scorings``.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.metrics import kitti_evaluate_scorings
    >>> data = load_kitti_val()
    >>> det = data.lidar["pointgnn"]
    >>> own, flat = kitti_evaluate_scorings(  # its own scores, and one score for all
    ...     det, data.ground_truth, [det["score"].to_numpy(), 0 * det["score"].to_numpy()])
    >>> own["ap_r40"].round(2).tolist(), flat["ap_r40"].round(2).tolist()
    ([90.85, 82.29, 77.72], [62.78, 56.5, 58.45])
    """
    det = validate_table(detections, require_score=True, name="detections")
    arrays = []
    for k, s in enumerate(scorings):
        s = np.asarray(s, dtype=np.float64)
        if s.shape != (len(det),) or not np.isfinite(s).all():
            raise ValueError(
                f"scorings[{k}]: expected {len(det)} finite scores (one per detection); got "
                f"shape {s.shape}" + ("" if s.shape != (len(det),) else " with non-finite values")
            )
        arrays.append(s)
    results = _evaluate(
        det, ground_truth, frames, classes, metrics, False, max_boxes, arrays, validated=True
    )
    return [table for table, _ in results]


def resampled_ap(counts: Mapping, weights: np.ndarray) -> np.ndarray:
    """AP R40 (percent) of one evaluated row with its frames reweighted.

    ``counts`` is one entry of the per-frame counts of an evaluation (TP and FP per
    threshold and frame); every row of ``weights`` (one weight per frame: a bootstrap
    draw) gives one AP, at the thresholds of the unweighted evaluation. Weights of ones
    give the evaluation's own AP R40.
    """
    n = counts["n_thresholds"]
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    tp = w @ counts["tp"][:n].T.astype(np.float64)
    fp = w @ counts["fp"][:n].T.astype(np.float64)
    curve = np.zeros((len(w), N_SAMPLE_PTS))
    with np.errstate(invalid="ignore", divide="ignore"):
        curve[:, :n] = np.nan_to_num(tp / (tp + fp))
    curve = np.maximum.accumulate(curve[:, ::-1], axis=1)[:, ::-1]
    return 100.0 * curve[:, R40].mean(axis=1)


def _evaluate(
    detections,
    ground_truth,
    frames,
    classes,
    metrics,
    progress,
    max_boxes,
    scorings: Sequence[np.ndarray] | None = None,
    validated: bool = False,
    by_frame: bool = False,
) -> list[tuple[pd.DataFrame, dict | None]]:
    """The evaluation behind :func:`kitti_evaluate` (``scorings=None``: the table's scores)
    and :func:`kitti_evaluate_scorings`: a result table per scoring, with the per-frame
    counts of :func:`_frame_counts` when ``by_frame``."""
    det = (
        detections
        if validated
        else validate_table(detections, require_score=True, name="detections")
    )
    check_gt_columns(getattr(ground_truth, "columns", ()))
    gt = validate_table(ground_truth, name="ground_truth")
    gt_frames = known_frames(gt)
    frames = sorted(check_frames(frames, gt_frames))
    classes, metrics = check_request(classes, metrics)
    scope = pd.Index(frames)
    inside = np.flatnonzero(codes(det["frame"], scope) >= 0)
    det, gt = _in_scope(det, scope), _in_scope(gt, scope)
    if scorings is not None:
        scorings = [s[inside] for s in scorings]
    plan = _plan(_detection_flags(det, classes), classes, metrics)
    chunks = _frame_chunks(det, gt, frames, max_boxes)

    def done(thresholds, totals):
        counts = _frame_counts(plan, thresholds, totals, frames) if by_frame else None
        return _results(plan, thresholds, totals), counts

    if len(chunks) == 1:  # the whole table at once: prepare the pairs once for every pass
        data = _prepare(det, gt, frames, plan.geometric, classes, max_boxes)
        out = []
        for scores in [None] if scorings is None else scorings:
            ranked = data if scores is None else _rescored(data, scores)
            thresholds = _thresholds_of([_pass1(ranked, plan)])
            n = len(frames) if by_frame else None
            out.append(done(thresholds, _pass2(ranked, plan, thresholds, n)))
        return out
    if scorings is not None:  # bounded memory: one scoring at a time
        return [
            _evaluate(
                det.assign(score=s),
                gt,
                frames,
                classes,
                metrics,
                progress,
                max_boxes,
                by_frame=by_frame,
            )[0]
            for s in scorings
        ]
    # bounded memory: every chunk's pairs are prepared again for pass 2
    bar = progress_bar(total=2 * len(chunks), show=progress, desc="KITTI evaluation")
    parts = []
    for chunk in chunks:
        parts.append(_pass1(_chunk_data(det, gt, chunk, plan, classes, max_boxes), plan))
        bar.update()
    thresholds = _thresholds_of(parts)
    totals = None
    for chunk in chunks:
        data = _chunk_data(det, gt, chunk, plan, classes, max_boxes)
        counts = _pass2(data, plan, thresholds, len(chunk) if by_frame else None)
        totals = counts if totals is None else _add(totals, counts)
        bar.update()
    bar.close()
    return [done(thresholds, totals)]


def check_gt_columns(columns) -> None:
    """Ground truth must say how truncated and occluded objects are."""
    missing = [c for c in _GT_DIFFICULTY if c not in columns]
    if missing:  # without them every object would count as easy
        raise KittiFormatError(
            f"ground_truth: missing column(s) {', '.join(map(repr, missing))}; expected KITTI "
            "labels with truncation and occlusion (they set the difficulty of each object)"
        )


def check_frames(frames: Iterable[str] | None, gt_frames: Iterable[str]) -> set[str]:
    """The evaluated frames: all the ground truth knows, or those asked for (all known)."""
    known = set(gt_frames)
    if frames is None:
        return known
    asked = {str(f) for f in frames}
    unknown = sorted(asked - known)
    if unknown:
        raise KittiFormatError(
            f"frames: frame {unknown[0]} ({len(unknown)} in all) has no ground truth; "
            "expected frames the ground-truth table knows"
        )
    return asked


def check_request(classes, metrics) -> tuple[list[str], list[str]]:
    """Classes and metrics as lists, each among the devkit's."""
    classes = list(CLASSES if classes is None else classes)
    metrics = list(metrics)
    for cls in classes:
        if cls not in CLASSES:
            raise KittiFormatError(f"classes: got {cls!r}; expected one of {', '.join(CLASSES)}")
    for m in metrics:
        if m not in METRICS:
            raise KittiFormatError(f"metrics: got {m!r}; expected one of {', '.join(METRICS)}")
    return classes, metrics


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


def _chunk_data(det, gt, chunk: Sequence[str], plan: _Plan, classes, max_pairs) -> _Frames:
    keep = pd.Index(chunk)
    return _prepare(
        _in_scope(det, keep), _in_scope(gt, keep), chunk, plan.geometric, classes, max_pairs
    )
