"""Verifier probabilities -> rescored detection tables (the verifier's fusion rule, rejected
boxes dropped or demoted)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .fusion import fuse_scores
from .tables import validate_table

__all__ = ["rescore_detections", "DEFAULT_THRESHOLD"]

DEFAULT_THRESHOLD = 0.5


def _final(estimator):
    return estimator.steps[-1][1] if hasattr(estimator, "steps") else estimator


def rejected_rule(estimator) -> str:
    """What the estimator does with rejected boxes: its ``rejected``, else the paper's drop."""
    return getattr(_final(estimator), "rejected", "drop")


def fused_scores(estimator, scores, p, classes, accepted) -> np.ndarray:
    """The final scores by the estimator's fusion rule (its ``fuse``), else ``score * p``."""
    final = _final(estimator)
    if hasattr(final, "fuse"):
        return final.fuse(scores, p, classes, accepted)
    return fuse_scores(scores, p, accepted, "product")


def row_thresholds(estimator, classes: pd.Series) -> np.ndarray:
    """The acceptance threshold of every row for a verifier or a pipeline ending in one.

    A verifier fitted for a true-positive loss (``row_thresholds``) gives its class
    thresholds; otherwise its fitted ``threshold_``, its ``threshold``, or 0.5.
    """
    final = _final(estimator)
    if hasattr(final, "row_thresholds"):
        t = final.row_thresholds(classes.astype(str).to_numpy())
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
    camera (shape (n, cameras, 2)), from one feature matrix."""
    features = _features_step(estimator)
    if features is None:
        return np.asarray(estimator.predict_proba(table))[:, 1].astype(np.float64), None
    X = estimator[:-1].transform(table)
    p = np.asarray(estimator[-1].predict_proba(X))[:, 1].astype(np.float64)
    names = list(estimator[:-1].get_feature_names_out())
    cams = features.camera_names_
    cols = [[names.index(f"{c}_iou"), names.index(f"{c}_score")] for c in cams]
    X = np.asarray(X, dtype=np.float64)
    return p, X[:, np.asarray(cols, dtype=int).reshape(-1)].reshape(len(X), len(cams), 2)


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


def _with_evidence(table: pd.DataFrame, estimator, evidence) -> pd.DataFrame:
    """Every box's range and the camera match that decided it (the best IoU of any camera):
    ``distance``, ``camera`` (its name, ``'none'`` without a match), ``camera_iou``,
    ``camera_score``."""
    table["distance"] = np.hypot(table["x"].to_numpy(float), table["z"].to_numpy(float))
    features = _features_step(estimator)
    if features is None:
        return table
    cams = np.asarray([*features.camera_names_, "none"], dtype=object)
    if evidence is None or evidence.shape[1] == 0:
        evidence = np.zeros((len(table), 0, 2))
    best = evidence[:, :, 0].argmax(axis=1) if evidence.shape[1] else np.zeros(len(table), int)
    rows = np.arange(len(table))
    iou = evidence[rows, best, 0] if evidence.shape[1] else np.zeros(len(table))
    score = evidence[rows, best, 1] if evidence.shape[1] else np.zeros(len(table))
    matched = iou > 0
    table["camera"] = np.where(matched, cams[best], "none")
    table["camera_iou"] = np.where(matched, iou, 0.0)
    table["camera_score"] = np.where(matched, score, 0.0)
    return table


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


def rescore_detections(
    estimator,
    detections: pd.DataFrame,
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
    if len(table):
        p, evidence = _proba_in_chunks(estimator, detections, table["frame"], max_boxes)
        cut = row_thresholds(estimator, table["type"]) if threshold is None else threshold
    else:  # nothing to verify: estimators refuse 0 samples
        p, evidence, cut = np.zeros(0), None, 0.0
    table["score_lidar"] = table["score"]
    table["p_valid"] = p
    accepted = p >= cut
    table["accepted"] = accepted
    table["score"] = (
        fused_scores(estimator, table["score_lidar"].to_numpy(), p, table["type"], accepted)
        if len(table)
        else table["score_lidar"] * p
    )
    table = _with_evidence(table, estimator, evidence)
    if drop_rejected is None:
        drop_rejected = rejected_rule(estimator) == "drop"
    return table[accepted] if drop_rejected else table
