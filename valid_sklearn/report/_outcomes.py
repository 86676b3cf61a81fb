"""Report tables: what a verifier kept and what it did to AP, as DataFrames."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = [
    "ap_table",
    "confidence_bands",
    "difficulty_counts",
    "metric_gains",
    "readable",
    "strata_table",
    "tp_fp_counts",
]

_DIFFICULTIES = ("easy", "moderate", "hard")


def tp_fp_counts(labels: np.ndarray, kept: Mapping[str, np.ndarray]) -> pd.DataFrame:
    """True and false positives kept by each setting (the paper's Table III).

    Parameters
    ----------
    labels : array-like of shape (n_boxes,)
        1 for a real box (see :func:`~valid_sklearn.label_detections`), 0 for a false one.
    kept : mapping of str to array-like of bool
        Setting name -> which boxes it keeps, aligned with ``labels``.

    Returns
    -------
    counts : DataFrame
        Index ``setting``; columns ``tp, fp`` (kept), ``tp_loss`` and ``fp_reduction`` (the
        fractions of all true / false positives dropped).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.report import tp_fp_counts
    >>> y = np.array([1, 1, 0, 0, 0, 0])
    >>> tp_fp_counts(y, {"LiDAR only": np.ones(6, bool),
    ...                  "rule": np.array([1, 1, 1, 0, 0, 0], bool)})
                tp  fp  tp_loss  fp_reduction
    setting
    LiDAR only   2   4      0.0          0.00
    rule         2   1      0.0          0.75
    """
    y = np.asarray(labels).astype(bool)
    rows = []
    for name, mask in kept.items():
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != y.shape:
            raise ValueError(
                f"kept[{name!r}]: got {mask.shape[0]} flags; expected one per "
                f"labelled box ({y.shape[0]})"
            )
        tp, fp = int((mask & y).sum()), int((mask & ~y).sum())
        rows.append(
            {
                "setting": name,
                "tp": tp,
                "fp": fp,
                "tp_loss": 1 - tp / max(int(y.sum()), 1),
                "fp_reduction": 1 - fp / max(int((~y).sum()), 1),
            }
        )
    return pd.DataFrame(rows).set_index("setting")


def ap_table(results: Mapping[str, pd.DataFrame], class_name: str = "Car") -> pd.DataFrame:
    """Average precision per setting, metric, difficulty and recall points (Table I).

    Parameters
    ----------
    results : mapping of str to DataFrame
        Setting name -> :func:`~valid_sklearn.kitti_evaluate` output.
    class_name : str, default='Car'

    Returns
    -------
    table : DataFrame
        Index ``setting``; columns a MultiIndex ``(metric, difficulty, 'R40' | 'R11')``.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import kitti_evaluate
    >>> from valid_sklearn.report import ap_table
    >>> data = load_kitti_val()
    >>> res = kitti_evaluate(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"])
    >>> ap_table({"Point-GNN": res})["3d"].round(2)
    difficulty  easy        moderate        hard
    recall       R40    R11      R40    R11    R40    R11
    setting
    Point-GNN  90.85  87.89    82.29  78.34  77.72  77.38
    """
    frames = []
    for name, res in results.items():
        part = res[res["class"] == class_name].melt(
            id_vars=["metric", "difficulty"],
            value_vars=["ap_r40", "ap_r11"],
            var_name="recall",
            value_name="ap",
        )
        part["setting"] = name
        frames.append(part)
    long = pd.concat(frames, ignore_index=True)
    long["recall"] = long["recall"].map({"ap_r40": "R40", "ap_r11": "R11"})
    table = long.pivot_table(
        index="setting", columns=["metric", "difficulty", "recall"], values="ap", sort=False
    )
    metrics = [m for m in ("2d", "bev", "3d", "aos") if m in table.columns.get_level_values(0)]
    order = [
        (m, d, r)
        for m in metrics
        for d in ("easy", "moderate", "hard")
        for r in ("R40", "R11")
        if (m, d, r) in table.columns
    ]
    return table.reindex(
        columns=pd.MultiIndex.from_tuples(order, names=["metric", "difficulty", "recall"]),
        index=list(results),
    )


def confidence_bands(
    scores: np.ndarray, labels: np.ndarray, edges=None, n_bands: int = 10
) -> pd.DataFrame:
    """True and false positives per confidence band (the paper's Fig. 3).

    Parameters
    ----------
    scores : array-like of shape (n_boxes,)
    labels : array-like of shape (n_boxes,)
        1 for real boxes.
    edges : array-like, default=None
        Band edges; ``None`` takes ``n_bands`` quantile bands, so unnormalised LiDAR scores
        (Point-GNN's run 0.25 to 187) and probabilities are read alike.
    n_bands : int, default=10

    Returns
    -------
    bands : DataFrame
        Columns ``band`` (interval), ``low``, ``high``, ``tp``, ``fp``, ``fp_share``.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.report import confidence_bands
    >>> confidence_bands(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0, 0, 1, 0]),
    ...                  edges=[0, 0.5, 1])[["low", "high", "tp", "fp"]]
       low  high  tp  fp
    0  0.0   0.5   0   2
    1  0.5   1.0   1   1
    """
    s = np.asarray(scores, dtype=float)
    y = np.asarray(labels).astype(bool)
    if edges is None:
        edges = np.unique(np.quantile(s, np.linspace(0, 1, n_bands + 1)))
    edges = np.asarray(edges, dtype=float)
    band = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(edges) - 2)
    tp = np.bincount(band[y], minlength=len(edges) - 1)
    fp = np.bincount(band[~y], minlength=len(edges) - 1)
    with np.errstate(invalid="ignore"):
        share = fp / (tp + fp)
    return pd.DataFrame(
        {
            "band": pd.IntervalIndex.from_breaks(edges, closed="left"),
            "low": edges[:-1],
            "high": edges[1:],
            "tp": tp,
            "fp": fp,
            "fp_share": share,
        }
    )


def difficulty_counts(
    results: Mapping[str, pd.DataFrame],
    metric: str = "3d",
    class_name: str = "Car",
    baseline: str | None = None,
) -> pd.DataFrame:
    """The devkit's true and false positives per difficulty, for each setting.

    These are the evaluation's own counts with every detection kept: a true positive matches
    a ground-truth box of that difficulty (one box each), a false positive matches nothing
    and lies in no DontCare region; boxes matched to neutral ground truth or too small for the
    difficulty count as neither.

    Parameters
    ----------
    results : mapping of str to DataFrame
        Setting name -> :func:`~valid_sklearn.kitti_evaluate` output.
    metric : str, default='3d'
    class_name : str, default='Car'
    baseline : str, default=None
        A setting to compare with: adds ``fp_reduction`` and ``tp_loss`` against it.

    Returns
    -------
    counts : DataFrame
        Index ``(setting, difficulty)``; columns ``n_gt, tp, fp, fn`` and, with a baseline,
        ``tp_loss, fp_reduction``.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import kitti_evaluate
    >>> from valid_sklearn.report import difficulty_counts
    >>> data = load_kitti_val()
    >>> res = kitti_evaluate(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"])
    >>> difficulty_counts({"Point-GNN": res})
                          n_gt    tp    fp    fn
    setting   difficulty
    Point-GNN easy        2906  2697  1384   164
              moderate    7874  6727  3690  1058
              hard       10960  8968  3690  1899
    """
    parts = []
    for name, res in results.items():
        rows = res[(res["class"] == class_name) & (res["metric"] == metric)]
        parts.append(rows[["difficulty", "n_gt", "tp", "fp", "fn"]].assign(setting=name))
    table = pd.concat(parts).set_index(["setting", "difficulty"])
    if baseline is not None:
        base = table.loc[baseline]
        diff = table.index.get_level_values("difficulty")
        table["tp_loss"] = 1 - table["tp"].to_numpy() / base.loc[diff, "tp"].to_numpy()
        table["fp_reduction"] = 1 - table["fp"].to_numpy() / base.loc[diff, "fp"].to_numpy()
    return table


#: Columns that hold counts of boxes (the devkit's and the labels').
_COUNT_PREFIXES = ("TP ", "FP ", "FN ")
_COUNT_NAMES = ("tp", "fp", "fn", "n_gt", "n_splits")


def readable(table: pd.DataFrame, decimals: int = 2) -> pd.DataFrame:
    """A table for people, as text: counts as whole numbers, other numbers with
    ``decimals`` decimals, nothing where there is no value.

    Count columns (``TP easy``, ``FP hard``, ``tp``, ``n_gt`` ...; means over splits are
    rounded) print as integers. The demo prints these tables and writes them as CSV the same
    way; its tidy tables (``splits.csv``, ``summary.csv``) keep every digit.

    Examples
    --------
    >>> import numpy as np
    >>> import pandas as pd
    >>> from valid_sklearn.report import readable
    >>> t = pd.DataFrame({"TP easy": [1436.0, np.nan], "AP easy": [91.5, 92.125]})
    >>> print(readable(t).to_string())
      TP easy AP easy
    0    1436   91.50
    1           92.12
    """
    out = table.astype(object).copy()
    for col in table.columns:
        name = col if isinstance(col, str) else " ".join(map(str, col)).strip()
        count = (name.startswith(_COUNT_PREFIXES) and not name.endswith("%")) or (
            name in _COUNT_NAMES
        )
        whole = count or table[col].dtype.kind in "iub"
        out[col] = [_cell(v, whole, decimals) for v in table[col]]
    return out


def _cell(value, whole: bool, decimals: int) -> str:
    if isinstance(value, str):
        return value
    if value is None or pd.isna(value):
        return ""
    return f"{value:.0f}" if whole else f"{value:.{decimals}f}"


#: KITTI's occlusion levels (the labels' ``occluded`` field)
OCCLUSION_LEVELS = {
    "0": "0 fully visible",
    "1": "1 partly occluded",
    "2": "2 largely occluded",
    "3": "3 unknown",
}


def strata_table(
    strata: pd.DataFrame,
    by: str = "distance",
    difficulty: str = "moderate",
    methods: Mapping[str, str] | None = None,
    baseline: str = "LiDAR only",
) -> pd.DataFrame:
    """3D AP per stratum of each setting and its gain over the LiDAR detector, over splits.

    Parameters
    ----------
    strata : DataFrame
        :func:`~valid_sklearn.experiment.run_experiment`'s ``strata`` rows.
    by : str, default='distance'
        Which breakdown (``strata['by']``).
    difficulty : str, default='moderate'
    methods : mapping of str to str, default=None
        Column label -> setting prefix (e.g. ``{'VaLID': 'VaLID '}``); the camera is the rest
        of the setting name. ``None``: VaLID and the CLOCs-style peer.
    baseline : str, default='LiDAR only'

    Returns
    -------
    table : DataFrame
        Index ``(lidar, class, camera, stratum)``; columns ``n_gt`` (the stratum's ground
        truth), the baseline's AP and, per method, its AP gain (means over the splits).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.report import strata_table
    >>> rows = pd.DataFrame({"lidar": "L", "seed": 0, "class": "Car", "by": "distance",
    ...     "difficulty": "moderate", "stratum": ["0-20 m", "40+ m"] * 2, "n_gt": [10, 5] * 2,
    ...     "setting": ["LiDAR only"] * 2 + ["VaLID cam"] * 2, "ap_r40": [90.0, 50, 91, 56]})
    >>> strata_table(rows, methods={"VaLID": "VaLID "})
                                n_gt  LiDAR only AP  VaLID gain
    lidar class camera stratum
    L     Car   cam    0-20 m   10.0           90.0         1.0
                       40+ m     5.0           50.0         6.0
    """
    methods = {"VaLID": "VaLID ", "CLOCs-style": "CLOCs-style "} if methods is None else methods
    own = strata[(strata["by"] == by) & (strata["difficulty"] == difficulty)]
    order = list(dict.fromkeys(own["stratum"]))
    keys = ["lidar", "seed", "class", "stratum"]
    base = own[own["setting"] == baseline].set_index(keys)
    parts = []
    for label, prefix in methods.items():
        mine = own[own["setting"].str.startswith(prefix)]
        camera = mine["setting"].str[len(prefix) :]
        # the camera settings themselves, not the controls or the other methods
        plain = ~camera.str.contains(",|\\+|@|paper recipe|no camera", regex=True)
        mine, camera = mine[plain], camera[plain]
        gain = (
            mine["ap_r40"].to_numpy()
            - base.loc[pd.MultiIndex.from_frame(mine[keys]), "ap_r40"].to_numpy()
        )
        parts.append(mine.assign(camera=camera, value=gain, column=f"{label} gain"))
    both = pd.concat(parts, ignore_index=True)
    cameras = list(dict.fromkeys(both["camera"]))
    table = both.pivot_table(
        index=["lidar", "class", "camera", "stratum"], columns="column", values="value"
    )
    table = table[[f"{label} gain" for label in methods if f"{label} gain" in table]]
    ref = base.groupby(level=["lidar", "class", "stratum"])[["n_gt", "ap_r40"]].mean()
    ref = ref.rename(columns={"ap_r40": f"{baseline} AP"})
    table = table.join(ref, on=["lidar", "class", "stratum"])
    table = table[["n_gt", f"{baseline} AP", *[c for c in table if c.endswith(" gain")]]]
    table = table.reindex(
        sorted(
            table.index,
            key=lambda k: (k[0], k[1], cameras.index(k[2]), order.index(k[3])),
        )
    )
    table.columns.name = None
    # a stratum without labels has no AP (0 would read as a verdict)
    table.loc[table["n_gt"] == 0, [c for c in table if c != "n_gt"]] = np.nan
    if by == "occlusion":  # KITTI's occlusion levels, named
        table = table.rename(index=OCCLUSION_LEVELS, level="stratum")
    return table


#: the metrics of :func:`metric_gains`, as ``evaluate`` prints them
_METRIC_NAMES = {"2d": "2D", "bev": "BEV", "3d": "3D", "aos": "AOS"}


def metric_gains(rows: pd.DataFrame, settings: Sequence[str], baseline: str) -> pd.DataFrame:
    """The AP R40 gain of ``settings`` over ``baseline`` on every metric ``evaluate`` prints.

    Parameters
    ----------
    rows : DataFrame
        :func:`~valid_sklearn.experiment.run_experiment` rows (``ap3d_*``, ``ap2d_*``,
        ``apbev_*``, ``apaos_*`` per lidar, seed, setting and class).
    settings : sequence of str
    baseline : str
        The setting the gains are over (LiDAR only).

    Returns
    -------
    gains : DataFrame
        Index (lidar, class, setting, metric), rows grouped by (lidar, class); columns
        ``easy``, ``moderate``, ``hard`` (means over the seeds) and ``worst``, the lowest
        gain of the row's difficulties on any seed.
    """
    keys = ["lidar", "seed", "class"]
    cols = [f"ap{m}_{d}" for m in _METRIC_NAMES for d in _DIFFICULTIES if f"ap{m}_{d}" in rows]
    base = rows[rows["setting"] == baseline].set_index(keys)[cols]
    own = rows[rows["setting"].isin(list(settings))].set_index(keys)
    gain = own[cols].sub(base.reindex(own.index)).assign(setting=own["setting"]).reset_index()
    long = gain.melt(["lidar", "class", "setting", "seed"], cols, "column", "gain")
    long["metric"] = long["column"].str[2:].str.split("_").str[0].map(_METRIC_NAMES)
    long["difficulty"] = long["column"].str.split("_").str[1]
    index = ["lidar", "class", "setting", "metric"]
    table = long.pivot_table(index=index, columns="difficulty", values="gain", sort=False)
    worst = long.groupby(index, sort=False)["gain"].min()
    table = table[list(_DIFFICULTIES)].assign(worst=worst)
    order = {
        k: i
        for i, k in enumerate(
            dict.fromkeys(zip(own.index.get_level_values(0), own.index.get_level_values(2)))
        )
    }
    rank = [order[(a, b)] for a, b, *_ in table.index]  # fmt: skip
    return table.iloc[np.argsort(rank, kind="stable")]
