"""The experiment protocol: frame splits, the fits of every method and control, and their
tidy rows on the test halves."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import Pipeline
from sklearn.utils import Bunch

from .._defaults import PAPER_RECIPE
from .._progress import progress_bar
from ..labels import label_detections
from ..metrics import CLASSES, DIFFICULTIES, KittiAPScorer, kitti_evaluate
from ..metrics._devkit import N_SAMPLE_PTS
from ..pipeline import make_valid_pipeline
from ..report import summarise_splits
from ..rescoring import rescore_detections
from ..tables import known_frames
from ..verifiers import MatchVerifier

__all__ = ["LIDARS", "SETTINGS", "run_experiment", "run_split", "split_frames"]

#: Camera settings of the demo: the paper's LC (one camera) and LCC (two cameras).
SETTINGS: dict[str, tuple[str, ...]] = {
    "Frustum-PointNets": ("fpointnet",),
    "YOLO (saw val)": ("yolo",),
    "both cameras": ("fpointnet", "yolo"),
}
LIDAR_ONLY = "LiDAR only"
#: Display names of the embedded LiDAR detectors.
LIDARS: dict[str, str] = {"pointgnn": "Point-GNN", "pointrcnn": "PointRCNN", "ted_s": "TED-S"}
CAMERAS: dict[str, str] = {"fpointnet": "Frustum-PointNets", "yolo": "YOLO (saw val)"}
#: What :func:`~valid_sklearn.pipeline.make_valid_pipeline` gets in the experiment.
DEFAULT_PIPELINE: dict = {}
#: The method side by side for each camera setting: the package's default, the paper's
#: recipe, and the CLOCs-style pair fusion.
DEFAULT, PAPER, CLOCS = "VaLID", "VaLID paper recipe", "CLOCs-style"
EVAL_METRICS = ("2d", "bev", "3d")
#: The paper's pipeline: its features and MLP recipe (threshold 0.5, ``score * p``, drop).
PAPER_PIPELINE: dict = {"verifier": "mlp", "lidar_3d": False, **PAPER_RECIPE}
#: Where the camera helps: every setting's 3D AP is also broken down by these strata.
STRATA_BY = ("distance", "occlusion")
STRATA_COLUMNS = [
    "lidar", "seed", "setting", "class", "by", "stratum", "difficulty", "ap_r40", "n_gt", "tp",
    "fp",
]  # fmt: skip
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


def _score_cut_same_tp(scores: np.ndarray, y: np.ndarray, n_tp: int) -> np.ndarray:
    """Keep boxes above the LiDAR score that keeps exactly ``n_tp`` true positives."""
    tp_scores = np.sort(scores[y == 1])[::-1]
    if n_tp <= 0:
        return np.zeros(len(scores), dtype=bool)
    return scores >= tp_scores[min(n_tp, len(tp_scores)) - 1]


def _class_cut(p, y, types, max_tp_loss) -> dict[str, float]:
    from ..verifiers import class_tp_loss_thresholds  # torch only when the experiment runs

    return class_tp_loss_thresholds(p, y, types, max_tp_loss)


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
        self.accepted: dict[str, np.ndarray] = {}
        self.fit_s: dict[str, float] = {}
        self.final_b: dict[str, dict[str, float]] = {}  # the blend each fit chose per class
        self.fit_s_ = float("nan")

    def add(
        self,
        name: str,
        kept: np.ndarray,
        scores: np.ndarray | None = None,
        accepted: np.ndarray | None = None,
        fit_s: float = float("nan"),
    ) -> None:
        """A setting: the boxes it outputs (``kept``, with ``scores``) and those it accepts
        (its verdicts; ``kept`` when it drops what it rejects)."""
        self.kept[name] = np.asarray(kept, dtype=bool)
        self.scores[name] = self.X_te["score"].to_numpy() if scores is None else scores
        self.accepted[name] = self.kept[name] if accepted is None else np.asarray(accepted, bool)
        self.fit_s[name] = fit_s

    def pipeline(self, cams: Sequence[str], **params) -> Pipeline:
        cameras = {c: self.data.cameras[c] for c in cams}
        pipe = make_valid_pipeline(
            cameras,
            self.data.image_sizes,
            random_state=self.seed,
            ground_truth=self.data.ground_truth,  # the training frames' labels: the race
            **params,
        )
        start = time.process_time()
        pipe.fit(self.X_tr, self.y_tr)
        self.fit_s_ = time.process_time() - start  # CPU seconds of the last fit
        return pipe

    def add_verifier(self, name: str, pipe: Pipeline, operating_points=(), rescore=True) -> None:
        """The verifier's own operating point, rescore-only, and extra TP-loss targets."""
        fit_s = self.fit_s_
        r = rescore_detections(pipe, self.X_te)
        out = self.X_te.index.isin(r.index)
        full = rescore_detections(pipe, self.X_te, drop_rejected=False)
        p, score, accepted = (full[c].to_numpy() for c in ("p_valid", "score", "accepted"))
        self.add(name, out, score, accepted, fit_s)
        if rescore:
            product = self.X_te["score"].to_numpy() * p
            self.add(f"{name}, rescore only", np.ones(len(p), bool), product, fit_s=fit_s)
        verifier = pipe.named_steps["verifier"]
        if getattr(verifier, "fusion_", None) == "blend":
            self.final_b[name] = dict(verifier.fusion_b_)
        for target in operating_points:
            cuts = _class_cut(verifier.oof_proba_, self.y_tr, self.types_tr, target)
            kept = _apply_cut(p, self.types_te, cuts)
            self.add(f"{name} @ {target:.2%} TP loss", kept, score, fit_s=fit_s)

    def add_pair_fusion(self, name: str, cams: Sequence[str], same_tp_as: str | None) -> None:
        """The CLOCs-style fusion: its new scores for every box; its verdicts at the
        operating point that keeps as many true positives as ``same_tp_as``."""
        from ..peers import PairFusion, pair_fusion_weights

        fusion = PairFusion({c: self.data.cameras[c] for c in cams}, random_state=self.seed)
        start = time.process_time()
        w = pair_fusion_weights(self.X_tr, self.data.ground_truth)
        fusion.fit(self.X_tr, self.y_tr, sample_weight=w)
        fit_s = time.process_time() - start
        s = fusion.predict_proba(self.X_te)[:, 1]
        accepted = np.ones(len(s), bool)
        if same_tp_as in self.accepted:  # per class: as many TPs as the reference keeps
            ref = self.accepted[same_tp_as]
            for cls in self.classes:
                own = self.types_te == cls
                n_tp = int((ref & own & (self.y_te == 1)).sum())
                accepted[own] = _score_cut_same_tp(s[own], self.y_te[own], n_tp)
        self.add(name, np.ones(len(s), bool), s, accepted, fit_s)

    def evaluate(self) -> Bunch:
        """Tidy rows (one per setting and class: label counts, devkit counts, 3D AP), the
        3D precision curves, and 3D AP by stratum (:data:`STRATA_BY`)."""
        gt = self.data.ground_truth
        rows, curves, strata = [], [], []
        for name, kept in self.kept.items():
            det = self.X_te[kept].assign(score=self.scores[name][kept])
            for by in STRATA_BY:
                cut = kitti_evaluate(
                    det,
                    gt,
                    frames=self.test_frames,
                    classes=self.classes,
                    metrics=["3d"],
                    progress=False,
                    by=by,
                )
                strata.append(
                    cut[["class", "difficulty", "stratum", "ap_r40", "n_gt", "tp", "fp"]]
                    .astype({"stratum": str})
                    .assign(
                        lidar=LIDARS.get(self.lidar_name, self.lidar_name),
                        seed=self.seed,
                        setting=name,
                        by=by,
                    )
                )
            res = kitti_evaluate(
                det,
                gt,
                frames=self.test_frames,
                classes=self.classes,
                metrics=["3d", "2d", "bev", "aos"],
                progress=False,
            )
            accepted = self.accepted[name]
            # the devkit's TP/FP (Table I) count the boxes the setting accepts: demoted ones
            # are in the output for the recall tail, not among what it keeps
            counted = res
            if (accepted != kept).any():
                counted = kitti_evaluate(
                    self.X_te[accepted].assign(score=self.scores[name][accepted]),
                    gt,
                    frames=self.test_frames,
                    classes=self.classes,
                    metrics=["3d"],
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
                    "tp": int((accepted & pos).sum()),
                    "fp": int((accepted & neg).sum()),
                    "tp_loss": 1 - (accepted & pos).sum() / max(pos.sum(), 1),
                    "fp_reduction": 1 - (accepted & neg).sum() / max(neg.sum(), 1),
                    "fit_s": self.fit_s[name],
                    "final_b": self.final_b.get(name, {}).get(cls, np.nan),
                }
                mine = res[res["class"] == cls]
                for m in ("2d", "bev", "aos"):  # every metric evaluate prints
                    other = mine[mine["metric"] == m].set_index("difficulty")["ap_r40"]
                    for d in DIFFICULTIES:
                        row[f"ap{m}_{d}"] = float(other.get(d, 0.0))
                ev = mine[mine["metric"] == "3d"].set_index("difficulty")
                for d in ev.index:
                    curves.append(
                        pd.DataFrame(
                            {
                                "lidar": row["lidar"],
                                "seed": self.seed,
                                "setting": name,
                                "class": cls,
                                "difficulty": d,
                                "recall": np.linspace(0, 1, N_SAMPLE_PTS),
                                "precision": ev.loc[d, "precision"],
                            }
                        )
                    )
                for d in DIFFICULTIES:
                    row[f"ap3d_{d}"] = float(ev.loc[d, "ap_r40"]) if d in ev.index else 0.0
                own_counts = counted[(counted["class"] == cls) & (counted["metric"] == "3d")]
                own_counts = own_counts.set_index("difficulty")
                for d in ("easy", "hard"):
                    for k in ("tp", "fp"):
                        row[f"devkit_{k}_{d}"] = (
                            int(own_counts.loc[d, k]) if d in own_counts.index else 0
                        )
                rows.append(row)
        return Bunch(
            rows=pd.DataFrame(rows),
            curves=pd.concat(curves, ignore_index=True),
            strata=pd.concat(strata, ignore_index=True)[STRATA_COLUMNS],
        )


