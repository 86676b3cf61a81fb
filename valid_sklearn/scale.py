"""Beyond one machine: verification and KITTI evaluation over Dask DataFrames.

Both work partition by partition on any Dask scheduler (a ``distributed.Client`` to a
cluster, a ``LocalCluster``, or the default threads): the fitted pipeline is shipped once,
and the evaluation is a map-reduce in two passes that never gathers the boxes on one
worker, only the true positives' scores (at most one per ground-truth object) and the
per-threshold counts. Dask is an optional dependency: ``pip install valid_sklearn[dask]``.
"""

from __future__ import annotations

from collections.abc import Iterable

import pandas as pd

from .metrics._devkit import METRICS
from .metrics.stages import (
    add_counts,
    check_frames,
    check_gt_columns,
    check_request,
    count_pass,
    detection_flags,
    in_scope,
    make_plan,
    merge_flags,
    prepare,
    results_table,
    score_pass,
    thresholds_of,
)
from .rescoring import rescore_detections
from .tables import known_frames, validate_table

__all__ = ["by_frame", "kitti_evaluate_dask", "rescore_detections_dask"]


def _dask():
    try:
        import dask
        import dask.dataframe as dd
    except ImportError as exc:  # pragma: no cover - the extra is installed in the tests
        raise ImportError(
            "valid_sklearn.scale needs Dask: pip install 'valid_sklearn[dask]'"
        ) from exc
    return dask, dd


def _as_dask(table, npartitions: int = 1):
    _, dd = _dask()
    return table if isinstance(table, dd.DataFrame) else dd.from_pandas(table, npartitions)


def _frame_key(part: pd.DataFrame) -> pd.DataFrame:
    return part.assign(_frame_key=part["frame"].astype(str).astype(object))


def by_frame(table, npartitions: int | None = None):
    """The same rows, repartitioned so that every frame lies in one partition.

    A hash shuffle on the frame id: two tables shuffled to the same ``npartitions`` put a
    frame in the same partition number, so their partitions can be joined one to one.

    Parameters
    ----------
    table : dask or pandas DataFrame
        A box table.
    npartitions : int, default=None
        ``None`` keeps the number of partitions.

    Returns
    -------
    table : dask DataFrame
        Same rows and index, in another order.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.scale import by_frame
    >>> t = pd.DataFrame({"frame": ["000001", "000002", "000001", "000003"] * 3,
    ...                   "score": range(12)})
    >>> parts = [p.compute() for p in by_frame(t, npartitions=3).to_delayed()]
    >>> where = pd.concat([p.assign(part=i) for i, p in enumerate(parts)])
    >>> where.groupby("frame")["part"].nunique().tolist()  # each frame in one partition
    [1, 1, 1]
    >>> sorted(where.index) == list(range(12))
    True
    """
    table = _as_dask(table)
    n = table.npartitions if npartitions is None else int(npartitions)
    meta = _frame_key(table._meta)
    keyed = table.map_partitions(_frame_key, meta=meta)
    return keyed.shuffle(on="_frame_key", npartitions=n).drop(columns="_frame_key")


def _ship(dask, obj):
    """``obj`` on every worker once: scattered to a distributed cluster, else one graph key."""
    try:
        from distributed import get_client

        return get_client().scatter([obj], broadcast=True, hash=False)[0]  # one object
    except (ImportError, ValueError):  # no distributed client: local schedulers share memory
        return dask.delayed(obj, pure=True)


def _with_cameras(estimator, part: pd.DataFrame, cameras: dict[str, pd.DataFrame]):
    """The fitted pipeline with its FeatureBuilder reading these camera rows instead."""
    from .features import FeatureBuilder
    from .pipeline import VaLIDPipeline

    (name, fb), *rest = estimator.steps
    params = {**fb.get_params(deep=False), "cameras": cameras, "classes": list(fb.classes_)}
    if list(cameras) != list(fb.camera_names_):
        raise ValueError(
            f"cameras: got {list(cameras)}; expected the cameras the pipeline was trained "
            f"with, {list(fb.camera_names_)} (in that order)"
        )
    return VaLIDPipeline([(name, FeatureBuilder(**params).fit(part)), *rest])


