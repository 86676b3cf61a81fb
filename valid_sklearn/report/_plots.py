"""Figures as Display objects (``from_*`` constructors, ``plot(ax=)``).

matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..metrics._kitti import N_SAMPLE_PTS

__all__ = ["ConfidenceBandDisplay", "FPReductionDisplay", "KittiPRCurveDisplay"]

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
        title = f"{class_name} {_METRIC_NAMES.get(metric, metric)} precision-recall (KITTI val)"
        return cls(curves, title).plot(ax=ax)

    def plot(self, ax=None):
        """Draw on ``ax`` (a new figure when None); returns self."""
        ax = _axes(ax)
        recall = np.linspace(0, 1, N_SAMPLE_PTS)
        self.lines_ = []
        for label, precision in self.curves.items():
            (line,) = ax.plot(recall, precision, drawstyle="steps-post", label=label)
            self.lines_.append(line)
        ax.set(
            xlabel="Recall",
            ylabel="Interpolated precision",
            xlim=(0, 1),
            ylim=(0, 1.02),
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
        from ._tables import confidence_bands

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
        ax.legend(fontsize="small")
        self.ax_, self.figure_ = ax, ax.figure
        return self


class FPReductionDisplay:
    """False positives before and after verification, per setting (the paper's Fig. 6).

    Parameters
    ----------
    counts : DataFrame
        :func:`~valid_sklearn.report.tp_fp_counts` output; the row named ``baseline`` gives
        the "before" bar.
    baseline : str, default='LiDAR only'

    Attributes
    ----------
    ax_, figure_

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from valid_sklearn.report import FPReductionDisplay, tp_fp_counts
    >>> y = np.array([1, 0, 0, 0])
    >>> counts = tp_fp_counts(y, {"LiDAR only": np.ones(4, bool),
    ...                           "VaLID": np.array([1, 1, 0, 0], bool)})
    >>> FPReductionDisplay(counts).plot().ax_.get_title()
    'False positives before and after verification'
    """

    def __init__(self, counts: pd.DataFrame, baseline: str = "LiDAR only"):
        self.counts = counts
        self.baseline = baseline

    @classmethod
    def from_counts(cls, counts: pd.DataFrame, baseline: str = "LiDAR only", ax=None):
        """Same as the constructor followed by :meth:`plot`."""
        return cls(counts, baseline).plot(ax=ax)

    def plot(self, ax=None):
        """Draw on ``ax`` (a new figure when None); returns self."""
        ax = _axes(ax)
        after = self.counts.drop(index=self.baseline, errors="ignore")
        before = int(self.counts.loc[self.baseline, "fp"])
        x = np.arange(len(after))
        ax.bar(x - 0.2, [before] * len(after), width=0.4, color="tab:gray", label="before")
        bars = ax.bar(x + 0.2, after["fp"], width=0.4, color="tab:blue", label="after")
        for bar, red in zip(bars, after["fp_reduction"]):
            ax.annotate(
                f"-{red:.0%}",
                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize="small",
            )
        ax.set_xticks(x, after.index, rotation=30, ha="right", fontsize="small")
        ax.set(
            ylabel="False positives (3D IoU < 0.7)",
            title="False positives before and after verification",
            ylim=(0, 1.2 * max(before, 1)),
        )
        ax.legend(fontsize="small", ncols=2, loc="upper right")
        self.ax_, self.figure_ = ax, ax.figure
        return self
