"""The final score's race: every blend ``score**(1 - b) * p**b`` scored by exact KITTI AP on
frames with their own ground truth, on every metric asked for, and the choice per class that
gains most on the objective metric without lowering any of them."""

from __future__ import annotations

import numpy as np

from ._rules import fuse_scores

__all__ = [
    "ADMISSIONS",
    "BLEND_GRID",
    "HARM_FLOOR",
    "HARM_SHARE",
    "RACE_SIGMAS",
    "RACE_TOLERANCE",
    "choose_blends",
    "race_blends",
    "race_choice",
    "race_choice_across",
]

#: The blend exponents ``b`` of ``score**(1 - b) * p**b`` that :func:`race_blends` tries:
#: 0 ranks by the LiDAR score, 0.5 as the paper's product, 1 by the verifier's ``p`` alone.
BLEND_GRID = tuple(round(0.1 * i, 1) for i in range(11))


def race_blends(
    detections,
    p: np.ndarray,
    accepted: np.ndarray,
    ground_truth,
    *,
    grid=BLEND_GRID,
    rejected: str = "demote",
    metric: str = "3d",
    metrics=None,
    n_resamples: int = 200,
    random_state=0,
):
    """KITTI AP of every blend of ``grid`` on the given frames, against the LiDAR ranking.

    Every candidate ``b`` rescores ``detections`` with ``score**(1 - b) * p**b`` (rejected
    boxes by ``rejected``) and is scored by the package's exact evaluator against the
    frames' own ground truth, per class and difficulty; its gain over the LiDAR scores is
    resampled over frames (``n_resamples`` Poisson bootstrap draws, the same draws for every
    candidate) for its standard error.

    Parameters
    ----------
    detections : DataFrame
    p, accepted : ndarray of shape (n,) or (k, n)
        The verifier's probabilities and verdicts of every row; ``k`` variants of them are
        raced in one evaluation (their box pairs formed once).
    ground_truth : DataFrame
    metric : {'3d', 'bev', '2d', 'aos'}, default='3d'
        The KITTI metric scored (the objective of :func:`choose_blends`).
    metrics : iterable of str, default=None
        Every metric scored (``metric`` among them); ``None``: ``metric`` alone.

    Returns
    -------
    race : DataFrame
        One row per (class, b, metric, difficulty): ``ap`` (AP R40), ``lidar_ap``, ``gain``
        and ``gain_se``; with ``k`` variants, a ``variant`` column (0 to ``k - 1``) first.
    """
    import pandas as pd

    from ..metrics._matching import resampled_ap
    from ..metrics.stages import evaluate_tables
    from ..tables import known_frames, validate_table

    p = np.asarray(p, dtype=np.float64)
    accepted = np.asarray(accepted, dtype=bool)
    many = p.ndim == 2  # several variants of p, raced in one evaluation
    p, accepted = np.atleast_2d(p), np.atleast_2d(accepted)
    for name, values in (("p", p), ("accepted", accepted)):
        if values.shape[-1] != len(detections) or values.shape != p.shape:
            raise ValueError(
                f"race_blends: '{name}' has {values.shape[-1] if values.size else 0} values "
                f"for the {len(detections)} rows of 'detections'; expected one per row"
            )
    # six-digit frame ids, as the detections have them: '1' is refused by name, not missed
    ground_truth = validate_table(ground_truth, name="ground_truth")
    score = detections["score"].to_numpy(dtype=np.float64)
    frames = known_frames(detections, with_rows=True)
    missing = sorted(set(frames) - set(known_frames(ground_truth)))
    if missing:
        raise ValueError(
            f"ground_truth: no labels for frame {missing[0]} ({len(missing)} of the "
            f"{len(frames)} frames the detections are on); expected the labels of every "
            "frame the final score is chosen on"
        )
    metrics = [metric] if metrics is None else list(dict.fromkeys([metric, *metrics]))

    def evaluate(table, scorings):
        return evaluate_tables(
            table, ground_truth, frames, None, metrics, False, 500_000, scorings, by_frame=True
        )

    def blends(k, kept):
        return [fuse_scores(score, p[k], accepted[k], "blend", rejected=rejected, b=b)[kept]
                for b in grid]  # fmt: skip

    # the LiDAR ranking keeps every box; a dropping rule is scored on the boxes it keeps
    if rejected == "drop":
        ((base, base_counts),) = evaluate(detections, [score])
        results = [r for k in range(len(p)) for r in evaluate(detections[accepted[k]],
                                                              blends(k, accepted[k]))]  # fmt: skip
    else:  # the same boxes for the LiDAR ranking and every variant: pairs formed once
        every = np.ones(len(score), dtype=bool)
        results = evaluate(
            detections, [score, *(s for k in range(len(p)) for s in blends(k, every))]
        )
        (base, base_counts), results = results[0], results[1:]
    draws = np.random.default_rng(random_state).poisson(1.0, (n_resamples, len(frames)))
    base_ap = base.set_index(["class", "metric", "difficulty"])["ap_r40"]
    rows, base_draws = [], {}
    for i, (table, counts) in enumerate(results):
        k, b = divmod(i, len(grid))
        own_ap = table.set_index(["class", "metric", "difficulty"])["ap_r40"]
        for key, c in counts.items():
            cls, m, difficulty = key
            lidar_ap, ap = float(base_ap.loc[key]), float(own_ap.loc[key])
            if key not in base_draws:  # the LiDAR ranking's, once for every candidate
                base_draws[key] = resampled_ap(base_counts[key], draws)
            spread = resampled_ap(c, draws) - base_draws[key]
            rows.append(
                {
                    "variant": k,
                    "class": cls,
                    "b": float(grid[b]),
                    "metric": m,
                    "difficulty": difficulty,
                    "ap": ap,
                    "lidar_ap": lidar_ap,
                    "gain": ap - lidar_ap,
                    "gain_se": float(spread.std(ddof=1)) if n_resamples > 1 else 0.0,
                }
            )
    columns = ["class", "b", "metric", "difficulty", "ap", "lidar_ap", "gain", "gain_se"]
    race = pd.DataFrame(rows, columns=["variant", *columns])
    return race if many else race[columns]


