"""The experiment's presentation: the paper's tables, the methods side by side, figures and
frame views, printed and written by :func:`run_demo`."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.utils import Bunch

from ..report import paper_table, ted_table
from ._figures import _bands, _figures, _frame_views, _long_summary
from ._protocol import (
    CLOCS,
    DEFAULT,
    LIDAR_ONLY,
    LIDARS,
    PAPER,
    SETTINGS,
    run_experiment,
)

__all__ = ["methods_table", "run_demo"]


#: The settings of the demo's figures: the method per camera setting.
MAIN_SETTINGS = [f"VaLID {name}" for name in SETTINGS]


WIDTH = 100
#: What only a verified setting has
_VERIFIED = ("FP removed %", "TP lost %")


def _say(text: str) -> None:
    """A paragraph of the demo's output, wrapped to the terminal width."""
    print(textwrap.fill(text.rstrip("\n"), WIDTH) + ("\n" if text.endswith("\n") else ""))


def _text(table: pd.DataFrame) -> str:
    return table.to_string(line_width=WIDTH - 4)  # pandas pads a few spaces past it


def _by_class(table: pd.DataFrame) -> pd.DataFrame:
    """Rows regrouped by (LiDAR, class), each group in its original order."""
    keys = [table.index.get_level_values(n) for n in ("lidar", "class")]
    first = {}
    rank = [first.setdefault(k, len(first)) for k in zip(*keys)]
    return table.iloc[np.argsort(rank, kind="stable")]


def _pct(v: float) -> str:
    return f"{100 * v:.1f}"


def methods_table(summary: pd.DataFrame, settings=None) -> pd.DataFrame:
    """VaLID (default), the paper's recipe and the CLOCs-style fusion side by side.

    Parameters
    ----------
    summary : DataFrame
        :func:`~valid_sklearn.report.summarise_splits` of :func:`run_experiment` rows.
    settings : mapping of str to tuple, default=None
        Camera settings (``None``: :data:`SETTINGS`).

    Returns
    -------
    table : DataFrame
        Index ``(lidar, class, camera, method)``; the means over the splits of 3D AP R40
        Easy / Moderate / Hard, their gains over LiDAR only, FP removed and TP lost (%, the
        CLOCs-style fusion at the operating point keeping as many true positives as VaLID)
        and training CPU seconds.
    """
    settings = SETTINGS if settings is None else settings
    cols = {
        "ap3d_easy": "AP easy",
        "ap3d_moderate": "AP mod",
        "ap3d_hard": "AP hard",
        "gain_easy": "gain easy",
        "gain_moderate": "gain mod",
        "gain_hard": "gain hard",
        "fp_reduction": "FP removed %",
        "tp_loss": "TP lost %",
        "fit_s": "fit s",
    }
    mean = summary.xs("mean", axis=1, level=1)
    mean = mean[[c for c in cols if c in mean.columns]].rename(columns=cols)
    mean[["FP removed %", "TP lost %"]] *= 100
    parts = []
    for (lidar, cls), block in mean.groupby(level=["lidar", "class"], sort=False):
        block = block.droplevel(["lidar", "class"])
        for camera in settings:
            for method in (LIDAR_ONLY, DEFAULT, PAPER, CLOCS):
                name = method if method == LIDAR_ONLY else f"{method} {camera}"
                if name in block.index:
                    parts.append(
                        block.loc[[name]].set_axis(
                            pd.MultiIndex.from_tuples(
                                [(lidar, cls, camera, method)],
                                names=["lidar", "class", "camera", "method"],
                            )
                        )
                    )
    return pd.concat(parts)


#: What ``valid-sklearn demo`` runs by default (minutes on 2 cores) and with ``--full``.
QUICK = {"seeds": (0,), "settings": ("both cameras",), "controls": False, "frame_views": False}
FULL = {"seeds": (0, 1, 2), "settings": tuple(SETTINGS), "controls": True, "frame_views": True}


