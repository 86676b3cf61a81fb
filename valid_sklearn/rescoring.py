"""Verifier probabilities -> rescored detection tables (the verifier's fusion rule, rejected
boxes dropped or demoted)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ._prepared import PreparedModel, supports
from ._sklearn_compat import _deprecate_positional_args
from .tables import validate_table

__all__ = ["rescore_detections", "DEFAULT_THRESHOLD", "FAST_PATH_ROWS"]

DEFAULT_THRESHOLD = 0.5
#: Tables of up to this many boxes (a few frames) skip the per-call set-up of the
#: estimator's own transform and predict: :class:`~valid_sklearn._prepared.PreparedModel`
#: runs the same array functions, with the same results.
FAST_PATH_ROWS = 4096


def _final(estimator):
    return estimator.steps[-1][1] if hasattr(estimator, "steps") else estimator


def rejected_rule(estimator) -> str:
    """What the estimator does with rejected boxes: its ``rejected``, else the paper's drop."""
    return getattr(_final(estimator), "rejected", "drop")


def final_scores_of(estimator, scores, p, classes, accepted) -> np.ndarray:
    """The final scores by the estimator's fusion rule (its ``fuse``), else ``score * p``."""
    final = _final(estimator)
    if hasattr(final, "fuse"):
        return final.fuse(scores, p, classes, accepted)
    scores, p = np.asarray(scores, dtype=np.float64), np.asarray(p, dtype=np.float64)
    for name, values in (("score", scores), ("p", p)):  # as fusion.fuse_scores refuses them
        if np.isnan(values).any():
            raise ValueError(f"{name}: row {int(np.flatnonzero(np.isnan(values))[0])} is NaN; "
                             "expected numbers")  # fmt: skip
    return scores * p  # the paper's product


def row_thresholds(estimator, classes) -> np.ndarray:
    """The acceptance threshold of every row for a verifier or a pipeline ending in one.

    A verifier fitted for a true-positive loss (``row_thresholds``) gives its class
    thresholds; otherwise its fitted ``threshold_``, its ``threshold``, or 0.5.
    """
    final = _final(estimator)
    if hasattr(final, "row_thresholds"):
        t = final.row_thresholds(np.asarray(classes, dtype=str))
    else:
        t = getattr(final, "threshold_", getattr(final, "threshold", DEFAULT_THRESHOLD))
    return np.broadcast_to(np.asarray(t, dtype=np.float64), (len(classes),))


def _features_step(estimator):
    """The pipeline's FeatureBuilder, when the estimator is one that starts with it."""
    from .features import FeatureBuilder

    steps = getattr(estimator, "steps", None)
    if steps and len(steps) > 1 and isinstance(steps[0][1], FeatureBuilder):
        return steps[0][1]
    return None


def _proba_and_evidence(estimator, table) -> tuple[np.ndarray, np.ndarray | None]:
    """``p`` of every row and, through a FeatureBuilder, the matched IoU and score of every
    camera (shape (n, cameras, 2)), from the FeatureBuilder's own output (whatever steps
    follow it)."""
    features = _features_step(estimator)
    if features is None:
        return np.asarray(estimator.predict_proba(table))[:, 1].astype(np.float64), None
    F = features.transform(table)
    X = estimator[1:-1].transform(F) if len(estimator.steps) > 2 else F
    p = np.asarray(estimator[-1].predict_proba(X))[:, 1].astype(np.float64)
    F = np.asarray(F, dtype=np.float64)
    n_cameras = len(features.camera_names_)
    return p, F[:, features.evidence_columns()].reshape(len(F), n_cameras, 2)


def _proba_in_chunks(estimator, detections, frames: pd.Series, max_boxes):
    """``p`` (and the camera evidence) over consecutive whole frames of about ``max_boxes``
    rows."""
    if max_boxes is None or len(detections) <= max_boxes:
        return _proba_and_evidence(estimator, detections)
    codes = frames.cat.codes.to_numpy() if hasattr(frames, "cat") else pd.factorize(frames)[0]
    per_frame = np.bincount(codes)
    chunk_of_frame = np.cumsum(per_frame) // max(int(max_boxes), 1)
    chunk = chunk_of_frame[codes]
    p, evidence = np.empty(len(detections)), None
    for k in np.unique(chunk):
        rows = np.flatnonzero(chunk == k)
        p[rows], part = _proba_and_evidence(estimator, detections.iloc[rows])
        if part is not None:
            evidence = np.empty((len(p), *part.shape[1:])) if evidence is None else evidence
            evidence[rows] = part
    return p, evidence


def match_columns(camera_names, evidence: np.ndarray | None, n: int) -> dict:
    """The camera match that decided every box (the best IoU of any camera): ``camera``
    (its name, ``'none'`` without a match), ``camera_iou``, ``camera_score``."""
    if evidence is None or evidence.shape[1] == 0:
        return {
            "camera": np.full(n, "none", dtype=object),
            "camera_iou": np.zeros(n),
            "camera_score": np.zeros(n),
        }
    cams = np.asarray([*camera_names, "none"], dtype=object)
    best = evidence[:, :, 0].argmax(axis=1)
    rows = np.arange(n)
    iou, score = evidence[rows, best, 0], evidence[rows, best, 1]
    matched = iou > 0
    return {
        "camera": np.where(matched, cams[best], "none"),
        "camera_iou": np.where(matched, iou, 0.0),
        "camera_score": np.where(matched, score, 0.0),
    }


