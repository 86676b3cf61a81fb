"""The experiment's pictures: the summary as a long table, the confidence bands, the
figures and the frame views that :func:`~valid_sklearn.experiment.run_demo` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.utils import Bunch

from ..labels import label_detections
from ..report import confidence_bands
from ..rescoring import rescore_detections
from ..tables import known_frames
from ._protocol import CAMERAS, CLOCS, DEFAULT, LIDAR_ONLY, LIDARS, SETTINGS, _Split, split_frames


def _long_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary as a tidy table: one row per (lidar, class, setting, measure)."""
    flat = summary.drop(columns="n_splits", level=0)
    long = flat.stack(level=0, future_stack=True).reset_index()
    long = long.rename(columns={long.columns[3]: "measure"})
    return long.merge(
        summary[("n_splits", "")].rename("n_splits").reset_index(),
        on=["lidar", "class", "setting"],
    )


def _bands(data: Bunch, seed: int) -> pd.DataFrame:
    """TP/FP per score decile on the test half, for each LiDAR and camera (Car boxes)."""
    gt = data.ground_truth
    parts = []
    for key, table in [*data.lidar.items(), *data.cameras.items()]:
        is_lidar = key in data.lidar
        frames = split_frames(known_frames(data.lidar[next(iter(data.lidar))]), seed)[1]
        cars = table[(table["type"] == "Car").to_numpy() & table["frame"].isin(frames)]
        labels = label_detections(cars, gt, metric="3d" if is_lidar else "2d")
        bands = confidence_bands(cars["score"], labels, n_bands=10)
        name = LIDARS.get(key, CAMERAS.get(key, key))
        parts.append(
            bands.drop(columns="band").assign(
                detector=name, kind="LiDAR (3D IoU)" if is_lidar else "camera (2D IoU)"
            )
        )
    return pd.concat(parts, ignore_index=True)[
        ["detector", "kind", "low", "high", "tp", "fp", "fp_share"]
    ]


def _figures(out: Path, exp: Bunch, bands: pd.DataFrame, seed: int, settings) -> None:
    import matplotlib.pyplot as plt

    from ..report import (
        ConfidenceBandDisplay,
        FPReductionDisplay,
        KittiPRCurveDisplay,
        StrataDisplay,
    )

    main = [f"{DEFAULT} {name}" for name in settings]
    disp = FPReductionDisplay.from_summary(exp.summary, settings=main)
    n = int(exp.summary[("n_splits", "")].max())
    disp.figure_.suptitle(
        f"VaLID on KITTI val, test halves of {n} frame split{'s' if n > 1 else ''}"
        + (" (mean; error bars: lowest to highest split)" if n > 1 else "")
    )
    disp.figure_.tight_layout()
    disp.figure_.savefig(out / "fp_reduction.png", dpi=110)

    groups = list(dict.fromkeys(zip(exp.rows["lidar"], exp.rows["class"])))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.6 * len(groups), 4.4))
    curves = exp.curves[(exp.curves["seed"] == seed) & (exp.curves["difficulty"] == "moderate")]
    for ax, (lidar, cls) in zip(np.atleast_1d(axes), groups):
        pick = curves[(curves["lidar"] == lidar) & (curves["class"] == cls)]
        shown = {
            name: pick.loc[pick["setting"] == name, "precision"].to_numpy()
            for name in (LIDAR_ONLY, main[-1])
            if (pick["setting"] == name).any()
        }
        KittiPRCurveDisplay(shown, f"{lidar} {cls}, 3D moderate\n(test half, seed {seed})").plot(
            ax=ax
        )
    fig.tight_layout()
    fig.savefig(out / "pr_curves.png", dpi=110)

    names = list(dict.fromkeys(bands["detector"]))
    fig, axes = plt.subplots(1, len(names), figsize=(4.4 * len(names), 4.2))
    for ax, name in zip(np.atleast_1d(axes), names):
        b = bands[bands["detector"] == name]
        ConfidenceBandDisplay(b, f"{name}, {b['kind'].iloc[0]}\nCar, score deciles").plot(ax=ax)
    fig.tight_layout()
    fig.savefig(out / "confidence_bands.png", dpi=110)

    camera = settings[-1]
    disp = StrataDisplay.from_strata(
        exp.strata, [LIDAR_ONLY, f"{DEFAULT} {camera}", f"{CLOCS} {camera}"], by="distance"
    )
    disp.figure_.suptitle(
        f"3D AP by distance band, {camera}, test halves of {n} frame split"
        + ("s (mean)" if n > 1 else "")
    )
    disp.figure_.tight_layout()
    disp.figure_.savefig(out / "ap_by_distance.png", dpi=110)
    plt.close("all")


def _frame_views(
    out: Path,
    data: Bunch,
    seed: int,
    lidar: str = "pointgnn",
    setting: str = "both cameras",
    n_fp_frames: int = 3,
) -> list[str]:
    """Frames of the test half where VaLID (``lidar``, the cameras of ``setting``) removed
    false positives, and one where it removed a true positive: ``frame_<id>.png``."""
    import matplotlib.pyplot as plt

    from ..report import FrameDisplay

    split = _Split(data, lidar, seed)
    pipe = split.pipeline(SETTINGS[setting])
    r = rescore_detections(pipe, split.X_te, drop_rejected=False)
    rejected = ~r["accepted"].to_numpy()
    frame = r["frame"].astype(str).to_numpy()
    fp = pd.Series(rejected & (split.y_te == 0)).groupby(frame).sum()
    picks = list(fp.sort_values(ascending=False, kind="stable").index[:n_fp_frames])
    lost = np.unique(frame[rejected & (split.y_te == 1)])
    if len(lost):
        picks.append(str(lost[0]))
    cams = {c: data.cameras[c] for c in SETTINGS[setting]}
    for f in picks:
        disp = FrameDisplay.from_detections(r, data.ground_truth, f, cams, data.image_sizes)
        what = "a true positive removed" if f in lost else f"{int(fp[f])} false positives removed"
        name = LIDARS.get(lidar, lidar)
        disp.figure_.suptitle(f"{name} + {setting}, test half (seed {seed}): {what}")
        disp.figure_.tight_layout()
        disp.figure_.savefig(out / f"frame_{f}.png", dpi=100)
        plt.close(disp.figure_)
    return picks


#: The printed tables fit a terminal this wide (wider ones wrap into column blocks; the CSV
#: files keep every column)
