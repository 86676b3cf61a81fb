"""The VaLID experiment end to end, and saved models for the ``fit`` / ``verify`` commands."""

from __future__ import annotations

import pickle
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import Pipeline
from sklearn.utils import Bunch

from . import __version__
from ._progress import progress_bar
from .baselines import MatchVerifier
from .features import FeatureBuilder
from .labels import label_detections
from .metrics import CLASSES, DIFFICULTIES, KittiAPScorer, kitti_evaluate
from .pipeline import make_valid_pipeline
from .report import ap_table, confidence_bands, difficulty_counts, tp_fp_counts
from .rescoring import rescore_detections
from .tables import known_frames
from .verifier import VaLIDVerifier

__all__ = [
    "SETTINGS",
    "SavedModel",
    "fit_model",
    "make_valid_pipeline",
    "run_demo",
    "run_experiment",
    "split_frames",
]

#: Camera settings of the demo: the paper's LC (one camera) and LCC (two cameras).
SETTINGS: dict[str, tuple[str, ...]] = {
    "Frustum-PointNets": ("fpointnet",),
    "Cascade R-CNN": ("cascade_rcnn",),
    "both cameras": ("fpointnet", "cascade_rcnn"),
}
LIDAR_ONLY = "LiDAR only"
#: Display names of the embedded LiDAR detectors.
LIDARS: dict[str, str] = {"pointgnn": "Point-GNN", "pointrcnn": "PointRCNN"}
#: What :func:`~valid_sklearn.pipeline.make_valid_pipeline` gets in the experiment.
DEFAULT_PIPELINE: dict = {}
EVAL_METRICS = ("2d", "bev", "3d")
MATCH_GRID = {
    "verifier__min_iou": [0.5, 0.6, 0.7],
    "verifier__min_score": [0.01, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7],
}


def split_frames(frames: Sequence[str], seed: int = 0) -> tuple[list[str], list[str]]:
    """Random halves of a frame list (train, test), seeded.

    Examples
    --------
    >>> from valid_sklearn.experiment import split_frames
    >>> split_frames(["000001", "000002", "000004", "000005"], seed=0)
    (['000001', '000004'], ['000002', '000005'])
    """
    frames = np.asarray(sorted(frames))
    perm = np.random.default_rng(seed).permutation(len(frames))
    half = len(frames) // 2
    return sorted(frames[perm[:half]].tolist()), sorted(frames[perm[half:]].tolist())


def _versions() -> dict[str, str]:
    import numpy
    import sklearn
    import skorch
    import torch

    return {
        "valid_sklearn": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pandas": pd.__version__,
        "scikit-learn": sklearn.__version__,
        "torch": torch.__version__,
        "skorch": skorch.__version__,
    }