def rescored_columns(estimator, score, classes, p, threshold) -> dict:
    """``score_lidar``, ``p_valid``, ``accepted`` and the fused ``score`` of every box, by
    the estimator's threshold (or ``threshold``) and fusion rule."""
    cut = (row_thresholds(estimator, classes) if threshold is None else threshold) if len(p) else 0
    accepted = p >= cut
    fused = final_scores_of(estimator, score, p, classes, accepted) if len(p) else score * p
    return {"score_lidar": score, "p_valid": p, "accepted": accepted, "score": fused}


def check_threshold(threshold, name: str = "threshold") -> float:
    """A probability threshold in [0, 1], or a ValueError in scikit-learn's wording."""
    try:
        value = float(threshold)
    except (TypeError, ValueError):
        value = np.nan
    if not 0 <= value <= 1:  # NaN fails too
        raise ValueError(
            f"The '{name}' parameter must be a float in the range [0, 1]. "
            f"Got {threshold!r} instead."
        )
    return value


@_deprecate_positional_args(version="0.7")
def rescore_detections(
    estimator,
    detections: pd.DataFrame,
    *,
    drop_rejected: bool | None = None,
    threshold: float | None = None,
    max_boxes: int | None = 500_000,
) -> pd.DataFrame:
    """Apply a fitted verifier to LiDAR detections: rescore them, drop or demote rejected ones.

    Parameters
    ----------
    estimator : fitted classifier
        Anything with ``predict_proba`` on the detection table, typically
        ``make_pipeline(FeatureBuilder(...), VaLIDVerifier())``.
    detections : DataFrame
        The LiDAR box table the estimator reads.
    drop_rejected : bool, default=None
        Leave out boxes with ``p_valid < threshold``. With False every box is returned and the
        ``accepted`` column says which the verifier keeps. ``None``: the verifier's
        ``rejected`` rule (``'drop'`` leaves them out, ``'demote'`` and ``'keep'`` return
        them; estimators without one drop, as the paper does). A table without rows (or
        frames without boxes) is valid and gives an empty result.
    threshold : float, default=None
        ``None`` takes the estimator's fitted threshold (its last step's in a pipeline: the
        class thresholds chosen for ``max_tp_loss``, else ``threshold``), else 0.5.
    max_boxes : int or None, default=500_000
        Bounded memory: the estimator sees whole frames in chunks of about this many boxes
        (its features join each chunk with the camera boxes of the same frames). ``None``:
        one piece. The result does not depend on it.

    Returns
    -------
    rescored : DataFrame
        The input rows (original index, so dropped rows can be traced) with ``score_lidar``
        (the input score), ``p_valid``, ``accepted`` and ``score``: the verifier's fusion of
        the two (its ``fuse``: ``fusion`` and ``rejected`` rules; ``score_lidar * p_valid``
        for estimators without one). Demoted rows score below every accepted row. Then
        what a ``groupby`` needs to ask where the camera helped: ``distance`` (the box
        centre's range ``sqrt(x**2 + z**2)``, m) and, for a pipeline that starts with a
        :class:`~valid_sklearn.FeatureBuilder`, the camera evidence that decided the box:
        ``camera`` (the camera with the best match, ``'none'`` when no camera box matched),
        ``camera_iou`` and ``camera_score`` (0 without a match).

    Examples
    --------
    >>> import numpy as np
    >>> import pandas as pd
    >>> from valid_sklearn import rescore_detections
    >>> class Half:  # any fitted classifier with predict_proba
    ...     def predict_proba(self, X):
    ...         p = np.array([0.9, 0.2])
    ...         return np.column_stack([1 - p, p])
    >>> det = pd.DataFrame({"frame": ["000001"] * 2, "type": "Car", "x1": [0.0, 5], "y1": 0.0,
    ...                     "x2": [50.0, 60], "y2": 40.0, "score": [10.0, 20.0]})
    >>> rescore_detections(Half(), det)[["score_lidar", "p_valid", "score"]]
       score_lidar  p_valid  score
    0         10.0      0.9    9.0
    """
    table = validate_table(detections, require_score=True, name="detections")
    if threshold is not None:
        threshold = check_threshold(threshold)
    if not len(table):  # nothing to verify: estimators refuse 0 samples
        p, evidence = np.zeros(0), None
    elif len(table) <= FAST_PATH_ROWS and supports(estimator):
        p, evidence = PreparedModel(estimator).table_proba(table)  # no per-call set-up
    else:
        p, evidence = _proba_in_chunks(estimator, table, table["frame"], max_boxes)
    columns = rescored_columns(
        estimator, table["score"].to_numpy(), table["type"].to_numpy(dtype=str), p, threshold
    )
    for name, values in columns.items():
        table[name] = values
    table["distance"] = np.hypot(table["x"].to_numpy(float), table["z"].to_numpy(float))
    features = _features_step(estimator)
    if features is not None:
        for name, values in match_columns(features.camera_names_, evidence, len(table)).items():
            table[name] = values
    if drop_rejected is None:
        drop_rejected = rejected_rule(estimator) == "drop"
    return table[columns["accepted"]] if drop_rejected else table
