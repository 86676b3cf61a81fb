"""The experiment over frame splits: gains over the LiDAR detector summarised (mean, spread,
range), the paper's Table I, and its TED-S Tables I and II beside ours."""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["PAPER_TED", "paper_table", "summarise_splits", "ted_table"]

_DIFFICULTIES = ("easy", "moderate", "hard")


def _gain(rows: pd.DataFrame, column: str, baseline: str) -> np.ndarray:
    """``column`` minus the baseline setting's value in the same split, LiDAR and class."""
    key = ["lidar", "seed", "class"]
    base = rows[rows["setting"] == baseline].set_index(key)[column]
    return rows[column].to_numpy() - base.reindex(pd.MultiIndex.from_frame(rows[key])).to_numpy()


def summarise_splits(rows: pd.DataFrame, baseline: str = "LiDAR only") -> pd.DataFrame:
    """Mean and spread over frame splits, with 3D AP gains against ``baseline`` per split.

    Parameters
    ----------
    rows : DataFrame
        :func:`~valid_sklearn.experiment.run_split` rows of one or more seeds (and LiDAR
        tables): columns ``lidar, seed, setting, class, tp_loss, fp_reduction, ap3d_easy,
        ap3d_moderate, ap3d_hard``.
    baseline : str, default='LiDAR only'

    Returns
    -------
    summary : DataFrame
        Index ``(lidar, class, setting)``; for each of ``tp_loss, fp_reduction, ap3d_easy,
        ap3d_moderate, ap3d_hard, gain_easy, gain_moderate, gain_hard`` (and ``fit_s``
        where ``rows`` has it) its ``mean``, ``std``, ``min`` and ``max`` over the splits
        (two column levels), and ``n_splits``.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.report import summarise_splits
    >>> rows = pd.DataFrame({"lidar": "L", "seed": [1, 1, 2, 2], "class": "Car",
    ...     "setting": ["LiDAR only", "VaLID"] * 2, "tp_loss": [0, 0.01, 0, 0.02],
    ...     "fp_reduction": [0, 0.5, 0, 0.6], "ap3d_easy": [90.0, 91, 89, 91],
    ...     "ap3d_moderate": [80.0, 81, 80, 80.5], "ap3d_hard": [70.0, 70, 70, 70]})
    >>> summarise_splits(rows).loc[("L", "Car", "VaLID"), "gain_easy"].round(4).tolist()
    [1.5, 0.7071, 1.0, 2.0]
    """
    rows = rows.assign(**{f"gain_{d}": _gain(rows, f"ap3d_{d}", baseline) for d in _DIFFICULTIES})
    values = ["tp_loss", "fp_reduction"] + [f"ap3d_{d}" for d in _DIFFICULTIES]
    values += [f"gain_{d}" for d in _DIFFICULTIES]
    values += [c for c in ("fit_s",) if c in rows]
    g = rows.groupby(["lidar", "class", "setting"], sort=False)[values]
    stats = {"mean": g.mean(), "std": g.std(ddof=1), "min": g.min(), "max": g.max()}
    out = pd.concat(stats, axis=1).swaplevel(axis=1)
    out = out[[(v, s) for v in values for s in stats]]
    out[("n_splits", "")] = g.size()
    return out


