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
from .metrics import KittiAPScorer, kitti_evaluate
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


def run_experiment(
    data: Bunch | None = None, seed: int = 0, progress: bool | None = None
) -> Bunch:
    """Train on one half of the val frames, test on the other, for every camera setting.

    Parameters
    ----------
    data : Bunch, default=None
        As :func:`~valid_sklearn.datasets.load_kitti_val` returns (the default).
    seed : int, default=0
        Seeds the frame split and the networks.
    progress : bool, default=None
        Progress bars; ``None``: on a terminal only.

    Returns
    -------
    result : Bunch
        ``counts`` (TP/FP kept per setting on the test half), ``by_difficulty`` (the
        devkit's 3D TP/FP per difficulty), ``ap`` (Car AP table per setting), ``results``
        (the :func:`~valid_sklearn.kitti_evaluate` frames), ``bands`` (TP/FP per confidence
        band for LiDAR and each camera), ``match_params`` (the MatchVerifier grid's choice),
        ``train_frames``, ``test_frames``.
    """
    if data is None:
        from .datasets import load_kitti_val

        data = load_kitti_val()
    lidar, gt, sizes = data.lidar["pointgnn"], data.ground_truth, data.image_sizes
    y = label_detections(lidar, gt)
    train_frames, test_frames = split_frames(known_frames(lidar), seed)
    train = lidar["frame"].isin(train_frames).to_numpy()
    X_tr, y_tr, X_te, y_te = lidar[train], y[train], lidar[~train], y[~train]

    def evaluate(det):
        return kitti_evaluate(
            det, gt, frames=test_frames, classes=["Car"], metrics=EVAL_METRICS, progress=False
        )

    kept = {LIDAR_ONLY: np.ones(len(X_te), bool)}
    results = {LIDAR_ONLY: evaluate(X_te)}
    jobs = [(f"VaLID {name}", cams) for name, cams in SETTINGS.items()]
    jobs.append(("VaLID no camera", ()))
    bar = progress_bar(jobs, show=progress, desc="settings")
    for name, cams in bar:
        bar.set_postfix_str(name)
        pipe = make_valid_pipeline(
            {c: data.cameras[c] for c in cams}, sizes, random_state=seed
        ).fit(X_tr, y_tr)
        r = rescore_detections(pipe, X_te, drop_rejected=False)
        kept[name] = r["accepted"].to_numpy()
        results[name] = evaluate(r[r["accepted"].to_numpy()])
        if cams == SETTINGS["both cameras"]:
            kept["VaLID both cameras, rescore only"] = np.ones(len(X_te), bool)
            results["VaLID both cameras, rescore only"] = evaluate(r)

    rule = make_valid_pipeline(data.cameras, sizes, verifier=MatchVerifier())
    search = GridSearchCV(
        rule.set_output(transform="pandas"),
        MATCH_GRID,
        scoring=KittiAPScorer(gt),
        cv=GroupKFold(n_splits=3),
    )
    search.fit(X_tr, y_tr, groups=X_tr["frame"].astype(str))
    kept["MatchVerifier both cameras"] = search.predict(X_te) == 1
    results["MatchVerifier both cameras"] = evaluate(X_te[kept["MatchVerifier both cameras"]])

    n_tp = int((kept["VaLID both cameras"] & (y_te == 1)).sum())
    cut = _score_cut_same_tp(X_te["score"].to_numpy(), y_te, n_tp)
    kept["LiDAR score cut, same TPs"] = cut
    results["LiDAR score cut, same TPs"] = evaluate(X_te[cut])

    bands = {"Point-GNN (LiDAR)": confidence_bands(X_te["score"], y_te)}
    for cam_name, table in data.cameras.items():
        cars = table[(table["type"] == "Car").to_numpy() & table["frame"].isin(test_frames)]
        labels = label_detections(cars, gt, metric="2d")
        bands[f"{cam_name} (camera, Car)"] = confidence_bands(
            cars["score"], labels, edges=np.linspace(0, 1, 11)
        )
    return Bunch(
        counts=tp_fp_counts(y_te, kept),
        by_difficulty=difficulty_counts(results, baseline=LIDAR_ONLY),
        ap=ap_table(results),
        results=results,
        bands=bands,
        match_params=search.best_params_,
        train_frames=train_frames,
        test_frames=test_frames,
    )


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
