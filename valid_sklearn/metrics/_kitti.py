"""KITTI object-detection average precision, as the official devkit computes it.

Semantics follow ``evaluate_object.cpp`` (2019, 41 recall positions). The devkit walks every
frame 42 times per (class, metric, difficulty) and matches detections greedily, ground truth
by ground truth. Here the same greedy matching runs as a *wavefront*: step ``r`` handles the
``r``-th matchable ground-truth box of every frame at once, for all 41 score thresholds at
once, so Python loops over ranks (a few dozen), never over boxes or frames.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np
import pandas as pd

from .._pairs import codes
from .._progress import progress_bar
from ..tables import known_frames, validate_table
from ._devkit import (
    CLASSES,
    DIFFICULTIES,
    METRICS,
    R11,
    R40,
    RESULT_COLUMNS,
    check_frames,
    check_gt_columns,
    check_request,
)
from ._frames import (
    _chunk_data,
    _frame_chunks,
    _Frames,
    _rescored,
    in_scope,
    prepare,
)
from ._matching import _curves, _threshold_counts, _thresholds, _tp_scores
from ._plan import _Plan, detection_flags, make_plan
from ._strata import strata

__all__ = ["kitti_evaluate", "kitti_evaluate_scorings", "METRICS", "CLASSES", "DIFFICULTIES"]


def score_pass(data: _Frames, plan: _Plan) -> list[tuple[np.ndarray, int]]:
    """Pass 1 on a chunk: every unit's true-positive scores and ground-truth count."""
    return [_tp_scores(data, cls, m, d, s) for cls, m, d, _, s in plan.units]


def count_pass(
    data: _Frames, plan: _Plan, thresholds: Sequence[np.ndarray], n_frames: int | None = None
) -> list[dict]:
    """Pass 2 on a chunk: every unit's counts at its thresholds (:func:`thresholds_of`)."""
    return [
        _threshold_counts(data, cls, m, d, t, aos, n_frames, s)
        for (cls, m, d, aos, s), t in zip(plan.units, thresholds)
    ]


def add_counts(a: list[dict], b: list[dict]) -> list[dict]:
    """Counts of two chunks: sums, and per-frame counts side by side (chunks are disjoint)."""
    return [
        {k: np.hstack([x[k], y[k]]) if k.endswith("_frame") else x[k] + y[k] for k in x}
        for x, y in zip(a, b)
    ]


def _frame_counts(plan: _Plan, thresholds, totals, frames: Sequence[str]) -> dict:
    """Per-frame TP/FP counts of every row: (class, metric, difficulty) -> ``{'tp', 'fp'}``
    of shape (T + 1, n_frames) (AOS rows: ``'sim'`` too) and the evaluated ``frames``."""
    out = {}
    for (cls, m, d, _, _), t, tot in zip(plan.units, thresholds, totals):
        if "tp_frame" not in tot:
            continue
        own = {"tp": tot["tp_frame"], "fp": tot["fp_frame"], "n_thresholds": len(t),
               "frames": list(frames)}  # fmt: skip
        if m != "aos":
            out[(cls, m, DIFFICULTIES[d])] = own
        if "sim_frame" in tot:
            out[(cls, "aos", DIFFICULTIES[d])] = {**own, "sim": tot["sim_frame"]}
    return out


def thresholds_of(parts: Sequence[list[tuple[np.ndarray, int]]]) -> list[np.ndarray]:
    """The 41 thresholds of every unit from the TP scores of all chunks (order-free)."""
    out = []
    for unit in zip(*parts):
        scores = np.concatenate([s for s, _ in unit]) if unit else np.zeros(0)
        out.append(_thresholds(scores, sum(n for _, n in unit)))
    return out


def results_table(plan: _Plan, thresholds: Sequence[np.ndarray], totals: Sequence[dict]):
    """:func:`kitti_evaluate`'s table from the plan, the thresholds and the summed counts."""
    done = {}
    for (cls, m, d, _, s), t, tot in zip(plan.units, thresholds, totals):
        res = _curves(tot, m, len(t))
        for metric, curve in res["curves"].items():
            done[(cls, metric, d, s)] = (curve, res["n_gt"], res["counts"])
    rows = []
    for cls, m, d, s in plan.jobs:
        curve, n_gt, counts = done[(cls, m, d, s)]
        stratum = {} if plan.strata is None else {"stratum": plan.strata[s]}
        rows.append(
            {
                "class": cls,
                "metric": m,
                "difficulty": DIFFICULTIES[d],
                **stratum,
                "ap_r11": 100.0 * curve[R11].mean(),
                "ap_r40": 100.0 * curve[R40].mean(),
                "n_gt": n_gt,
                **counts,
                "precision": curve,
            }
        )
    columns = list(RESULT_COLUMNS)
    if plan.strata is not None:
        columns.insert(3, "stratum")
    table = pd.DataFrame(rows, columns=columns)
    if plan.strata is not None:
        table["stratum"] = pd.Categorical(table["stratum"], categories=plan.strata)
    return table