def _rescore_part(
    part: pd.DataFrame, estimator, drop_rejected: bool, threshold, *cams: pd.DataFrame
) -> pd.DataFrame:
    if cams:  # this partition's frames, joined with the camera rows of the same frames
        names = estimator.steps[0][1].camera_names_
        estimator = _with_cameras(estimator, part, dict(zip(names, cams)))
    out = rescore_detections(estimator, part, drop_rejected=drop_rejected, threshold=threshold)
    out["frame"] = out["frame"].astype(str).astype(object)  # one dtype across partitions
    return out


def rescore_detections_dask(
    estimator,
    detections,
    drop_rejected: bool | None = None,
    threshold: float | None = None,
    cameras: dict | None = None,
):
    """:func:`~valid_sklearn.rescore_detections` partition by partition.

    The fitted estimator (with its camera tables) is put in the graph once and every worker
    receives one copy; each partition is first regrouped by frame (:func:`by_frame`) so that
    features that look at a frame's other boxes see all of them.

    Parameters
    ----------
    estimator : fitted pipeline
        As for :func:`~valid_sklearn.rescore_detections`.
    detections : dask or pandas DataFrame
        LiDAR box table.
    drop_rejected, threshold
        As for :func:`~valid_sklearn.rescore_detections`.
    cameras : dict of str to dask DataFrame, default=None
        Fleet-size camera tables under the pipeline's camera names: each partition of
        ``detections`` is joined with the camera rows of the same frames (all three are
        regrouped by frame into the same partitions), so no worker holds a whole camera
        table. ``None``: the camera tables inside the fitted pipeline.

    Returns
    -------
    rescored : dask DataFrame
        The rows, index and columns of the in-memory result (``frame`` as plain strings),
        in frame-partition order; ``.compute().sort_index()`` restores the input order.

    Examples
    --------
    >>> import numpy as np
    >>> import pandas as pd
    >>> from valid_sklearn.scale import rescore_detections_dask
    >>> class Half:  # any fitted classifier with predict_proba
    ...     def predict_proba(self, X):
    ...         p = np.where(X["score"].to_numpy() > 15, 0.9, 0.2)
    ...         return np.column_stack([1 - p, p])
    >>> det = pd.DataFrame({"frame": ["000001", "000002"], "type": "Car", "x1": [0.0, 5],
    ...                     "y1": 0.0, "x2": [50.0, 60], "y2": 40.0, "score": [10.0, 20.0]})
    >>> rescore_detections_dask(Half(), det).compute()[["frame", "p_valid", "score"]]
        frame  p_valid  score
    1  000002      0.9   18.0
    """
    dask, _ = _dask()
    if cameras is not None:  # matched by name: a camera in another slot is no other camera
        trained = list(estimator.steps[0][1].camera_names_)
        if sorted(cameras) != sorted(trained):
            raise ValueError(
                f"cameras: got {sorted(cameras)}; expected the cameras the pipeline was "
                f"trained with, {trained}"
            )
        cameras = {name: cameras[name] for name in trained}
    table = by_frame(detections)
    n = table.npartitions
    cam_parts = [by_frame(c, n).to_delayed() for c in (cameras or {}).values()]
    est = _ship(dask, estimator)
    meta = _rescore_part(  # the real estimator on no rows: the columns it adds, typed
        validate_table(table._meta, require_score=True, name="detections"),
        estimator,
        False,
        0.5,
    )
    _, dd = _dask()
    parts = [
        dask.delayed(_rescore_part)(part, est, drop_rejected, threshold, *cams)
        for part, *cams in zip(table.to_delayed(), *cam_parts)
    ]
    return dd.from_delayed(parts, meta=meta, verify_meta=False)


def _scoped(det: pd.DataFrame, gt: pd.DataFrame, frames: frozenset[str] | None):
    det = validate_table(det, require_score=True, name="detections")
    gt = validate_table(gt, name="ground_truth")
    if frames is not None:
        scope = pd.Index(sorted(frames))
        det, gt = in_scope(det, scope), in_scope(gt, scope)
    here = sorted(set(known_frames(det, True)) | set(known_frames(gt, True)))
    return det, gt, here


def _prepare_part(det, gt, frames, classes, geometric, max_pairs):
    """A partition's detection flags and its box pairs, kept on the worker for both passes."""
    det, gt, here = _scoped(det, gt, frames)
    return detection_flags(det, classes), prepare(det, gt, here, geometric, classes, max_pairs)