@dataclass
class SavedModel:
    """A trained verifier and the feature layout it expects, without the training data.

    Attributes
    ----------
    verifier : fitted VaLIDVerifier
    camera_names : list of str
        The cameras, in feature-block order.
    feature_names : list of str
    iou_threshold : float or dict
    matched_flag : bool
    normalised : bool
        Whether features were normalised by image size (then ``image_sizes`` is needed).
    versions : dict of str to str
        Library and dependency versions at training time.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.experiment import SavedModel, fit_model
    >>> data = load_kitti_val()
    >>> part = data.lidar["pointgnn"]
    >>> part = part[part["frame"].isin(data.frames[:200])]
    >>> model = fit_model(part, {"rgb": data.cameras["fpointnet"]}, data.ground_truth,
    ...                   data.image_sizes, max_epochs=2, random_state=0)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.pkl"
    >>> model.save(path)
    >>> loaded = SavedModel.load(path)
    >>> loaded.camera_names, loaded.feature_names[-1], "torch" in loaded.versions
    (['rgb'], 'rgb_iou', True)
    >>> loaded.rescore(part, {"cascade": data.cameras["cascade_rcnn"]}, data.image_sizes)
    Traceback (most recent call last):
    ...
    ValueError: the model was trained with cameras ['rgb'] (in that order); got ['cascade']
    """

    verifier: VaLIDVerifier
    camera_names: list[str]
    feature_names: list[str]
    iou_threshold: float | dict = 0.5
    matched_flag: bool = False
    normalised: bool = True
    versions: dict[str, str] = field(default_factory=_versions)

    @classmethod
    def from_pipeline(cls, pipe: Pipeline) -> SavedModel:
        fb = pipe.named_steps["features"]
        return cls(
            pipe.named_steps["verifier"],
            list(fb.camera_names_),
            list(fb.get_feature_names_out()),
            fb.iou_threshold,
            fb.matched_flag,
            fb.image_sizes is not None,
        )

    def pipeline(
        self, lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame], image_sizes=None
    ) -> Pipeline:
        """The fitted pipeline for new camera tables, after checking they fit the model."""
        if list(cameras) != self.camera_names:
            raise ValueError(
                f"the model was trained with cameras {self.camera_names} (in that "
                f"order); got {list(cameras)}"
            )
        if self.normalised and image_sizes is None:
            raise ValueError(
                "the model was trained on features normalised by image size; expected image sizes"
            )
        pipe = make_valid_pipeline(
            cameras, image_sizes, self.iou_threshold, self.matched_flag, verifier=self.verifier
        )
        pipe.named_steps["features"].fit(lidar)
        return pipe

    def rescore(self, lidar, cameras, image_sizes=None, drop_rejected=True) -> pd.DataFrame:
        """:func:`~valid_sklearn.rescore_detections` with this model."""
        return rescore_detections(
            self.pipeline(lidar, cameras, image_sizes), lidar, drop_rejected=drop_rejected
        )

    def save(self, path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            pickle.dump(self, f)

    @classmethod
    def load(cls, path) -> SavedModel:
        """Load a model written by :meth:`save` (only load files you trust: pickle)."""
        with open(path, "rb") as f:
            try:
                model = pickle.load(f)
            except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
                raise ValueError(f"{path}: not a valid_sklearn model ({exc})") from exc
        if not isinstance(model, cls):
            raise ValueError(
                f"{path}: got a {type(model).__name__}; expected a valid_sklearn "
                "SavedModel written by 'valid-sklearn fit'"
            )
        return model


def fit_model(
    lidar, cameras, ground_truth, image_sizes, iou_threshold=0.5, **verifier_params
) -> SavedModel:
    """Label the LiDAR boxes, train the pipeline and keep what ``verify`` needs.

    Parameters
    ----------
    lidar : DataFrame
        LiDAR box table of the training frames.
    cameras : dict of str to DataFrame
        Camera tables, in feature-block order.
    ground_truth : DataFrame
        KITTI labels of the same frames.
    image_sizes : DataFrame or dict
        See :class:`~valid_sklearn.FeatureBuilder`.
    iou_threshold : float or dict, default=0.5
    **verifier_params
        :class:`~valid_sklearn.VaLIDVerifier` parameters.

    Returns
    -------
    model : SavedModel
        See :class:`SavedModel` for an example.
    """
    y = label_detections(lidar, ground_truth)
    pipe = make_valid_pipeline(cameras, image_sizes, iou_threshold, **verifier_params)
    return SavedModel.from_pipeline(pipe.fit(lidar, y))


def _score_cut_same_tp(scores: np.ndarray, y: np.ndarray, n_tp: int) -> np.ndarray:
    """Keep boxes above the LiDAR score that keeps exactly ``n_tp`` true positives."""
    tp_scores = np.sort(scores[y == 1])[::-1]
    if n_tp <= 0:
        return np.zeros(len(scores), dtype=bool)
    return scores >= tp_scores[min(n_tp, len(tp_scores)) - 1]


def _class_cut(p: np.ndarray, y: np.ndarray, types: np.ndarray, max_tp_loss: float):
    """Per-class thresholds for a TP-loss target from out-of-fold ``p`` (as the verifier)."""
    from .verifier import tp_loss_threshold

    return {
        c: tp_loss_threshold(p[types == c], y[types == c], max_tp_loss)
        for c in np.unique(types)
        if (y[types == c] == 1).any()
    }


def _apply_cut(p: np.ndarray, types: np.ndarray, cuts: Mapping[str, float]) -> np.ndarray:
    t = np.array([cuts.get(c, min(cuts.values(), default=0.0)) for c in types])
    return p >= t


class _Split:
    """One frame split of one LiDAR table: labels, halves, and evaluation of settings."""

    def __init__(self, data: Bunch, lidar_name: str, seed: int):
        self.data, self.lidar_name, self.seed = data, lidar_name, seed
        lidar = data.lidar[lidar_name]
        self.classes = [c for c in CLASSES if (lidar["type"] == c).any()]
        y = label_detections(lidar, data.ground_truth)
        self.train_frames, self.test_frames = split_frames(known_frames(lidar), seed)
        train = lidar["frame"].isin(self.train_frames).to_numpy()
        self.X_tr, self.y_tr = lidar[train], y[train]
        self.X_te, self.y_te = lidar[~train], y[~train]
        self.types_tr = self.X_tr["type"].astype(str).to_numpy()
        self.types_te = self.X_te["type"].astype(str).to_numpy()
        self.kept: dict[str, np.ndarray] = {}
        self.scores: dict[str, np.ndarray] = {}

    def add(self, name: str, kept: np.ndarray, scores: np.ndarray | None = None) -> None:
        self.kept[name] = np.asarray(kept, dtype=bool)
        self.scores[name] = self.X_te["score"].to_numpy() if scores is None else scores

    def pipeline(self, cams: Sequence[str], **params) -> Pipeline:
        cameras = {c: self.data.cameras[c] for c in cams}
        pipe = make_valid_pipeline(cameras, self.data.image_sizes, random_state=self.seed, **params)
        return pipe.fit(self.X_tr, self.y_tr)

    def add_verifier(self, name: str, pipe: Pipeline, operating_points=()) -> None:
        """The verifier's own operating point, rescore-only, and extra TP-loss targets."""
        r = rescore_detections(pipe, self.X_te, drop_rejected=False)
        p, score = r["p_valid"].to_numpy(), r["score"].to_numpy()
        self.add(name, r["accepted"].to_numpy(), score)
        self.add(f"{name}, rescore only", np.ones(len(p), bool), score)
        verifier = pipe.named_steps["verifier"]
        for target in operating_points:
            cuts = _class_cut(verifier.oof_proba_, self.y_tr, self.types_tr, target)
            self.add(f"{name} @ {target:.1%} TP loss", _apply_cut(p, self.types_te, cuts), score)

    def evaluate(self) -> pd.DataFrame:
        """Tidy rows: one per setting and class, label counts, devkit counts and 3D AP."""
        gt = self.data.ground_truth
        rows = []
        for name, kept in self.kept.items():
            det = self.X_te[kept].assign(score=self.scores[name][kept])
            res = kitti_evaluate(
                det, gt, frames=self.test_frames, classes=self.classes, metrics=["3d"],
                progress=False,
            )
            for cls in self.classes:
                own = self.types_te == cls
                pos, neg = own & (self.y_te == 1), own & (self.y_te == 0)
                row = {
                    "lidar": LIDARS.get(self.lidar_name, self.lidar_name),
                    "seed": self.seed,
                    "setting": name,
                    "class": cls,
                    "tp": int((kept & pos).sum()),
                    "fp": int((kept & neg).sum()),
                    "tp_loss": 1 - (kept & pos).sum() / max(pos.sum(), 1),
                    "fp_reduction": 1 - (kept & neg).sum() / max(neg.sum(), 1),
                }
                ev = res[res["class"] == cls].set_index("difficulty")
                for d in DIFFICULTIES:
                    row[f"ap3d_{d}"] = float(ev.loc[d, "ap_r40"]) if d in ev.index else 0.0
                for d in ("easy", "hard"):
                    for k in ("tp", "fp"):
                        row[f"devkit_{k}_{d}"] = int(ev.loc[d, k]) if d in ev.index else 0
                rows.append(row)
        return pd.DataFrame(rows)


def _hgb_control(split: _Split, cams: Sequence[str], max_tp_loss: float) -> None:
    """HistGradientBoosting on the same features, same operating-point rule (an ablation)."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.model_selection import cross_val_predict

    features = make_valid_pipeline({c: split.data.cameras[c] for c in cams}, split.data.image_sizes)
    fb = features.named_steps["features"].fit(split.X_tr)
    F_tr, F_te = fb.transform(split.X_tr), fb.transform(split.X_te)
    hgb = HistGradientBoostingClassifier(class_weight={0: 1, 1: 10}, random_state=split.seed)
    frames = split.X_tr["frame"].astype(str).to_numpy()
    oof = cross_val_predict(
        hgb, F_tr, split.y_tr, groups=frames, cv=GroupKFold(3), method="predict_proba"
    )[:, 1]
    p = hgb.fit(F_tr, split.y_tr).predict_proba(F_te)[:, 1]
    cuts = _class_cut(oof, split.y_tr, split.types_tr, max_tp_loss)
    split.add(
        "HistGradientBoosting both cameras",
        _apply_cut(p, split.types_te, cuts),
        split.X_te["score"].to_numpy() * p,
    )


def run_split(
    data: Bunch,
    lidar: str,
    seed: int,
    settings: Mapping[str, Sequence[str]] | None = None,
    controls: bool = True,
    operating_points: Sequence[float] = (),
    **pipeline_params,
) -> pd.DataFrame:
    """Train on one half of the frames of one LiDAR table, evaluate on the other half.

    Parameters
    ----------
    data : Bunch
        As :func:`~valid_sklearn.datasets.load_kitti_val` returns.
    lidar : str
        Key of ``data.lidar``.
    seed : int
        Seeds the frame split and the networks.
    settings : dict of str to tuple of str, default=None
        Setting name -> cameras; ``None``: :data:`SETTINGS`.
    controls : bool, default=True
        Also run the controls on both cameras: no camera, a LiDAR score cut keeping as many
        true positives, the grid-searched :class:`~valid_sklearn.baselines.MatchVerifier`,
        HistGradientBoosting on the same features, and the LiDAR-3D features.
    operating_points : sequence of float, default=()
        Extra TP-loss targets evaluated from the same fit (out-of-fold thresholds).
    **pipeline_params
        :func:`~valid_sklearn.pipeline.make_valid_pipeline` parameters.

    Returns
    -------
    rows : DataFrame
        One row per setting and class: ``lidar, seed, setting, class, tp, fp, tp_loss,
        fp_reduction`` (by the training labels), ``ap3d_easy, ap3d_moderate, ap3d_hard`` (3D
        AP R40 of the test half) and the devkit's ``devkit_tp_easy, devkit_fp_easy,
        devkit_tp_hard, devkit_fp_hard``.
    """
    params = {**DEFAULT_PIPELINE, **pipeline_params}
    settings = SETTINGS if settings is None else settings
    split = _Split(data, lidar, seed)
    split.add(LIDAR_ONLY, np.ones(len(split.X_te), bool))
    for name, cams in settings.items():
        split.add_verifier(f"VaLID {name}", split.pipeline(cams, **params), operating_points)
    if controls:
        both = SETTINGS["both cameras"]
        pipe = split.pipeline((), **params)
        r = rescore_detections(pipe, split.X_te, drop_rejected=False)
        split.add("VaLID no camera", r["accepted"].to_numpy(), r["score"].to_numpy())
        ref = split.kept.get("VaLID both cameras")
        if ref is not None:
            n_tp = int((ref & (split.y_te == 1)).sum())
            split.add(
                "LiDAR score cut, same TPs",
                _score_cut_same_tp(split.X_te["score"].to_numpy(), split.y_te, n_tp),
            )
        rule = make_valid_pipeline(
            {c: data.cameras[c] for c in both}, data.image_sizes, verifier=MatchVerifier()
        )
        search = GridSearchCV(
            rule.set_output(transform="pandas"),
            MATCH_GRID,
            scoring=KittiAPScorer(data.ground_truth, class_name=split.classes[0]),
            cv=GroupKFold(n_splits=3),
        )
        search.fit(split.X_tr, split.y_tr, groups=split.X_tr["frame"].astype(str))
        split.add("MatchVerifier both cameras", search.predict(split.X_te) == 1)
        _hgb_control(split, both, params["max_tp_loss"])
        pipe = split.pipeline(both, lidar_3d=True, **params)
        r = rescore_detections(pipe, split.X_te, drop_rejected=False)
        split.add("VaLID both cameras + LiDAR 3D", r["accepted"].to_numpy(), r["score"].to_numpy())
    return split.evaluate()


def summarise(rows: pd.DataFrame, baseline: str = LIDAR_ONLY) -> pd.DataFrame:
    """Mean and spread over splits, with 3D AP gains against ``baseline`` per split.

    Parameters
    ----------
    rows : DataFrame
        :func:`run_split` rows of one or more seeds (and LiDAR tables).
    baseline : str, default='LiDAR only'

    Returns
    -------
    summary : DataFrame
        Index ``(lidar, class, setting)``; for each of ``tp_loss, fp_reduction, ap3d_easy,
        ap3d_moderate, ap3d_hard, gain_easy, gain_moderate, gain_hard`` its ``mean`` and
        ``std`` over the splits, and ``n_splits``.
    """
    rows = rows.copy()
    key = ["lidar", "seed", "class"]
    base = rows[rows["setting"] == baseline].set_index(key)
    for d in DIFFICULTIES:
        ref = base[f"ap3d_{d}"].reindex(pd.MultiIndex.from_frame(rows[key])).to_numpy()
        rows[f"gain_{d}"] = rows[f"ap3d_{d}"] - ref
    values = ["tp_loss", "fp_reduction"] + [f"ap3d_{d}" for d in DIFFICULTIES]
    values += [f"gain_{d}" for d in DIFFICULTIES]
    order = list(dict.fromkeys(rows["setting"]))
    g = rows.groupby(["lidar", "class", "setting"], sort=False)[values]
    out = pd.concat({"mean": g.mean(), "std": g.std(ddof=1)}, axis=1).swaplevel(axis=1)
    out = out[[(v, s) for v in values for s in ("mean", "std")]]
    out[("n_splits", "")] = g.size()
    return out.reindex(order, level="setting")


def run_experiment(
    data: Bunch | None = None,
    lidars: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    controls: bool = True,
    progress: bool | None = None,
    n_jobs: int | None = None,
    **pipeline_params,
) -> Bunch:
    """:func:`run_split` for every LiDAR table and seed, and the summary over seeds.

    Parameters
    ----------
    data : Bunch, default=None
        As :func:`~valid_sklearn.datasets.load_kitti_val` returns (the default).
    lidars : sequence of str, default=None
        Keys of ``data.lidar``; ``None``: all of them.
    seeds : sequence of int, default=(0,)
        One frame split per seed.
    controls : bool, default=True
        See :func:`run_split`.
    progress : bool, default=None
        Progress bar over the splits; ``None``: on a terminal only.
    n_jobs : int, default=None
        Splits run in parallel with joblib (each network trains on one thread).
    **pipeline_params
        :func:`~valid_sklearn.pipeline.make_valid_pipeline` parameters.

    Returns
    -------
    result : Bunch
        ``rows`` (all :func:`run_split` rows) and ``summary`` (:func:`summarise`).
    """
    from joblib import Parallel, delayed

    if data is None:
        from .datasets import load_kitti_val

        data = load_kitti_val()
    lidars = list(data.lidar) if lidars is None else list(lidars)
    jobs = [(lidar, seed) for lidar in lidars for seed in seeds]
    bar = progress_bar(total=len(jobs), show=progress, desc="frame splits")
    parts = []
    for part in Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(run_split)(data, lidar, seed, controls=controls, **pipeline_params)
        for lidar, seed in jobs
    ):
        parts.append(part)
        bar.update()
    bar.close()
    rows = pd.concat(parts, ignore_index=True)
    return Bunch(rows=rows, summary=summarise(rows))


def _headline(exp: Bunch) -> pd.DataFrame:
    """FP reduction, TP loss and Car 3D AP R40 moderate per setting."""
    ap = exp.ap[("3d", "moderate", "R40")]
    table = exp.counts.join(ap.rename("ap3d_mod_r40"), how="outer")
    base = float(ap[LIDAR_ONLY])
    table["ap3d_gain"] = table["ap3d_mod_r40"] - base
    return table.loc[list(exp.ap.index)]


def run_demo(out: Path | str = "demo_out", seed: int = 0, progress: bool | None = None) -> Bunch:
    """Run :func:`run_experiment` on the embedded data, print the tables, write CSV and PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import ConfidenceBandDisplay, FPReductionDisplay, KittiPRCurveDisplay

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    exp = run_experiment(seed=seed, progress=progress)
    head = _headline(exp)
    pd.set_option("display.width", 200)
    print(
        f"VaLID on KITTI val (Point-GNN LiDAR, Car): trained on {len(exp.train_frames)} "
        f"frames, tested on {len(exp.test_frames)} (seed {seed})\n"
    )
    print("True/false positives kept on the test half (labels: 3D IoU >= 0.7):")
    print(
        head.to_string(
            formatters={
                "tp_loss": "{:.2%}".format,
                "fp_reduction": "{:.1%}".format,
                "ap3d_mod_r40": "{:.2f}".format,
                "ap3d_gain": "{:+.2f}".format,
            }
        ),
        "\n",
    )
    print(
        f"MatchVerifier grid choice (GroupKFold by frame, Car 3D AP R40 moderate): "
        f"{exp.match_params}\n"
    )
    print("The devkit's Car 3D counts per difficulty (every kept box, matched one to one):")
    print(
        exp.by_difficulty.to_string(
            formatters={"tp_loss": "{:.2%}".format, "fp_reduction": "{:.1%}".format}
        ),
        "\n",
    )
    print("Car AP (R40 / R11) on the test half:")
    print(exp.ap.round(2).to_string(), "\n")
    head.to_csv(out / "tp_fp_counts.csv")
    exp.ap.to_csv(out / "ap_table.csv")
    exp.by_difficulty.to_csv(out / "tp_fp_by_difficulty.csv")
    pd.concat(exp.bands, names=["detector"]).to_csv(out / "confidence_bands.csv")

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    pick = {k: exp.results[k] for k in (LIDAR_ONLY, "VaLID both cameras")}
    KittiPRCurveDisplay.from_results(
        pick, metric="3d", difficulties=("moderate", "hard"), ax=axes[0]
    )
    KittiPRCurveDisplay.from_results(
        pick, metric="2d", difficulties=("moderate", "hard"), ax=axes[1]
    )
    fig.tight_layout()
    fig.savefig(out / "pr_curves.png", dpi=110)
    fig, axes = plt.subplots(1, len(exp.bands), figsize=(5 * len(exp.bands), 4.2))
    for ax, (name, bands) in zip(np.atleast_1d(axes), exp.bands.items()):
        ConfidenceBandDisplay(bands, f"{name}, test half").plot(ax=ax)
    fig.tight_layout()
    fig.savefig(out / "confidence_bands.png", dpi=110)
    fig, ax = plt.subplots(figsize=(8, 4.8))
    FPReductionDisplay.from_counts(exp.counts, baseline=LIDAR_ONLY, ax=ax)
    fig.tight_layout()
    fig.savefig(out / "fp_reduction.png", dpi=110)
    plt.close("all")
    print(f"tables and figures written to {out}/")
    return exp