def kitti_evaluate(
    detections: pd.DataFrame,
    ground_truth: pd.DataFrame,
    frames: Iterable[str] | None = None,
    classes: Iterable[str] | None = None,
    metrics: Iterable[str] = METRICS,
    *,
    progress: bool | None = None,
    max_boxes: int | None = 500_000,
    by: str | Callable | None = None,
    bands: Sequence[float] | None = None,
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
    by : {'distance', 'occlusion', 'truncation', 'height'}, str or callable, default=None
        AP per stratum as well as per difficulty: ``'distance'`` (the box centre's range
        ``sqrt(x**2 + z**2)`` in the camera frame, bands of ``bands``: 0-20 / 20-40 / 40+ m
        by default), ``'occlusion'`` (KITTI's levels 0-3), ``'truncation'`` (0-0.15 /
        0.15-0.3 / 0.3-0.5 / 0.5-1), ``'height'`` (2D box height: 0-25 / 25-40 / 40+ px), a
        ground-truth column (its values; detections carry the column or fall in every
        stratum), or a function of a box table giving one label per row (``None`` for
        unknown). A stratum is a difficulty level of its own, the devkit's way: ground
        truth outside it is neutral (a detection matched to it is neither a true nor a false
        positive), a detection is a false positive only in the stratum its own box falls in
        (every stratum when it lacks the attribute), and the matching, the 41 thresholds of
        its own true positives and every other rule are as without strata. So a
        ground-truth box matched across a band edge counts once, in its own band: the
        strata's true positives and ground-truth counts add up to the whole.
    bands : sequence of float, default=None
        Increasing band edges for ``by='distance'``, ``'truncation'`` or ``'height'``.

    Returns
    -------
    results : DataFrame
        One row per evaluated (class, metric, difficulty), columns ``class, metric,
        difficulty, ap_r11, ap_r40`` (percent, as the devkit prints), ``n_gt`` (the
        ground-truth count behind the recall), ``tp, fp, fn`` (the devkit's counts with every
        detection kept, whatever its score) and ``precision`` (the 41 interpolated
        precisions, or orientation similarities for AOS, at recall 0, 1/40, ..., 1). With
        ``by``, one row per (class, metric, difficulty, stratum), the categorical column
        ``stratum`` after ``difficulty``.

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
    >>> far = kitti_evaluate(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"],
    ...                      by="distance")
    >>> far[far["difficulty"] == "moderate"][["stratum", "ap_r40", "n_gt", "tp"]].round(2)
       stratum  ap_r40  n_gt    tp
    3   0-20 m   95.71  2875  2756
    4  20-40 m   82.71  3822  3346
    5    40+ m   35.15  1177   625
    """
    return evaluate_tables(
        detections, ground_truth, frames, classes, metrics, progress, max_boxes, by=by, bands=bands
    )[0][0]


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
    results = evaluate_tables(
        det, ground_truth, frames, classes, metrics, False, max_boxes, arrays, validated=True
    )
    return [table for table, _ in results]


def evaluate_tables(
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
    by=None,
    bands=None,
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
    det, gt = in_scope(det, scope), in_scope(gt, scope)
    if scorings is not None:
        scorings = [s[inside] for s in scorings]
    names = None
    if by is not None:
        if by_frame:
            raise ValueError("per-frame counts are not kept for a stratified evaluation")
        cut = strata(by, det, gt, bands)
        det, gt, names = det.assign(_stratum=cut.det), gt.assign(_stratum=cut.gt), cut.names
    plan = make_plan(detection_flags(det, classes), classes, metrics, names)
    chunks = _frame_chunks(det, gt, frames, max_boxes)

    def done(thresholds, totals):
        counts = _frame_counts(plan, thresholds, totals, frames) if by_frame else None
        return results_table(plan, thresholds, totals), counts

    if len(chunks) == 1:  # the whole table at once: prepare the pairs once for every pass
        data = prepare(det, gt, frames, plan.geometric, classes, max_boxes)
        out = []
        for scores in [None] if scorings is None else scorings:
            ranked = data if scores is None else _rescored(data, scores)
            thresholds = thresholds_of([score_pass(ranked, plan)])
            n = len(frames) if by_frame else None
            out.append(done(thresholds, count_pass(ranked, plan, thresholds, n)))
        return out
    if scorings is not None:  # bounded memory: one scoring at a time
        return [
            evaluate_tables(
                det.assign(score=s),
                gt,
                frames,
                classes,
                metrics,
                progress,
                max_boxes,
                by_frame=by_frame,
                by=by,
                bands=bands,
            )[0]
            for s in scorings
        ]
    # bounded memory: every chunk's pairs are prepared again for pass 2
    bar = progress_bar(total=2 * len(chunks), show=progress, desc="KITTI evaluation")
    parts = []
    for chunk in chunks:
        parts.append(
            score_pass(_chunk_data(det, gt, chunk, plan.geometric, classes, max_boxes), plan)
        )
        bar.update()
    thresholds = thresholds_of(parts)
    totals = None
    for chunk in chunks:
        data = _chunk_data(det, gt, chunk, plan.geometric, classes, max_boxes)
        counts = count_pass(data, plan, thresholds, len(chunk) if by_frame else None)
        totals = counts if totals is None else add_counts(totals, counts)
        bar.update()
    bar.close()
    return [done(thresholds, totals)]