#: :func:`race_choice` discounts every gain by this many of its standard errors: the
#: objective's value is a lower bound, and a guarded loss is "shown" when even its upper
#: bound is a loss.
RACE_SIGMAS = 2.0
#: ``admission='strict'`` (0.5.0): a candidate is admitted only when no guarded metric's
#: and difficulty's discounted gain is below minus this (AP points).
RACE_TOLERANCE = 0.0
#: ``admission='harm'``: a guarded loss matters when it is larger than this (AP points) ...
HARM_FLOOR = 0.1
#: ... or than this share of the candidate's gain on the objective, whichever is larger;
#: a loss beyond the share alone is refused where the data show it (its upper bound).
HARM_SHARE = 0.1
#: ... the loss being estimated as its gain less this many standard errors: 0, the gain
#: as measured (1, a non-inferiority test at one standard error, refused more 3D gain and
#: no more 2D loss: benchmarks/measure_no_harm.py).
HARM_SIGMAS = 0.0
#: How :func:`race_choice` admits a candidate: ``'harm'`` refuses the losses that matter
#: next to the objective's gain, ``'strict'`` requires every cell's gain to be shown.
ADMISSIONS = ("harm", "strict")


def _objective_gain(table, own, column: str):
    """The mean over difficulties, and over the metrics ``own``, of ``column`` per row."""
    import pandas as pd

    return pd.concat([table[column][m].mean(axis=1) for m in own], axis=1).mean(axis=1)


