from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from ..tables import ValidSklearnWarning
from ._kitti import CLASSES, DIFFICULTIES, METRICS, kitti_evaluate


class KittiAPScorer:
    """KITTI average precision of a verifier's rescored detections, as a scikit-learn scorer.

    ``scorer(estimator, X)`` rescores the raw LiDAR detection table ``X`` exactly as
    :func:`~valid_sklearn.rescore_detections` (and so ``valid-sklearn verify``) does with
    that estimator -- its own thresholds (per class, for a true-positive-loss operating
    point), its fusion rule and its handling of rejected boxes -- and returns the AP (in
    percent) of one class, metric and difficulty over the frames present in ``X``: a search
    measures what the model will do. It shares :func:`kitti_evaluate` and
    :func:`~valid_sklearn.rescore_detections`; nothing is computed twice.

    Parameters
    ----------
    ground_truth : DataFrame
        KITTI labels covering every frame the scored tables can hold.
    class_name : {'Car', 'Pedestrian', 'Cyclist'}, default='Car'
    metric : {'2d', 'bev', '3d', 'aos'}, default='3d'
    difficulty : {'easy', 'moderate', 'hard'}, default='moderate'
    recall_points : {40, 11}, default=40
        AP R40 (the devkit's current number) or the older R11.
    threshold : float or None, default=None
        ``None``: the estimator's own acceptance thresholds (0.5 for an estimator without
        one). A number overrides them for every class.
    by, bands : default=None
        Score one stratum (``stratum``) of :func:`kitti_evaluate`'s ``by`` (and ``bands``),
        e.g. ``by='distance', stratum='40+ m'``: AP where the camera should help most.
    stratum : str, default=None
        The stratum's name, as ``kitti_evaluate(..., by=by)`` writes it; needed with ``by``.

    Notes
    -----
    A fold's AP covers the frames that have at least one row in that fold's ``X``: split
    with :class:`~sklearn.model_selection.GroupKFold` on ``X['frame']`` so that a frame's
    boxes stay together. Frames without any LiDAR box are in no fold; their ground truth is
    not counted by any fold. When the verifier rejects every box the class is not detected
    and the AP is 0. A :class:`~valid_sklearn.tables.ValidSklearnWarning` says when some of
    the scored frames were also in the training table (a row-level split such as ``KFold``
    or missing ``groups``: the score is optimistic) and when ``X`` holds no box of
    ``class_name``.

    On a cluster, run the search under ``joblib.parallel_config(backend="dask")``: the scorer
    reports its ground truth in ``sys.getsizeof``, so joblib scatters it to the workers once
    instead of sending it with every task (this holds for one scorer; a dict of scorers is
    wrapped anew by scikit-learn and travels with the tasks).

    Examples
    --------
    >>> from sklearn.dummy import DummyClassifier
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import KittiAPScorer, label_detections
    >>> data = load_kitti_val()
    >>> lidar = data.lidar["pointgnn"]
    >>> y = label_detections(lidar, data.ground_truth)
    >>> keep_all = DummyClassifier(strategy="constant", constant=1).fit(lidar, y)
    >>> # LiDAR alone, Car 3D moderate, over the 3503 frames holding a Point-GNN box
    >>> round(KittiAPScorer(data.ground_truth)(keep_all, lidar), 2)
    82.31
    """

    def __init__(
        self,
        ground_truth: pd.DataFrame,
        class_name: str = "Car",
        metric: str = "3d",
        difficulty: str = "moderate",
        recall_points: int = 40,
        threshold: float | None = None,
        by=None,
        stratum: str | None = None,
        bands=None,
    ):
        self.ground_truth = ground_truth
        self.class_name = class_name
        self.metric = metric
        self.difficulty = difficulty
        self.recall_points = recall_points
        self.threshold = threshold
        self.by = by
        self.stratum = stratum
        self.bands = bands

    def _check(self) -> None:
        if (self.by is None) != (self.stratum is None):
            raise ValueError(
                "KittiAPScorer: 'by' and 'stratum' go together (the stratum scored and what "
                f"defines it); got by={self.by!r}, stratum={self.stratum!r}"
            )
        for name, value, allowed in (
            ("class_name", self.class_name, CLASSES),
            ("metric", self.metric, METRICS),
            ("difficulty", self.difficulty, DIFFICULTIES),
            ("recall_points", self.recall_points, (40, 11)),
        ):
            if value not in allowed:
                raise ValueError(
                    f"The '{name}' parameter of KittiAPScorer must be one of "
                    f"{', '.join(map(repr, allowed))}. Got {value!r} instead."
                )

    @staticmethod
    def _warn_shared_frames(estimator, frames: np.ndarray) -> None:
        steps = getattr(estimator, "steps", [])
        seen = next((getattr(s, "fit_frames_", None) for _, s in steps), None)
        if seen is None or not len(frames):
            return
        shared = np.isin(frames, seen)
        if shared.any() and not shared.all():  # all shared: a training score, on purpose
            warnings.warn(
                f"KittiAPScorer: {int(shared.sum())} of the {len(frames)} scored frames were "
                "also in the training table, so the score is optimistic; split by frame "
                "(GroupKFold with groups=X['frame'])",
                ValidSklearnWarning,
                stacklevel=3,
            )

    def __call__(self, estimator, X: pd.DataFrame, y=None) -> float:
        self._check()
        if (
            isinstance(X, pd.DataFrame)
            and "type" in X
            and not (X["type"] == self.class_name).any()
        ):
            warnings.warn(
                f"KittiAPScorer: X holds no {self.class_name!r} box, so its AP is 0; expected "
                f"detections of the scored class (classes in X: "
                f"{', '.join(sorted(map(str, pd.unique(X['type']))))})",
                ValidSklearnWarning,
                stacklevel=2,
            )
        # imported when scoring: kitti_evaluate alone never loads scikit-learn
        from ..rescoring import rejected_rule, rescore_detections

        scored = rescore_detections(estimator, X, drop_rejected=False, threshold=self.threshold)
        frames = pd.unique(scored["frame"].astype(str))  # every frame of X, kept or not
        self._warn_shared_frames(estimator, np.asarray(frames, dtype=str))
        if rejected_rule(estimator) == "drop":
            scored = scored[scored["accepted"].to_numpy()]
        res = kitti_evaluate(
            scored,
            self.ground_truth,
            frames=frames,
            classes=[self.class_name],
            metrics=[self.metric],
            progress=False,
            by=self.by,
            bands=self.bands,
        )
        row = res[res["difficulty"] == self.difficulty]
        if self.by is not None:
            names = list(res["stratum"].cat.categories) if "stratum" in res else []
            if names and self.stratum not in names:
                raise ValueError(
                    f"KittiAPScorer: stratum {self.stratum!r} is not among the strata of "
                    f"by={self.by!r}: {names}"
                )
            row = row[row["stratum"] == self.stratum] if len(row) else row
        if row.empty:
            return 0.0
        return float(row[f"ap_r{self.recall_points}"].iloc[0])

    def __sizeof__(self) -> int:
        # counts the ground truth, so that joblib's Dask backend scatters the scorer to the
        # workers once per search instead of sending it with every task
        return object.__sizeof__(self) + int(self.ground_truth.memory_usage(deep=True).sum())

    def __repr__(self) -> str:
        return (
            f"KittiAPScorer(class_name={self.class_name!r}, metric={self.metric!r}, "
            f"difficulty={self.difficulty!r}, recall_points={self.recall_points}, "
            f"threshold={self.threshold}"
            + ("" if self.by is None else f", by={self.by!r}, stratum={self.stratum!r}")
            + ")"
        )
