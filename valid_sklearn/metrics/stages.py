"""The KITTI evaluation in stages, for running it other than in one call.

:func:`~valid_sklearn.kitti_evaluate` is these stages run in one process;
:func:`~valid_sklearn.scale.kitti_evaluate_dask` runs them as a two-pass map-reduce, the
final-score race (:mod:`valid_sklearn.fusion`) through :func:`evaluate_tables`. The devkit's
thresholds depend on the true-positive scores of every frame, so the work is two passes over
chunks of whole frames, any chunking giving the same bits:

1. per chunk: :func:`in_scope` (its rows of the frames evaluated), :func:`detection_flags`
   and :func:`prepare` (its boxes in frame order and their pairs);
2. once: :func:`make_plan` of the chunks' :func:`merge_flags`;
3. per chunk, :func:`score_pass`; once, :func:`thresholds_of` all chunks' scores;
4. per chunk, :func:`count_pass` at those thresholds; :func:`add_counts` pairwise (any
   order: chunks are disjoint);
5. once: :func:`results_table`, the table :func:`~valid_sklearn.kitti_evaluate` returns.

The requests are checked as :func:`~valid_sklearn.kitti_evaluate` checks them
(:func:`check_request`, :func:`check_frames`, :func:`check_gt_columns`).
"""

from ._devkit import check_frames, check_gt_columns, check_request
from ._frames import in_scope, prepare
from ._kitti import (
    add_counts,
    count_pass,
    evaluate_tables,
    results_table,
    score_pass,
    thresholds_of,
)
from ._plan import detection_flags, make_plan, merge_flags

__all__ = [
    "add_counts",
    "check_frames",
    "check_gt_columns",
    "check_request",
    "count_pass",
    "detection_flags",
    "evaluate_tables",
    "in_scope",
    "make_plan",
    "merge_flags",
    "prepare",
    "results_table",
    "score_pass",
    "thresholds_of",
]