def race_choice(
    race,
    objective=None,
    sigmas: float = RACE_SIGMAS,
    tolerance: float = RACE_TOLERANCE,
    admission: str = "harm",
):
    """The candidate per class that :func:`race_blends` found best without harm, with its
    value: one row per class, ``b`` (NaN: the LiDAR ranking, nothing demoted) and ``value``.

    A candidate's value is its gain on ``objective`` less ``sigmas`` standard errors (a
    lower bound: a rule whose gain is noise ranks below a steadier one), its mean over the
    difficulties (default objective: ``'3d'`` where raced, else the race's first metric; a
    list of metrics: the mean of theirs that the class was raced on). The admitted
    candidate of the best value wins, ties going to the smaller ``b`` (the ranking closer
    to the LiDAR detector's); when none has a positive value, the LiDAR ranking (value 0)
    stands. Which candidates are admitted, every metric and difficulty of the race being
    guarded (the objective's too):

    * ``admission='harm'`` (default) -- a non-inferiority margin that grows with the gain:
      with ``G`` the candidate's mean gain on the objective, a cell refuses it when its
      gain is below ``-max(HARM_FLOOR, HARM_SHARE * G)`` (a loss that matters, as
      estimated), or when its gain plus ``sigmas`` standard errors is below
      ``-HARM_SHARE * G`` (a loss the frames show, however small, unless the objective's
      gain dwarfs it). A cell where the camera cannot move AP (its gain 0 give or take
      noise) no longer refuses a rule for want of a proof that it gains.
    * ``admission='strict'`` -- every cell's gain less ``sigmas`` standard errors must
      reach ``-tolerance``: each metric's gain shown (0.5.0's rule).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.fusion import race_choice
    >>> race = pd.DataFrame({  # b = 1: 3D +8.5, 2D -0.52 (se 0.06), as a frustum LiDAR
    ...     "class": "Car", "b": [0.5, 0.5, 1.0, 1.0], "metric": ["3d", "2d"] * 2,
    ...     "difficulty": "moderate", "gain": [1.0, -0.01, 8.5, -0.52],
    ...     "gain_se": [0.3, 0.05, 0.9, 0.06]})
    >>> race_choice(race).to_dict("records")  # 2D -0.52 next to 3D +8.5: the trade is taken
    [{'class': 'Car', 'b': 1.0, 'value': 6.7}]
    >>> race_choice(race, admission="strict").to_dict("records")  # no 2D gain shown
    [{'class': 'Car', 'b': nan, 'value': 0.0}]
    """
    import pandas as pd

    if admission not in ADMISSIONS:
        raise ValueError(f"admission: got {admission!r}; expected one of {list(ADMISSIONS)}")
    if len(race) == 0:  # no class raced: nothing to choose
        return pd.DataFrame({"class": [], "b": [], "value": []}).astype({"class": object})
    if "metric" not in race:  # a race of one metric
        race = race.assign(metric=objective or "3d")
    metrics = list(dict.fromkeys(race["metric"]))
    if objective is None:
        objective = "3d" if "3d" in metrics else metrics[0]
    objectives = [objective] if isinstance(objective, str) else list(objective)
    if not set(objectives) & set(metrics):
        raise ValueError(f"objective {objective!r} was not raced; the race has {metrics}")
    cells = race.assign(bound=race["gain"] - sigmas * race["gain_se"], se=race["gain_se"],
                        upper=race["gain"] + sigmas * race["gain_se"])  # fmt: skip
    rows = []
    for cls, block in cells.groupby("class", sort=True):
        table = block.pivot_table(
            index="b", columns=["metric", "difficulty"], values=["gain", "bound", "upper", "se"]
        ).sort_index()
        raced = table["gain"].notna().all(axis=1)
        own = [m for m in objectives if m in table["gain"].columns.get_level_values(0)]
        value = _objective_gain(table, own, "bound")
        if admission == "strict":
            ok = raced & (table["bound"].min(axis=1) >= -tolerance)
        else:
            share = HARM_SHARE * _objective_gain(table, own, "gain").clip(lower=0)
            margin = np.maximum(HARM_FLOOR, share)
            lower = table["gain"] - HARM_SIGMAS * table["se"]
            ok = (
                raced
                & lower.ge(-margin, axis=0).all(axis=1)
                & table["upper"].ge(-share, axis=0).all(axis=1)
            )
        value = value[ok]
        best = int(np.argmax(value.to_numpy())) if len(value) else -1
        if best < 0 or value.iloc[best] <= 0:
            rows.append({"class": str(cls), "b": np.nan, "value": 0.0})
        else:
            rows.append({"class": str(cls), "b": float(value.index[best]),
                         "value": float(value.iloc[best])})  # fmt: skip
    return pd.DataFrame(rows, columns=["class", "b", "value"])


def race_choice_across(races, objective: str = "3d", metrics=None, **params):
    """:func:`race_choice` over the races of several detectors at once: a candidate must
    harm no metric of ``metrics`` (default: every one raced) on any detector, and its value
    is its mean over the detectors that have the class.

    The rule a verifier meant for detectors it has never seen chooses by: ``races`` are
    those of each training detector held out in turn (``{name: race}``).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.fusion import race_choice_across
    >>> def race(gains):  # Car, b = 0.5 and 1, one difficulty
    ...     return pd.DataFrame({"class": "Car", "b": [0.5, 1.0], "metric": "3d",
    ...                          "difficulty": "moderate", "gain": gains, "gain_se": 0.0})
    >>> # p alone (b = 1) gains most on one detector and harms the other
    >>> race_choice_across({"a": race([0.4, 2.0]), "b": race([0.6, -0.5])}).to_dict("records")
    [{'class': 'Car', 'b': 0.5, 'value': 0.5}]
    """
    import pandas as pd

    tagged = []
    for name, race in races.items():
        own = race if metrics is None else race[race["metric"].isin(list(metrics))]
        tagged.append(own.assign(metric=own["metric"] + "@" + str(name)))
    pooled = pd.concat(tagged, ignore_index=True)
    return race_choice(pooled, [f"{objective}@{name}" for name in races], **params)


def choose_blends(
    race,
    sigmas: float = RACE_SIGMAS,
    tolerance: float = RACE_TOLERANCE,
    admission: str = "harm",
) -> dict[str, float]:
    """The blend per class that :func:`race_blends` found best without harm
    (:func:`race_choice`; ``b = 0``, the LiDAR ranking, where no candidate gains).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.fusion import choose_blends
    >>> race = pd.DataFrame({
    ...     "class": "Car", "b": [0.0, 0.0, 0.5, 0.5, 1.0, 1.0],
    ...     "difficulty": ["easy", "hard"] * 3,
    ...     "gain": [0.0, 0.1, 0.4, 0.9, 1.5, 2.0], "gain_se": [0.0, 0.0, 0.1, 0.1, 1.8, 0.5]})
    >>> choose_blends(race)  # b = 1 gains most, but its Easy gain may well be a loss
    {'Car': 0.5}
    """
    choice = race_choice(race, sigmas=sigmas, tolerance=tolerance, admission=admission)
    return {c: 0.0 if np.isnan(b) else b for c, b in zip(choice["class"], choice["b"])}