def _flags_part(part):
    return part[0]


def _pass1_part(part, plan):
    # pass 1 leaves its candidate sets in the partition's cache (a memo of derived arrays):
    # pass 2 on the same worker reuses them
    return score_pass(part[1], plan)


def _pass2_part(part, plan, thresholds):
    return count_pass(part[1], plan, thresholds)


def _known_frames_part(gt: pd.DataFrame) -> list[str]:
    return known_frames(gt)


def kitti_evaluate_dask(
    detections,
    ground_truth,
    frames: Iterable[str] | None = None,
    classes: Iterable[str] | None = None,
    metrics: Iterable[str] = METRICS,
    npartitions: int | None = None,
    max_boxes: int | None = 500_000,
) -> pd.DataFrame:
    """:func:`~valid_sklearn.kitti_evaluate` as a two-pass map-reduce over partitions.

    Detections and ground truth are regrouped by frame into the same partitions
    (:func:`by_frame`); pass 1 returns, per partition, the scores of its true positives,
    from which the client takes the 41 thresholds of every (class, metric, difficulty);
    pass 2 counts true and false positives at those thresholds per partition, and the
    counts are summed. Each partition's box pairs are formed once and stay on its worker
    for both passes. The precisions equal the in-memory ones (integer counts; AOS
    similarity sums may differ in the last bits).

    Parameters
    ----------
    detections, ground_truth : dask or pandas DataFrame
        Box tables; a pandas table is split into ``npartitions``.
    frames, classes, metrics
        As for :func:`~valid_sklearn.kitti_evaluate`. ``frames=None`` evaluates every frame
        the ground truth knows (the categories of its ``frame`` column, or its rows).
    npartitions : int, default=None
        Partitions of the regrouped tables (default: the detections').
    max_boxes : int or None, default=500_000
        A partition's box pairs are formed in blocks of at most this many (see
        :func:`~valid_sklearn.kitti_evaluate`); ``None``: at once.

    Returns
    -------
    results : DataFrame
        As :func:`~valid_sklearn.kitti_evaluate` returns.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.scale import kitti_evaluate_dask
    >>> data = load_kitti_val()
    >>> res = kitti_evaluate_dask(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"],
    ...                           npartitions=4)
    >>> res["ap_r40"].round(2).tolist()
    [90.85, 82.29, 77.72]
    """
    dask, _ = _dask()
    classes, metrics = check_request(classes, metrics)
    det = _as_dask(detections, npartitions or 1)
    gt = _as_dask(ground_truth, npartitions or det.npartitions)
    n = npartitions or det.npartitions
    check_gt_columns(gt.columns)
    gt_frames = set().union(
        *dask.compute(*[dask.delayed(_known_frames_part)(p) for p in gt.to_delayed()])
    )
    scope = frozenset(check_frames(frames, gt_frames))
    # regrouped by frame, their pairs formed once and kept on the workers for both passes
    scope_d = _ship(dask, scope)
    geometric = [m for m in ("bev", "3d") if m in metrics]
    prepared = dask.persist(
        *[
            dask.delayed(_prepare_part)(d, g, scope_d, classes, geometric, max_boxes)
            for d, g in zip(by_frame(det, n).to_delayed(), by_frame(gt, n).to_delayed())
        ]
    )
    flags = dask.compute(*[dask.delayed(_flags_part)(p) for p in prepared])
    plan = make_plan(merge_flags(flags), classes, metrics)
    plan_d = dask.delayed(plan, pure=True)
    parts = dask.compute(*[dask.delayed(_pass1_part)(p, plan_d) for p in prepared])
    thresholds = thresholds_of(parts)
    t_d = dask.delayed(thresholds, pure=True)
    counts = [dask.delayed(_pass2_part)(p, plan_d, t_d) for p in prepared]
    while len(counts) > 1:  # a tree of sums: no worker holds more than two partial counts
        counts = [
            dask.delayed(add_counts)(a, b) if b is not None else a
            for a, b in zip(counts[::2], [*counts[1::2], None])
        ]
    (totals,) = dask.compute(counts[0])
    return results_table(plan, thresholds, totals)
