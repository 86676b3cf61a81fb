"""Figures as Display objects (``from_*`` constructors, ``plot(ax=)``).

matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..metrics._devkit import N_SAMPLE_PTS

__all__ = ["ConfidenceBandDisplay", "FPReductionDisplay", "KittiPRCurveDisplay", "StrataDisplay"]

_METRIC_NAMES = {"2d": "2D", "bev": "BEV", "3d": "3D", "aos": "AOS"}


def _axes(ax):
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots()
    return ax


class KittiPRCurveDisplay:
    """Interpolated precision-recall curves from the devkit's 41 points (the paper's Fig. 2).

    Parameters
    ----------
    curves : dict of str to ndarray of shape (41,)
        Label -> interpolated precision at recall 0, 1/40, ..., 1.
    title : str, default=''

    Attributes
    ----------
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure
    lines_ : list of Line2D

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import kitti_evaluate
    >>> from valid_sklearn.report import KittiPRCurveDisplay
    >>> data = load_kitti_val()
    >>> res = kitti_evaluate(data.lidar["pointgnn"], data.ground_truth, metrics=["3d"])
    >>> disp = KittiPRCurveDisplay.from_results({"Point-GNN": res}, metric="3d")
    >>> [line.get_label() for line in disp.lines_]
    ['Point-GNN easy', 'Point-GNN moderate', 'Point-GNN hard']
    """

    def __init__(self, curves: Mapping[str, np.ndarray], title: str = ""):
        self.curves = dict(curves)
        self.title = title

    @classmethod
    def from_results(
        cls,
        results: Mapping[str, pd.DataFrame],
        class_name: str = "Car",
        metric: str = "3d",
        difficulties=("easy", "moderate", "hard"),
        ax=None,
    ):
        """Curves of several :func:`~valid_sklearn.kitti_evaluate` results, then plot."""
        curves = {}
        for name, res in results.items():
            rows = res[(res["class"] == class_name) & (res["metric"] == metric)]
            for d in difficulties:
                row = rows[rows["difficulty"] == d]
                if len(row):
                    curves[f"{name} {d}"] = row["precision"].iloc[0]
        title = f"{class_name} {_METRIC_NAMES.get(metric, metric)} precision-recall"
        return cls(curves, title).plot(ax=ax)

    def plot(self, ax=None):
        """Draw on ``ax`` (a new figure when None); returns self."""
        ax = _axes(ax)
        recall = np.linspace(0, 1, N_SAMPLE_PTS)
        self.lines_ = []
        for label, precision in self.curves.items():
            (line,) = ax.plot(recall, precision, drawstyle="steps-post", label=label)
            self.lines_.append(line)
        # the y-axis spans what the curves show before they drop at their largest recall,
        # so that differences of a few points stay visible
        shown = [p[p > 0] for p in map(np.asarray, self.curves.values())]
        low = min((float(p[: max(len(p) - 1, 1)].min()) for p in shown if p.size), default=0.0)
        ax.set(
            xlabel="Recall",
            ylabel="Interpolated precision",
            xlim=(0, 1),
            ylim=(max(0.0, low - 0.05), 1.01),
            title=self.title,
        )
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize="small")
        self.ax_, self.figure_ = ax, ax.figure
        return self


class ConfidenceBandDisplay:
    """True and false positives per confidence band, stacked bars (the paper's Fig. 3).

    Parameters
    ----------
    bands : DataFrame
        :func:`~valid_sklearn.report.confidence_bands` output.
    title : str, default=''

    Attributes
    ----------
    ax_, figure_

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from valid_sklearn.report import ConfidenceBandDisplay, confidence_bands
    >>> bands = confidence_bands(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0, 0, 1, 0]),
    ...                          edges=[0, 0.5, 1])
    >>> ConfidenceBandDisplay(bands, "toy").plot().ax_.get_ylabel()
    'Boxes'
    """

    def __init__(self, bands: pd.DataFrame, title: str = ""):
        self.bands = bands
        self.title = title

    @classmethod
    def from_predictions(
        cls, scores, labels, edges=None, n_bands: int = 10, title: str = "", ax=None
    ):
        """Bands of scores labelled real/false, then plot."""
        from ._outcomes import confidence_bands

        return cls(confidence_bands(scores, labels, edges, n_bands), title).plot(ax=ax)

    def plot(self, ax=None):
        """Draw on ``ax`` (a new figure when None); returns self."""
        ax = _axes(ax)
        x = np.arange(len(self.bands))
        ax.bar(x, self.bands["tp"], color="tab:green", label="true positives")
        ax.bar(
            x, self.bands["fp"], bottom=self.bands["tp"], color="tab:red", label="false positives"
        )
        labels = [f"{lo:.3g}-{hi:.3g}" for lo, hi in zip(self.bands["low"], self.bands["high"])]
        ax.set_xticks(x, labels, rotation=45, ha="right", fontsize="small")
        ax.set(xlabel="Confidence band", ylabel="Boxes", title=self.title)
        ax.margins(y=0.15)  # room above the bars for the legend
        ax.legend(fontsize="small", loc="upper center", ncols=2)
        self.ax_, self.figure_ = ax, ax.figure
        return self


class FPReductionDisplay:
    """False positives removed and true positives lost, side by side (the paper's Fig. 6).

    Two panels share the settings: the share of false positives each setting removes and
    the share of true positives it loses, per LiDAR detector and class, as means over frame
    splits with their range (lowest to highest split) as error bars.

    Parameters
    ----------
    summary : DataFrame
        :func:`~valid_sklearn.report.summarise_splits` output (index ``lidar, class,
        setting``).
    settings : list of str, default=None
        The settings to draw (default: every one but the ``baseline``).
    baseline : str, default='LiDAR only'

    Attributes
    ----------
    axes_ : ndarray of two matplotlib Axes
    figure_ : matplotlib Figure

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import pandas as pd
    >>> from valid_sklearn.report import FPReductionDisplay, summarise_splits
    >>> rows = pd.DataFrame({"lidar": "L", "seed": [1, 1, 2, 2], "class": "Car",
    ...     "setting": ["LiDAR only", "VaLID"] * 2, "tp_loss": [0, 0.01, 0, 0.02],
    ...     "fp_reduction": [0, 0.5, 0, 0.6], "ap3d_easy": 1.0, "ap3d_moderate": 1.0,
    ...     "ap3d_hard": 1.0})
    >>> disp = FPReductionDisplay(summarise_splits(rows)).plot()
    >>> [ax.get_title() for ax in disp.axes_]
    ['False positives removed', 'True positives lost']
    """

    def __init__(self, summary: pd.DataFrame, settings=None, baseline: str = "LiDAR only"):
        self.summary = summary
        self.settings = settings
        self.baseline = baseline

    @classmethod
    def from_summary(cls, summary: pd.DataFrame, settings=None, baseline="LiDAR only", axes=None):
        """Same as the constructor followed by :meth:`plot`."""
        return cls(summary, settings, baseline).plot(axes=axes)

    def plot(self, axes=None):
        """Draw on two ``axes`` (a new figure when None); returns self."""
        import matplotlib.pyplot as plt

        if axes is None:
            _, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=False)
        axes = np.asarray(axes).ravel()
        table = self.summary
        settings = self.settings or [
            s for s in dict.fromkeys(table.index.get_level_values("setting")) if s != self.baseline
        ]
        groups = list(
            dict.fromkeys(zip(*(table.index.get_level_values(k) for k in ("lidar", "class"))))
        )
        width = 0.8 / max(len(settings), 1)
        x = np.arange(len(groups))
        for ax, measure, title in zip(
            axes, ("fp_reduction", "tp_loss"), ("False positives removed", "True positives lost")
        ):
            for k, setting in enumerate(settings):
                rows = [
                    table.loc[(lid, cls, setting)] if (lid, cls, setting) in table.index else None
                    for lid, cls in groups
                ]
                mean = np.array(
                    [100 * r[(measure, "mean")] if r is not None else np.nan for r in rows]
                )
                # the range over the splits: honest for shares bounded by 0 and 100
                low = np.array(
                    [100 * r[(measure, "min")] if r is not None else np.nan for r in rows]
                )
                high = np.array(
                    [100 * r[(measure, "max")] if r is not None else np.nan for r in rows]
                )
                spread = int(np.nanmax([r[("n_splits", "")] for r in rows if r is not None]))
                ax.bar(
                    x - 0.4 + width * (k + 0.5),
                    mean,
                    width,
                    # one split has no range to show
                    yerr=np.nan_to_num([mean - low, high - mean]) if spread > 1 else None,
                    capsize=2,
                    label=setting,
                )
            ax.set_xticks(x, [f"{lid}\n{cls}" for lid, cls in groups], fontsize="small")
            ax.set(ylabel="% of the LiDAR detector's boxes of that kind", title=title)
            ax.grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize="x-small", loc="upper left")
        self.axes_, self.figure_ = axes, axes[0].figure
        return self


class StrataDisplay:
    """3D AP per stratum (e.g. distance band), the LiDAR detector beside the fusions.

    One panel per (LiDAR, class): grouped bars of each setting's AP in every stratum, the
    mean over the splits, from :func:`~valid_sklearn.experiment.run_experiment`'s
    ``strata`` rows.

    Parameters
    ----------
    strata : DataFrame
    settings : list of str
        The settings drawn, e.g. ``['LiDAR only', 'VaLID both cameras',
        'CLOCs-style both cameras']``.
    by : str, default='distance'
    difficulty : str, default='moderate'

    Attributes
    ----------
    axes_ : ndarray of matplotlib Axes
    figure_ : matplotlib Figure

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import pandas as pd
    >>> from valid_sklearn.report import StrataDisplay
    >>> rows = pd.DataFrame({"lidar": "L", "seed": 0, "class": "Car", "by": "distance",
    ...     "difficulty": "moderate", "stratum": ["0-20 m", "40+ m"] * 2,
    ...     "setting": ["LiDAR only"] * 2 + ["VaLID"] * 2, "ap_r40": [90.0, 50, 91, 56]})
    >>> disp = StrataDisplay.from_strata(rows, ["LiDAR only", "VaLID"])
    >>> [round(float(b.get_height()), 1) for b in disp.axes_[0].patches]
    [90.0, 50.0, 91.0, 56.0]
    """

    def __init__(self, strata: pd.DataFrame, settings, by="distance", difficulty="moderate"):
        self.strata, self.settings = strata, list(settings)
        self.by, self.difficulty = by, difficulty

    @classmethod
    def from_strata(cls, strata, settings, by="distance", difficulty="moderate", axes=None):
        """Build and draw (``axes``: one per (LiDAR, class), new figure when None)."""
        return cls(strata, settings, by, difficulty).plot(axes=axes)

    def plot(self, axes=None):
        """Draw; returns self."""
        import matplotlib.pyplot as plt

        own = self.strata[
            (self.strata["by"] == self.by) & (self.strata["difficulty"] == self.difficulty)
        ]
        own = own[own["setting"].isin(self.settings)]
        groups = list(dict.fromkeys(zip(own["lidar"], own["class"])))
        if axes is None:
            _, axes = plt.subplots(1, len(groups), figsize=(4.4 * len(groups), 4.2))
        axes = np.atleast_1d(axes).ravel()
        mean = own.groupby(["lidar", "class", "setting", "stratum"], sort=False)["ap_r40"].mean()
        names = list(dict.fromkeys(own["stratum"]))
        width = 0.8 / max(len(self.settings), 1)
        for ax, (lidar, cls) in zip(axes, groups):
            x = np.arange(len(names))
            for k, setting in enumerate(self.settings):
                ap = [mean.get((lidar, cls, setting, s), np.nan) for s in names]
                ax.bar(x - 0.4 + width * (k + 0.5), ap, width, label=setting)
            ax.set_xticks(x, names)
            ax.set(
                title=f"{lidar} {cls}, 3D {self.difficulty}",
                xlabel=self.by,
                ylabel="AP R40 (%)",
                ylim=(0, 100),
            )
            ax.grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize="x-small", loc="lower left")
        self.axes_, self.figure_ = axes, axes[0].figure
        return self
