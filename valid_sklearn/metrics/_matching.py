"""The devkit's greedy matching and counting for one (class, metric, difficulty): which
pairs may match, the 41 score thresholds, the matching at every threshold at once (exclusive
ground truth by score-record ranges, contested ones by a wavefront), the TP/FP counts, the
precision curves, and AP of frames reweighted."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ._devkit import (
    MAX_OCCLUSION,
    MAX_TRUNCATION,
    MIN_HEIGHT,
    MIN_OVERLAP,
    N_SAMPLE_PTS,
    NEIGHBOUR_CLASS,
    R40,
)
from ._frames import _Frames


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


def _tp_scores(
    data: _Frames, cls: str, metric: str, difficulty: int, stratum: int | None = None
) -> tuple[np.ndarray, int]:
    """Pass 1: each ground truth keeps its highest-scoring candidate; the scores of the true
    positives (they give the thresholds) and the evaluated ground-truth count (of the
    ground truth in ``stratum``)."""
    c = _candidates(data, cls, metric, difficulty)
    _, _, gt, det = _matches(data, c, "score", np.array([-np.inf]))
    gt_in, _ = data.in_stratum(stratum)
    tp = (c.ignored_gt[gt] == 0) & gt_in[gt] & (c.ignored_det[det] == 0)
    n_gt = c.n_gt if stratum is None else int(((c.ignored_gt == 0) & gt_in).sum())
    return data.det_score[det[tp]], n_gt


def _threshold_counts(
    data: _Frames,
    cls: str,
    metric: str,
    difficulty: int,
    thresholds: np.ndarray,
    aos: bool,
    n_frames: int | None = None,
    stratum: int | None = None,
) -> dict[str, np.ndarray]:
    """Pass 2 at every threshold and once more with every detection (the counts reported).

    Returns additive counts: ``tp``, ``fp``, ``found`` (length T + 1), ``sim`` (AOS
    similarity sums, length T) and ``n_gt``: sums over frame chunks give the whole. With
    ``n_frames``, also ``tp_frame`` and ``fp_frame``: the same ``tp`` and ``fp`` split by
    frame, shape (T + 1, n_frames), for resampling frames (and ``sim_frame``, the AOS
    similarity sums so split). With ``stratum``, the counts of
    that stratum: its ground truth is evaluated (the rest neutral) and its detections may
    be false positives (see :mod:`._strata`); the matching is the unstratified one.
    """
    c = _candidates(data, cls, metric, difficulty)
    gt_in, det_in = data.in_stratum(stratum)
    score = data.det_score
    levels = np.r_[thresholds, -np.inf]
    lo, hi, gt, det = _matches(data, c, "overlap", levels)
    held = _at_levels(lo, hi, len(levels))
    evaluated = (c.ignored_gt[gt] == 0) & gt_in[gt]
    is_tp = evaluated & (c.ignored_det[det] == 0)
    # DontCare regions have no 3D extent: the devkit's placeholder boxes overlap nothing in
    # BEV or 3D, so they rescue detections only on the image
    in_dontcare = np.zeros(len(score), dtype=bool)
    if metric in ("2d", "aos"):
        in_dontcare[data.pair_det[data.dontcare > MIN_OVERLAP[cls]]] = True
    open_det = (c.ignored_det == 0) & ~in_dontcare & det_in
    # a detection goes to one ground truth at most per level: open ones not held are FPs
    falling = np.sort(-score[open_det])
    n_open = np.searchsorted(falling, -levels, side="right")
    out = {
        "tp": (held & is_tp).sum(axis=1),
        "fp": n_open - (held & open_det[det]).sum(axis=1),
        "found": (held & evaluated).sum(axis=1),
        "n_gt": np.int64(c.n_gt if stratum is None else ((c.ignored_gt == 0) & gt_in).sum()),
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
        if aos:  # the similarity sums by frame: AOS resampled as precision is
            out["sim_frame"] = np.bincount(
                level * n_frames + data.gt_frame[gt[rec]],
                weights=sim[rec],
                minlength=len(levels) * n_frames,
            ).reshape(shape)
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
    hits = tp if "sim" not in counts else w @ counts["sim"][:n].T  # AOS: similarity sums
    curve = np.zeros((len(w), N_SAMPLE_PTS))
    with np.errstate(invalid="ignore", divide="ignore"):
        curve[:, :n] = np.nan_to_num(hits / (tp + fp))
    curve = np.maximum.accumulate(curve[:, ::-1], axis=1)[:, ::-1]
    return 100.0 * curve[:, R40].mean(axis=1)
