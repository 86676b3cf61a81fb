"""A verifier that ships trained: VaLID on a LiDAR detector and a camera it has never seen,
with no labels of theirs.

:func:`fit_label_free` trains it on several (LiDAR, camera) pairs at once
(:func:`~valid_sklearn.label_free.pool_pairs`: a LiDAR score read as the share of its
detector's boxes about that high that the pair's camera confirms, a camera's as its quantile
within its outputs, every camera under one name), with its out-of-fold predictions made leaving one
LiDAR detector out at a time, and chooses the final score of every class by the races of
those held-out detectors (:func:`~valid_sklearn.fusion.race_choice_across`): a rule must
help a detector it was not trained on and harm none. :func:`load_pretrained` loads the
model shipped in the package (``scripts/build_pretrained.py`` rebuilds it bit for bit).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import resources

import numpy as np
import pandas as pd

from ._defaults import DEFAULT_MAX_TP_LOSS

__all__ = [
    "PRETRAINED",
    "QUANTILE_SHARES",
    "UNSEEN_METRICS",
    "UNSEEN_SIGMAS",
    "UNSEEN_TOLERANCE",
    "fit_label_free",
    "load_pretrained",
]

#: name -> (file in valid_sklearn/datasets/data, what it was trained on)
PRETRAINED = {
    "kitti": (
        "pretrained_kitti.skops",
        "KITTI val half A only (the 1884 frames of val_half_a.txt; half B never seen): "
        "Point-GNN (Car), PointRCNN (Car, Pedestrian, Cyclist) and TED-S (Car), each with "
        "the Frustum-PointNets 2D detector and a KITTI-trained YOLO as its one camera",
    )
}

#: The metrics the held-out detectors' races may not lower: 3D AP, the objective. Guarding
#: 2D and AOS too left PointRCNN's Car, held out, without any gain (benchmarks/README.md).
UNSEEN_METRICS = ("3d",)
#: Their admission: a gain less one standard error not below -0.1. The stricter default of
#: a pair's own race (two errors, 0) halved what a held-out LiDAR gained
#: (``benchmarks/measure_pretrained.py``; the figures in ``benchmarks/README.md``).
UNSEEN_SIGMAS, UNSEEN_TOLERANCE = 1.0, 0.1
#: The quantile's shares in a confirmed score that ``fit_label_free(scores='confirmed')``
#: races on its held-out detectors: a grid from the camera's word almost alone to a third
#: of the detector's ranking (the quantile alone, 1, harmed a held-out TED-S's Easy).
QUANTILE_SHARES = (0.001, 0.01, 0.1, 0.3)


def fit_label_free(
    lidars: Mapping[str, pd.DataFrame],
    cameras: Mapping[str, pd.DataFrame],
    ground_truth: pd.DataFrame,
    image_sizes: pd.DataFrame,
    frames: Sequence[str],
    *,
    metrics: Sequence[str] = UNSEEN_METRICS,
    lidar_3d="auto",
    scores: str = "confirmed",
    quantile_share="auto",
    random_state: int = 0,
    **verifier_params,
):
    """Train a label-free verifier on every (LiDAR, camera) pair of ``lidars`` x ``cameras``.

    Parameters
    ----------
    lidars : dict of str to DataFrame
        Two or more LiDAR detectors' box tables (their labels are used here, at training
        time only).
    cameras : dict of str to DataFrame
        Camera tables; each is paired with every LiDAR detector, under the one name
        ``'camera'``.
    ground_truth, image_sizes : DataFrame
        KITTI labels and image sizes of ``frames``.
    frames : sequence of str
        The training frames.
    metrics : sequence of str, default=UNSEEN_METRICS
        What the held-out detectors' races may not lower.
    lidar_3d : bool or 'auto', default='auto'
        The LiDAR-side block (range, 3D size, yaw, crowding) in the features; 'auto' fits
        with and without it and gives each class the one its held-out detectors' chosen
        rules gain more with, on the mean over the readings (a
        :class:`~valid_sklearn.verifiers.ClassPartsVerifier` where classes differ: each
        class its own trees, threshold and final score). Held out, a Car detector gains more
        without it (its sizes and crowding are what detectors share least), while the
        classes one training detector alone writes borrow more from Car with it (the
        shipped model: Car without, Pedestrian and Cyclist with; ``benchmarks/README.md``).
    scores : {'confirmed', 'quantile'}, default='confirmed'
        What the model reads as a LiDAR box's score: the share of the detector's boxes the
        camera confirms at its quantile (:func:`~valid_sklearn.label_free.with_confirmed`:
        the same for a detector writing 4 boxes a frame or 30), or the quantile within the
        detector's outputs (0.5.0's). Held out, over 5 splits, PointRCNN gained 61-63% of
        what its own labels give against 35-41% with 0.5.0's quantiles and block
        (``benchmarks/measure_pretrained.py``, ``--scores quantile``). A reference
        (:meth:`SavedModel.with_reference
        <valid_sklearn.persistence.SavedModel.with_reference>`) stores each class's curve,
        for one frame at a time and the ONNX graph.
    quantile_share : float in (0, 1] or 'auto', default='auto'
        With ``scores='confirmed'``: the quantile's share in the score
        (:func:`~valid_sklearn.label_free.confirmed_scores`); 'auto' fits every share of
        :data:`QUANTILE_SHARES` and keeps, for every class, the one whose held-out
        detectors' chosen rules gain most summed over the classes, each with its feature
        set (``features['quantile_share']`` and ``features['class_reading']``: each
        class's; ``features['reading_race']``: each candidate's gain per class).
    random_state : int, default=0
    **verifier_params
        :class:`~valid_sklearn.HGBVerifier` parameters.

    Returns
    -------
    model : SavedModel
        With ``features['scores']`` ``'confirmed'`` or ``'quantile'``:
        :meth:`SavedModel.rescore <valid_sklearn.persistence.SavedModel.rescore>` reads the
        scores of the tables it is given so before verifying them.
    """
    if scores not in ("quantile", "confirmed"):
        raise ValueError(f"fit_label_free: scores={scores!r}; expected 'quantile' or 'confirmed'")
    if quantile_share != "auto" and not (
        isinstance(quantile_share, (int, float)) and 0 < quantile_share <= 1
    ):
        raise ValueError(
            f"fit_label_free: quantile_share={quantile_share!r}; expected 'auto' or a number "
            "in (0, 1]"
        )
    if len(lidars) < 2:
        raise ValueError(
            f"fit_label_free: got {len(lidars)} LiDAR detector(s); expected two or more, "
            "each held out in turn to choose the final score"
        )
    shares = (
        [None]
        if scores == "quantile"
        else list(QUANTILE_SHARES if quantile_share == "auto" else [quantile_share])
    )
    blocks = [False, True] if lidar_3d == "auto" else [bool(lidar_3d)]
    fits = _candidates(lidars, cameras, ground_truth, image_sizes, frames, scores, shares,
                       blocks, metrics, random_state, verifier_params)  # fmt: skip
    # each class the feature set its held-out detectors' chosen rules gain more with, on the
    # mean over the readings (a set judged on every fit of it, not on its luckiest): a Car
    # detector's 3D sizes and crowding are what detectors share least, while a class one
    # teacher alone writes borrows from Car through them; then one reading for every class,
    # the one whose rules gain most summed over the classes, each with its feature set (the
    # classes' races pooled: a class's best reading alone picked noise, benchmarks/README.md)
    classes = sorted(next(iter(fits.values()))[2])
    block = {c: max(blocks, key=lambda b: np.mean([fits[b, s][2][c] for s in shares]))
             for c in classes}  # fmt: skip
    share = max(shares, key=lambda s: sum(fits[block[c], s][2][c] for c in classes))
    chosen = {c: (block[c], share) for c in classes}
    return _label_free_model(fits, chosen, scores, lidars, frames)


def _candidates(lidars, cameras, ground_truth, image_sizes, frames, scores, shares, blocks,
                metrics, random_state, verifier_params) -> dict:  # fmt: skip
    """``{(block, share): (features, verifier, {class: its chosen rule's held-out gain})}``
    for every reading ``shares`` and feature set ``blocks`` (:func:`_fit_held_out`)."""
    from .label_free import pool_pairs
    from .labels import label_detections

    fits, y = {}, None
    for share in shares:
        pooled = pool_pairs(lidars, cameras, ground_truth, image_sizes, frames, scores=scores,
                            quantile_share=share)  # fmt: skip
        if y is None:  # the same boxes under every reading: their labels once
            y = label_detections(pooled["lidar"], pooled["ground_truth"])
        for block in blocks:  # each reading and feature set its own held-out races
            fits[block, share] = _fit_held_out(pooled, y, list(lidars), block, metrics,
                                               random_state, verifier_params)  # fmt: skip
    return fits


def _label_free_model(fits: dict, chosen: dict, scores: str, lidars, frames):
    """The model giving each class (``chosen``: class -> candidate key) its candidate's
    trees, threshold and final score, with what the choice was made on."""
    from .label_free import density_limits
    from .persistence import SavedModel
    from .pipeline import VaLIDPipeline

    classes = sorted(chosen)
    features, verifier = _class_parts(fits, chosen)
    pipe = VaLIDPipeline([("features", features), ("verifier", verifier)])
    model = SavedModel.from_pipeline(pipe)
    model.features["scores"] = scores
    if scores == "confirmed":
        model.features["quantile_share"] = {c: float(chosen[c][1]) for c in classes}
    model.features["class_reading"] = {
        c: {"lidar_3d": bool(b), "quantile_share": s} for c, (b, s) in chosen.items()
    }
    model.features["reading_race"] = [
        {"lidar_3d": b, "quantile_share": s, "gains": {c: float(v) for c, v in f[2].items()}}
        for (b, s), f in fits.items()
    ]
    model.features["density_limits"] = density_limits(
        {name: t[t["frame"].astype(str).isin(set(map(str, frames)))] for name, t in lidars.items()}
    )
    return model


def _class_parts(fits: dict, chosen: dict):
    """The features and verifier giving each class its chosen candidate's verifier: that
    verifier itself where all chose one, else a
    :class:`~valid_sklearn.verifiers.ClassPartsVerifier` on the widest feature set."""
    from .verifiers import ClassPartsVerifier

    keys = list(dict.fromkeys(chosen.values()))
    if len(keys) == 1:
        return fits[keys[0]][:2]
    features = fits[max(keys, key=lambda k: k[0])][0]  # with the block where one reads it
    names = [str(n) for n in features.get_feature_names_out()]
    parts = []
    for key in keys:
        own = [str(n) for n in fits[key][0].get_feature_names_out()]
        classes = [c for c, k in chosen.items() if k == key]
        parts.append((classes, [names.index(n) for n in own], fits[key][1]))
    one_hot = {c: names.index(f"class_{c}") for c in chosen}
    verifier = ClassPartsVerifier.from_parts(parts, one_hot, len(names))
    verifier.fusion_race_ = pd.concat(  # each class's race, its part's
        [v.fusion_race_[v.fusion_race_["class"].isin(classes)] for classes, _, v in parts],
        ignore_index=True,
    )
    return features, verifier


def _fit_held_out(pooled, y, names, lidar_3d, metrics, random_state, verifier_params):
    """The pooled pairs' features and verifier (labels ``y``), its final score chosen by the
    races of each detector held out in turn, and each class's chosen rule's mean gain over
    them."""
    from .features import FeatureBuilder
    from .fusion import race_blends, race_choice_across
    from .verifiers import HGBVerifier

    det, gt = pooled["lidar"], pooled["ground_truth"]
    detector = pd.Categorical(pooled["detector"], categories=names).codes
    features = FeatureBuilder(pooled["cameras"], pooled["image_sizes"], lidar_3d=lidar_3d)
    features.fit(det)
    X = features.transform(det)
    classes = det["type"].astype(str).to_numpy()
    # one fold per detector (GroupKFold over as many groups): each predicted by the others
    params = {"max_tp_loss": DEFAULT_MAX_TP_LOSS, "admission": "strict", **verifier_params}
    verifier = HGBVerifier(cv=len(names), b=0.5, random_state=random_state, **params)
    verifier.fit(X, y, groups=detector, classes=classes)
    accepted = verifier.oof_proba_ >= verifier.row_thresholds(classes)
    races = {}
    for k, name in enumerate(names):
        own = detector == k
        races[name] = race_blends(
            det[own], verifier.oof_proba_[own], accepted[own], gt, metrics=metrics,
            random_state=random_state,
        )  # fmt: skip
    choice = race_choice_across(
        races,
        metrics=metrics,
        sigmas=UNSEEN_SIGMAS,
        tolerance=UNSEEN_TOLERANCE,
        admission=params["admission"],
    )
    verifier._set_blends(choice)  # a class no rule helped without harm: the LiDAR ranking
    verifier.set_params(b="auto", metrics=tuple(metrics))  # as chosen
    verifier.fusion_race_ = pd.concat(
        [r.assign(detector=n) for n, r in races.items()], ignore_index=True
    )
    values = np.nan_to_num(choice["value"].to_numpy(dtype=np.float64))  # none admitted: 0
    return features, verifier, dict(zip(map(str, choice["class"]), values.tolist()))


def load_pretrained(name: str = "kitti"):
    """The verifier shipped with the package, ready for a new detector without labels.

    ``'kitti'`` was trained on KITTI val half A only (the 1884 frames of
    ``val_half_a.txt``; the 1885 of half B it has never seen): Point-GNN (Car), PointRCNN
    (Car, Pedestrian, Cyclist) and TED-S (Car), each paired with the Frustum-PointNets 2D
    detector and with a KITTI-trained YOLO as its one camera. It reads a LiDAR score as the
    share of the detector's boxes about that high that the camera confirms, within the
    outputs it is given (a whole result set; for one frame at a time, give it a reference of
    the detector's outputs: :meth:`SavedModel.with_reference
    <valid_sklearn.persistence.SavedModel.with_reference>`), takes one camera of any name,
    and passes boxes of other classes through unchanged (with a warning). A class whose
    boxes a frame lie outside what its training detectors wrote keeps the detector's
    scores, with a warning (its guard: :func:`~valid_sklearn.label_free.rescore_label_free`).

    Parameters
    ----------
    name : {'kitti'}, default='kitti'

    Returns
    -------
    model : SavedModel

    Examples
    --------
    >>> from valid_sklearn import load_pretrained
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> data = load_kitti_val()
    >>> model = load_pretrained("kitti")
    >>> model.features["scores"], sorted(model.features["classes"])
    ('confirmed', ['Car', 'Cyclist', 'Pedestrian'])
    >>> out = model.rescore(data.lidar["pointgnn"], {"rgb": data.cameras["fpointnet"]},
    ...                     data.image_sizes)
    >>> len(out) == len(data.lidar["pointgnn"]), bool((out["score_lidar"] > 1).any())
    (True, True)
    """
    from .persistence import SavedModel

    if name not in PRETRAINED:
        raise ValueError(f"no pretrained model {name!r}; expected one of {sorted(PRETRAINED)}")
    path = resources.files("valid_sklearn.datasets") / "data" / PRETRAINED[name][0]
    with resources.as_file(path) as file:
        return SavedModel.load(file)
