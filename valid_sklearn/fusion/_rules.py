"""Verifier probability + LiDAR score -> the final score of every box, and what becomes of
the boxes the verifier rejects.

Four rules, all monotone in both inputs:

* ``'blend'`` -- ``score**(1 - b) * p**b``, one family from the LiDAR ranking (``b = 0``)
  through the paper's product's ranking (``b = 0.5``) to the verifier's probability alone
  (``b = 1``); ``b`` is chosen per class by KITTI AP on out-of-fold frames
  (:func:`~valid_sklearn.fusion.race_blends`,
  :func:`~valid_sklearn.fusion.choose_blends`);
* ``'product'`` -- ``score * p``, the paper's;
* ``'power'`` -- ``score * p ** gamma``: ``gamma = 1`` is the product, ``gamma = 0`` keeps
  the LiDAR ranking; ``gamma`` is chosen per class on out-of-fold predictions
  (:func:`choose_gamma`);
* ``'lidar'`` -- the LiDAR score unchanged: the verifier only decides which boxes to reject.

Rejected boxes are dropped (``'drop'``, the paper), kept with their fused score (``'keep'``),
or kept *demoted* (``'demote'``): mapped below every accepted box, in their own order. A
demoted true positive still counts at the recall tail instead of being lost, and the boxes
above it rank as if the rejected ones were dropped.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = [
    "FUSIONS",
    "GAMMA_GRID",
    "REJECTED",
    "choose_gamma",
    "class_values",
    "describe_blend",
    "fuse_scores",
    "label_ap",
    "row_gammas",
]

FUSIONS = ("blend", "product", "power", "lidar")
REJECTED = ("drop", "keep", "demote")
#: The exponents :func:`choose_gamma` tries; 0 (the LiDAR ranking) first, so ties keep it.
GAMMA_GRID = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
#: Box heights (pixels) of the KITTI difficulties' minimum heights (Easy 40, Moderate and
#: Hard 25): the subsets the gamma must not harm.
_HEIGHT_SUBSETS = (40.0, 25.0)


def fuse_scores(
    score: np.ndarray,
    p: np.ndarray,
    accepted: np.ndarray | None = None,
    fusion: str = "product",
    gamma: float | np.ndarray = 1.0,
    rejected: str = "drop",
    b: float | np.ndarray = 0.5,
) -> np.ndarray:
    """The final score of every box (rows the caller drops get a score too).

    Parameters
    ----------
    score : ndarray of shape (n,)
        LiDAR scores; ``'demote'`` needs them non-negative.
    p : ndarray of shape (n,)
        Verifier probabilities.
    accepted : ndarray of bool of shape (n,), default=None
        The verifier's verdicts (``None``: all accepted).
    fusion : {'product', 'blend', 'power', 'lidar'}, default='product'
    gamma : float or ndarray of shape (n,), default=1.0
        Exponent of ``p`` for ``'power'`` (a value per row for class-wise exponents).
    rejected : {'drop', 'keep', 'demote'}, default='drop'
        ``'demote'`` maps a rejected box's fused score ``s >= 0`` to ``-1 / (1 + s)``
        (``= s / (1 + s) - 1``), in ``[-1, 0)``: below every accepted box, order kept even
        for scores of 1e17. It needs every score non-negative, the accepted ones too.
    b : float or ndarray of shape (n,), default=0.5
        Weight of ``p`` for ``'blend'``: ``score**(1 - b) * p**b`` (a value per row for
        class-wise blends); ``'blend'`` needs non-negative scores.

    Returns
    -------
    fused : ndarray of shape (n,)

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.fusion import fuse_scores
    >>> s, p = np.array([0.9, 0.8, 0.3]), np.array([0.25, 1.0, 0.04])
    >>> fuse_scores(s, p).round(3).tolist()
    [0.225, 0.8, 0.012]
    >>> fuse_scores(s, p, fusion="power", gamma=0.5).round(3).tolist()
    [0.45, 0.8, 0.06]
    >>> fuse_scores(s, p, p >= 0.1, fusion="lidar", rejected="demote").round(3).tolist()
    [0.9, 0.8, -0.769]
    >>> fuse_scores(s, p, fusion="blend", b=1.0).tolist()  # the verifier's p alone
    [0.25, 1.0, 0.04]
    """
    score = np.asarray(score, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    for name, values in (("score", score), ("p", p)):
        if np.isnan(values).any():
            row = int(np.flatnonzero(np.isnan(values))[0])
            raise ValueError(f"{name}: row {row} is NaN; expected numbers")
    for name, value, low, high in (("gamma", gamma, 0.0, np.inf), ("b", b, 0.0, 1.0)):
        value = np.asarray(value, dtype=np.float64)
        if not ((value >= low) & (value <= high)).all():  # NaN fails too
            raise ValueError(f"{name} must be in [{low:g}, {high:g}]; got {value.ravel()[:3]}")
    if fusion == "product":
        fused = score * p
    elif fusion == "power":
        fused = score * np.power(p, gamma)
    elif fusion == "blend":
        if (score < 0).any():
            row = int(np.flatnonzero(score < 0)[0])
            raise ValueError(
                f"fusion='blend' needs non-negative LiDAR scores; row {row} has score "
                f"{float(score[row])!r} (use fusion='power', or shift the scores)"
            )
        b = np.asarray(b, dtype=np.float64)
        fused = np.power(score, 1.0 - b) * np.power(p, b)
    elif fusion == "lidar":
        fused = score.copy()
    else:
        raise ValueError(f"fusion must be one of {FUSIONS}; got {fusion!r}")
    if rejected not in REJECTED:
        raise ValueError(f"rejected must be one of {REJECTED}; got {rejected!r}")
    if rejected == "demote" and accepted is not None:
        out = ~np.asarray(accepted, dtype=bool)
        if (score < 0).any():  # a negative accepted score would rank below demoted ones
            row = int(np.flatnonzero(score < 0)[0])
            raise ValueError(
                f"rejected='demote' needs non-negative LiDAR scores; row {row} has score "
                f"{float(score[row])!r} (use rejected='drop', or shift the scores)"
            )
        fused[out] = -1.0 / (1.0 + fused[out])
    return fused


def label_ap(y: np.ndarray, score: np.ndarray) -> float:
    """Average precision of 0/1 labels ranked by ``score`` (ties broken pessimistically).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.fusion import label_ap
    >>> label_ap(np.array([1, 0, 1]), np.array([0.9, 0.8, 0.7]))
    0.8333333333333333
    """
    y = np.asarray(y)
    if not (y == 1).any():
        return 0.0
    order = np.lexsort((y, -np.asarray(score)))  # among equal scores, false ones first
    hits = (y[order] == 1).astype(np.float64)
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float((precision * hits).sum() / hits.sum())


def choose_gamma(
    score: np.ndarray,
    p: np.ndarray,
    y: np.ndarray,
    accepted: np.ndarray,
    heights: np.ndarray | None = None,
    classes: np.ndarray | None = None,
    rejected: str = "demote",
    grid=GAMMA_GRID,
) -> dict[str, float]:
    """The ``'power'`` exponent per class that helps most without harm, out of fold.

    For each class, every ``gamma`` of ``grid`` is scored by :func:`label_ap` of the labels
    ``y`` ranked by the fused score, on the boxes at least 40 px tall and on those at least
    25 px tall (KITTI's Easy and Moderate/Hard minimum heights; every box when ``heights`` is
    None). The chosen ``gamma`` has the best mean of the two among those that lower neither
    below ``gamma = 0`` (the LiDAR ranking), ties going to the smaller ``gamma``. ``p`` must
    be out-of-fold: in-sample probabilities overfit.

    Returns
    -------
    gammas : dict of str to float
        One entry per class (``''`` when ``classes`` is None).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.fusion import choose_gamma
    >>> score = np.array([0.9, 0.8, 0.7, 0.6])
    >>> y, p = np.array([0, 1, 1, 0]), np.array([0.1, 0.9, 0.9, 0.2])
    >>> choose_gamma(score, p, y, np.ones(4, bool))
    {'': 0.2}
    """
    score, p, y = (np.asarray(a) for a in (score, p, y))
    accepted = np.asarray(accepted, dtype=bool)
    heights = np.full(len(y), np.inf) if heights is None else np.asarray(heights, float)
    classes = np.full(len(y), "") if classes is None else np.asarray(classes, dtype=str)
    out: dict[str, float] = {}
    for c in np.unique(classes):
        own = classes == c
        subsets = [own & (heights >= h) for h in _HEIGHT_SUBSETS]
        table = []
        for g in grid:
            fused = fuse_scores(score, p, accepted, "power", g, rejected)
            table.append([label_ap(y[s], fused[s]) for s in subsets])
        aps = np.asarray(table)
        ok = (aps >= aps[0] - 1e-12).all(axis=1)  # no subset below the LiDAR ranking
        mean = np.where(ok, aps.mean(axis=1), -np.inf)
        out[str(c)] = float(grid[int(np.argmax(mean))])
    return out


def row_gammas(gammas: Mapping[str, float], classes, default: float = 1.0) -> np.ndarray:
    """Every row's exponent: its class's, else the ``''`` entry, else ``default``."""
    return class_values(gammas, classes, gammas.get("", default))


def class_values(values: Mapping[str, float], classes, default: float) -> np.ndarray:
    """``values[c]`` of every row's class ``c`` (``default`` for classes without one), one
    look-up per distinct class.

    Examples
    --------
    >>> from valid_sklearn.fusion import class_values
    >>> class_values({"Car": 0.2}, ["Car", "Van", "Car"], 0.5).tolist()
    [0.2, 0.5, 0.2]
    """
    classes = np.asarray(classes, dtype=str)
    if len(classes) <= 256:  # a frame's boxes: a look-up per box beats sorting them
        return np.array([values.get(c, default) for c in classes.tolist()], dtype=np.float64)
    names, row = np.unique(classes, return_inverse=True)
    per_class = np.array([values.get(str(c), default) for c in names], dtype=np.float64)
    return per_class[row.reshape(-1)] if len(names) else np.zeros(0)


def describe_blend(b: float) -> str:
    """The blend ``score**(1 - b) * p**b`` in words.

    Examples
    --------
    >>> from valid_sklearn.fusion import describe_blend
    >>> describe_blend(1.0), describe_blend(0.0), describe_blend(0.7)
    ('p', 'score', 'score**0.3 * p**0.7')
    """
    if b <= 0:
        return "score"
    if b >= 1:
        return "p"
    return f"score**{1 - b:.3g} * p**{b:.3g}"