def run_demo(
    out: Path | str = "demo_out",
    seeds: Sequence[int] | None = None,
    *,
    full: bool = False,
    lidars: Sequence[str] | None = None,
    settings: Sequence[str] | None = None,
    controls: bool | None = None,
    frame_views: bool | None = None,
    progress: bool | None = None,
    overwrite: bool = False,
    n_jobs: int | None = -1,
    data: Bunch | None = None,
) -> Bunch:
    """Does VaLID help, and against what? The paper's tables on the embedded data: print
    them, write CSV tables and figures.

    For each LiDAR detector (Point-GNN, PointRCNN, TED-S), camera setting and class, over
    the frame splits of ``seeds``: LiDAR only, VaLID, the paper's recipe and the CLOCs-style
    peer side by side (3D AP R40 Easy / Moderate / Hard), the devkit's TP/FP counts (the
    paper's Table I), the false positives removed and true positives lost (Table III), the
    paper's TED-S tables beside ours, and the figures. By default one split with both
    cameras (a few minutes); ``full=True`` is the study: every camera setting, the controls,
    three splits and frame views. ``out`` is written as a whole (aside, then renamed).

    Parameters
    ----------
    out : path, default='demo_out'
    seeds : sequence of int, default=None
        One frame split each; ``None``: ``(0,)``, or ``(0, 1, 2)`` with ``full``.
    full : bool, default=False
        The defaults of :data:`FULL` in place of :data:`QUICK` for the options left None.
    lidars : sequence of str, default=None
        Keys of ``load_kitti_val().lidar``; ``None``: all three.
    settings : sequence of str, default=None
        Camera settings (keys of :data:`SETTINGS`); ``None``: both cameras, or all three
        with ``full``.
    controls : bool, default=None
        Also the controls (no camera, a LiDAR score cut, the MatchVerifier, the MLP, the
        paper's features without the LiDAR-side block); ``None``: with ``full``.
    frame_views : bool, default=None
        Draw a few test frames (Point-GNN, or the first LiDAR run without it; both cameras,
        or the first camera setting run without them; one more fit); ``None``: with
        ``full``.
    progress : bool, default=None
    overwrite : bool, default=False
        Replace a non-empty ``out``.
    n_jobs : int, default=-1
        Fits in parallel (joblib; -1: every core).
    data : Bunch, default=None
        As :func:`~valid_sklearn.datasets.load_kitti_val` returns it (the default).

    Returns
    -------
    result : Bunch
        :func:`run_experiment`'s result.
    """
    import matplotlib

    matplotlib.use("Agg")
    from .._atomic import atomic_folder, check_folder_target
    from ..report import metric_gains, readable, strata_table

    plan = FULL if full else QUICK
    seeds = tuple(plan["seeds"] if seeds is None else seeds)
    settings = tuple(plan["settings"] if settings is None else settings)
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        raise ValueError(f"settings: got {unknown[0]!r}; expected some of {list(SETTINGS)}")
    controls = plan["controls"] if controls is None else controls
    frame_views = plan["frame_views"] if frame_views is None else frame_views
    check_folder_target(out, overwrite)  # before minutes of work, not after
    exp = run_experiment(
        data,
        lidars=lidars,
        seeds=seeds,
        settings={name: SETTINGS[name] for name in settings},
        controls=controls,
        progress=progress,
        n_jobs=n_jobs,
    )
    pd.set_option("display.width", WIDTH, "display.max_rows", 400, "display.max_columns", 30)
    n = len(seeds)
    _say(
        f"VaLID on the embedded KITTI val data: {n} frame split(s) (seeds "
        f"{', '.join(map(str, seeds))}), each training on half of the 3769 frames and "
        "testing on the other half; means over the splits.\n"
    )
    main = [f"{DEFAULT} {name}" for name in settings]
    methods = methods_table(exp.summary, settings={name: SETTINGS[name] for name in settings})
    _say(
        "Does it help, and against what? LiDAR only, VaLID (the package's default), the paper's "
        "VaLID recipe and the CLOCs-style fusion: 3D AP R40 and gains over LiDAR only, FP "
        "removed / TP lost (CLOCs-style at VaLID's true positives), training CPU seconds"
    )
    gains = [c for c in methods.columns if c.startswith("gain") or c in _VERIFIED]
    own = methods.index.get_level_values("method") == LIDAR_ONLY
    methods.loc[own, gains] = np.nan  # LiDAR only against itself: nothing to show
    print(_text(readable(methods)), "\n")
    every = metric_gains(exp.rows, main, LIDAR_ONLY)
    every = every.rename(index=lambda s: s.removeprefix(f"{DEFAULT} "), level=2)
    _say("Every metric evaluate prints: VaLID's AP R40 gain over LiDAR only, and the worst of "
         "the row's difficulties on any split")  # fmt: skip
    print(_text(every.map("{:+.2f}".format)), "\n")
    finals = _final_scores(exp.rows)
    if len(finals):
        print("VaLID's final score per class, as each fit chose it (b of score**(1-b) * p**b):")
        print(_text(finals), "\n")
    table1 = _by_class(paper_table(exp.rows, settings=main))  # before, after of one class
    base = table1.index.get_level_values("setting") == LIDAR_ONLY
    table1.loc[base, [c for c in ("gain moderate", "+-") if c in table1]] = np.nan
    shown = table1.drop(columns="+-") if n == 1 else table1  # one split: no spread
    print("Table I: the devkit's 3D TP/FP (Easy, Hard) and 3D AP R40, before and after")
    print(_text(readable(shown)), "\n")
    summary = exp.summary
    view = pd.DataFrame(
        {
            "FP removed %": summary[("fp_reduction", "mean")].map(_pct),
            "+-": summary[("fp_reduction", "std")].map(_pct),
            "TP lost %": summary[("tp_loss", "mean")].map(lambda v: f"{100 * v:.2f}"),
            "+- ": summary[("tp_loss", "std")].map(lambda v: f"{100 * v:.2f}"),
            "AP mod gain": summary[("gain_moderate", "mean")].map("{:+.2f}".format),
            "+-  ": summary[("gain_moderate", "std")].map("{:.2f}".format),
        }
    )
    if n == 1:
        view = view.drop(columns=[c for c in view.columns if c.startswith("+-")])
    title = "Table III" + (" and controls" if controls else "")
    print(f"{title}: FP removed / TP lost (3D IoU labels), 3D AP R40 moderate gain")
    print(_text(view), "\n")
    ted = None
    if "TED-S" in set(exp.rows["lidar"]):
        ted = ted_table(
            exp.rows,
            settings=[
                n
                for n in exp.rows["setting"].unique()
                if n.startswith((f"{DEFAULT} ", f"{CLOCS} "))
                and "," not in n
                and "+" not in n
                and "no camera" not in n
            ],
        )
        _say(
            "TED-S, the paper's own LiDAR detector: Table I (devkit TP/FP) and Table II (3D "
            "and 2D AP R40), ours beside the paper's published rows (its cameras are MonoDETR, "
            "YOLO-NAS and GroundingDINO, not ours)"
        )
        print(_text(readable(ted)), "\n")
    where = {by: strata_table(exp.strata, by=by) for by in ("distance", "occlusion")}
    _say(
        "Where does the camera help? 3D AP R40 moderate of the LiDAR detector per stratum and "
        "the gains of VaLID and the CLOCs-style fusion there; ground truth outside a stratum "
        "is neutral, as for the devkit's difficulties"
    )
    notes = {
        "distance": "by distance band: an unmatched detection is a false positive in the band "
        "of its own box, so the bands add up to the whole",
        "occlusion": "by occlusion level: detections carry no occlusion, so every unmatched "
        "detection counts as a false positive in every level (the levels do not add up); "
        "AP is blank where a level has no labels",
    }
    for by, table in where.items():
        _say(notes[by])
        print(_text(readable(table)), "\n")
    bands = _bands(exp.data, seeds[0])
    with atomic_folder(out, overwrite=overwrite) as tmp:
        exp.strata.to_csv(tmp / "strata.csv", index=False)
        for by, table in where.items():
            readable(table).reset_index().to_csv(tmp / f"{by}_gains.csv", index=False)
        exp.rows.to_csv(tmp / "splits.csv", index=False)
        _long_summary(summary).to_csv(tmp / "summary.csv", index=False)
        readable(table1).reset_index().to_csv(tmp / "table1.csv", index=False)
        readable(methods).reset_index().to_csv(tmp / "methods.csv", index=False)
        every.reset_index().to_csv(tmp / "metric_gains.csv", index=False)
        if len(finals):
            finals.reset_index().to_csv(tmp / "final_scores.csv", index=False)
        if ted is not None:
            readable(ted).reset_index().to_csv(tmp / "ted_s_tables.csv", index=False)
        exp.curves.to_csv(tmp / "pr_curves.csv", index=False)
        bands.to_csv(tmp / "confidence_bands.csv", index=False)
        _figures(tmp, exp, bands, seeds[0], settings)
        keys = [k for k in LIDARS if LIDARS[k] in set(exp.rows["lidar"])]
        view = "pointgnn" if "pointgnn" in keys else keys[0]
        shown = "both cameras" if "both cameras" in settings else settings[0]
        frames = _frame_views(tmp, exp.data, seeds[0], view, shown) if frame_views else []
    if frames:
        print(f"frame views: {', '.join(f'frame_{f}.png' for f in frames)}")
    print(f"tables and figures written to {out}/")
    return exp


def _final_scores(rows: pd.DataFrame) -> pd.DataFrame:
    """The blend weight b each VaLID fit chose per class, over the splits."""
    if "final_b" not in rows:
        return pd.DataFrame()
    own = rows[rows["setting"].str.startswith(f"{DEFAULT} ") & rows["final_b"].notna()]
    own = own[~own["setting"].str.contains("paper recipe|rescore only|@", regex=True)]
    return (
        own.groupby(["lidar", "class", "setting"], sort=False)["final_b"]
        .agg(lambda b: " ".join(f"{x:g}" for x in b))
        .rename("b per split")
        .to_frame()
    )