def paper_table(rows: pd.DataFrame, settings=None, baseline: str = "LiDAR only") -> pd.DataFrame:
    """The paper's Table I over frame splits: devkit TP/FP (Easy, Hard) and 3D AP R40.

    Parameters
    ----------
    rows : DataFrame
        :func:`~valid_sklearn.experiment.run_split` rows (several seeds averaged).
    settings : list of str, default=None
        The settings to show besides ``baseline``; ``None``: all.
    baseline : str, default='LiDAR only'

    Returns
    -------
    table : DataFrame
        Index ``(lidar, class, setting)``; columns the means over splits of the devkit's
        ``TP easy, FP easy, TP hard, FP hard``, ``AP easy, AP moderate, AP hard`` (3D, R40;
        ``2D AP easy`` ... too where ``rows`` has ``ap2d_*``), the gain in AP moderate
        against ``baseline`` and its spread (``+-``).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.report import paper_table
    >>> rows = pd.DataFrame({"lidar": "L", "seed": [1, 1, 2, 2], "class": "Car",
    ...     "setting": ["LiDAR only", "VaLID"] * 2, "devkit_tp_easy": [10, 9, 12, 12],
    ...     "devkit_fp_easy": [8, 2, 6, 2], "devkit_tp_hard": [20, 19, 22, 22],
    ...     "devkit_fp_hard": [9, 3, 7, 3], "ap3d_easy": [90.0, 91, 89, 91],
    ...     "ap3d_moderate": [80.0, 81, 80, 80.5], "ap3d_hard": [70.0, 70, 70, 70]})
    >>> paper_table(rows).loc[("L", "Car", "VaLID"), ["FP easy", "gain moderate", "+-"]]
    FP easy          2.000000
    gain moderate    0.750000
    +-               0.353553
    Name: (L, Car, VaLID), dtype: float64
    """
    names = {
        "devkit_tp_easy": "TP easy",
        "devkit_fp_easy": "FP easy",
        "devkit_tp_hard": "TP hard",
        "devkit_fp_hard": "FP hard",
        "ap3d_easy": "AP easy",
        "ap3d_moderate": "AP moderate",
        "ap3d_hard": "AP hard",
    }
    names.update({f"ap2d_{d}": f"2D AP {d}" for d in _DIFFICULTIES if f"ap2d_{d}" in rows})
    if settings is not None:
        rows = rows[rows["setting"].isin([baseline, *settings])]
    g = rows.groupby(["lidar", "class", "setting"], sort=False)
    table = g[list(names)].mean().rename(columns=names)
    gain = _gain(rows, "ap3d_moderate", baseline)
    gains = rows.assign(gain=gain).groupby(["lidar", "class", "setting"], sort=False)["gain"]
    table["gain moderate"] = gains.mean()
    table["+-"] = gains.std(ddof=1)
    return table


#: The VaLID paper's own TED-S numbers (Vats, Nizam and Davis, arXiv 2409.15529, Table II:
#: 3D and 2D AP R40 of Car on KITTI val), quoted as published. Its cameras (MonoDETR,
#: YOLO-NAS, GroundingDINO) are not ours, so only the LiDAR-only row is comparable number
#: for number; for its VaLID rows the gains over TED-S are given as the range over its
#: cameras. CLOCs is the paper's peer row (on SECOND + Cascade R-CNN, another detector).
PAPER_TED: dict[str, dict[str, object]] = {
    "TED-S (paper, Table II)": {
        "AP easy": 95.23,
        "AP moderate": 87.98,
        "AP hard": 86.28,
        "2D AP easy": 98.88,
        "2D AP moderate": 96.73,
        "2D AP hard": 94.95,
    },
    "TED-S + VaLID (paper, gain range over its cameras)": {
        "AP easy": "-0.05..+0.63",
        "AP moderate": "+0.71..+0.96",
        "AP hard": "+0.36..+0.55",
    },
    "CLOCs on SECOND + Cascade R-CNN (paper's peer row)": {
        "AP easy": 92.74,
        "AP moderate": 82.90,
        "AP hard": 77.75,
    },
}


def ted_table(rows: pd.DataFrame, settings=None) -> pd.DataFrame:
    """The paper's Tables I and II for TED-S, ours beside the paper's published rows.

    Parameters
    ----------
    rows : DataFrame
        :func:`~valid_sklearn.experiment.run_split` rows holding a ``'TED-S'`` LiDAR.
    settings : list of str, default=None
        Settings shown besides LiDAR only (``None``: all).

    Returns
    -------
    table : DataFrame
        Index ``source, setting``: ``'ours'`` rows (:func:`paper_table`, means over the
        splits) then ``'paper'`` rows from :data:`PAPER_TED` (blank where the paper gives
        no number).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.report import ted_table
    >>> rows = pd.DataFrame({"lidar": "TED-S", "seed": [1, 1], "class": "Car",
    ...     "setting": ["LiDAR only", "VaLID"], "devkit_tp_easy": [10, 9],
    ...     "devkit_fp_easy": [8, 2], "devkit_tp_hard": [20, 19], "devkit_fp_hard": [9, 3],
    ...     "ap3d_easy": [95.0, 95.2], "ap3d_moderate": [88.0, 88.5],
    ...     "ap3d_hard": [86.0, 86.4]})
    >>> ted_table(rows).loc[("paper", "TED-S (paper, Table II)"), "AP moderate"]
    87.98
    """
    ours = paper_table(rows[rows["lidar"] == "TED-S"], settings=settings)
    ours = ours.droplevel(["lidar", "class"]).drop(columns=["gain moderate", "+-"])
    paper = pd.DataFrame.from_dict(PAPER_TED, orient="index").reindex(columns=ours.columns)
    return pd.concat({"ours": ours.astype(object), "paper": paper}, names=["source", "setting"])