def run_split(
    data: Bunch,
    lidar: str,
    seed: int,
    settings: Mapping[str, Sequence[str]] | None = None,
    controls: bool = True,
    operating_points: Sequence[float] = (),
    methods: bool = True,
    **pipeline_params,
) -> Bunch:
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
        true positives, the grid-searched :class:`~valid_sklearn.verifiers.MatchVerifier`,
        the MLP verifier (:class:`~valid_sklearn.VaLIDVerifier`) in place of the default
        tree ensemble, and the paper's feature vector (no LiDAR-side block).
    operating_points : sequence of float, default=()
        Extra TP-loss targets evaluated from the same fit (out-of-fold thresholds).
    methods : bool, default=True
        Also, for every camera setting, the paper's recipe (``VaLIDVerifier(**PAPER_RECIPE)``,
        ``score * p``, rejected boxes dropped) and the CLOCs-style
        :class:`~valid_sklearn.peers.PairFusion` (its FP/TP counts at the operating
        point keeping as many true positives as the default VaLID).
    **pipeline_params
        :func:`~valid_sklearn.pipeline.make_valid_pipeline` parameters.

    Returns
    -------
    result : Bunch
        ``rows``: one per setting and class, ``lidar, seed, setting, class, tp, fp,
        tp_loss, fp_reduction`` (by the training labels), ``ap3d_easy, ap3d_moderate,
        ap3d_hard`` (3D AP R40 of the test half) and the devkit's ``devkit_tp_easy,
        devkit_fp_easy, devkit_tp_hard, devkit_fp_hard``; ``curves``: the 41 interpolated 3D
        precisions per setting, class and difficulty, one row per recall point; ``strata``:
        3D AP R40 per setting, class, difficulty and stratum (distance band, occlusion).
    """
    params = {**DEFAULT_PIPELINE, **pipeline_params}
    settings = SETTINGS if settings is None else settings
    split = _Split(data, lidar, seed)
    split.add(LIDAR_ONLY, np.ones(len(split.X_te), bool))
    for name, cams in settings.items():
        split.add_verifier(f"{DEFAULT} {name}", split.pipeline(cams, **params), operating_points)
        if methods:
            paper = split.pipeline(cams, **PAPER_PIPELINE)
            split.add_verifier(f"{PAPER} {name}", paper, rescore=False)
            split.add_pair_fusion(f"{CLOCS} {name}", cams, same_tp_as=f"{DEFAULT} {name}")
    if controls:
        both = SETTINGS["both cameras"]
        pipe = split.pipeline((), **params)
        r = rescore_detections(pipe, split.X_te, drop_rejected=False)
        split.add("VaLID no camera", r["accepted"].to_numpy(), r["score"].to_numpy())
        ref = split.accepted.get("VaLID both cameras")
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
        mlp = {**params, "verifier": "mlp"}  # the paper's network with the default rules
        split.add_verifier(
            "VaLIDVerifier (MLP) both cameras", split.pipeline(both, **mlp), rescore=False
        )
        paper_features = {**params, "lidar_3d": False}
        pipe = split.pipeline(both, **paper_features)
        r = rescore_detections(pipe, split.X_te, drop_rejected=False)
        split.add(
            "VaLID both cameras, paper's features", r["accepted"].to_numpy(), r["score"].to_numpy()
        )
    return split.evaluate()


def run_experiment(
    data: Bunch | None = None,
    lidars: Sequence[str] | None = None,
    seeds: Sequence[int] = (0,),
    controls: bool = True,
    progress: bool | None = None,
    n_jobs: int | None = None,
    settings: Mapping[str, Sequence[str]] | None = None,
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
    settings : dict of str to tuple of str, default=None
        Camera settings (see :func:`run_split`); ``None``: :data:`SETTINGS`.
    **pipeline_params
        :func:`~valid_sklearn.pipeline.make_valid_pipeline` parameters.

    Returns
    -------
    result : Bunch
        ``rows``, ``curves`` and ``strata`` (all :func:`run_split` tables), ``summary``
        (:func:`~valid_sklearn.report.summarise_splits`) and the ``data``.
    """
    from joblib import Parallel, delayed, effective_n_jobs

    data = _load() if data is None else data
    lidars = list(data.lidar) if lidars is None else list(lidars)
    jobs = [(lidar, seed) for lidar in lidars for seed in seeds]
    bar = progress_bar(total=len(jobs), show=progress, desc="frame splits")
    parts = []
    # never more workers than frame splits to run or cores to run them on
    workers = max(1, min(len(jobs), effective_n_jobs(n_jobs), os.cpu_count() or 1))
    for part in Parallel(n_jobs=workers, return_as="generator")(
        delayed(run_split)(
            data, lidar, seed, settings=settings, controls=controls, **pipeline_params
        )
        for lidar, seed in jobs
    ):
        parts.append(part)
        bar.update()
    bar.close()
    rows = pd.concat([p.rows for p in parts], ignore_index=True)
    curves = pd.concat([p.curves for p in parts], ignore_index=True)
    strata = pd.concat([p.strata for p in parts], ignore_index=True)
    return Bunch(
        rows=rows, curves=curves, strata=strata, summary=summarise_splits(rows), data=data
    )


def _load() -> Bunch:
    from ..datasets import load_kitti_val

    return load_kitti_val()
