"""Detector-agnostic inputs without labels: every detector's scores as their quantile within
its own outputs, and the pooled table of several detector pairs that a shipped verifier
learns from.

A detector's scores mean nothing to another detector's verifier (Point-GNN's run to 200,
PointRCNN's are logits squashed to [0, 1], TED-S's are calibrated); their order within the
detector's own outputs does. :func:`score_quantiles` maps each score to the share of the
detector's boxes of its class that score lower (ties counted half), computed from the
unlabeled outputs alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from .tables import frame_id

__all__ = [
    "FRAME_OFFSET",
    "GUARD_PERCENTILES",
    "boxes_per_frame",
    "density_limits",
    "pool_pairs",
    "quantiles_against",
    "verified_classes",
    "with_reference",
    "rescore_label_free",
    "say_passed_once",
    "score_quantiles",
    "score_reference",
    "with_quantiles",
]

#: Frame ids of the ``k``-th pooled pair are shifted by ``k * FRAME_OFFSET``: KITTI's
#: frames stay below it, so every pair's frames stay apart and six digits long.
FRAME_OFFSET = 10_000
#: The guard's limits: a detector whose average frame holds fewer boxes of a class than
#: the teachers' 1st percentile frame, or more than their 99th, is outside what the model
#: learnt quantiles from.
GUARD_PERCENTILES = (1.0, 99.0)


def score_quantiles(table: pd.DataFrame) -> np.ndarray:
    """The mid-rank quantile of every row's ``score`` among the rows of its class.

    ``(n_below + n_equal / 2) / n`` of the rows of the same ``type``: in (0, 1), ties
    equal, the order within a class kept (KITTI AP, evaluated per class, is unchanged).
    Only ``type`` and ``score`` are read: no label column.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import score_quantiles
    >>> t = pd.DataFrame({"type": ["Car", "Car", "Car", "Car", "Cyclist"],
    ...                   "score": [0.9, 120.0, 0.9, 0.1, 0.3]})
    >>> score_quantiles(t).tolist()
    [0.5, 0.875, 0.5, 0.125, 0.5]
    """
    types = table["type"].astype(str).to_numpy()
    score = table["score"].to_numpy(dtype=np.float64)
    return quantiles_against(types, score, _sorted_by_class(types, score))


def _sorted_by_class(types: np.ndarray, score: np.ndarray) -> dict[str, np.ndarray]:
    """Each class's scores, sorted."""
    return {str(n): np.sort(score[types == n]) for n in np.unique(types)}


def with_quantiles(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with its scores replaced by :func:`score_quantiles`."""
    return table.assign(score=score_quantiles(table)) if len(table) else table


def quantiles_against(
    types: np.ndarray, scores: np.ndarray, reference: Mapping[str, np.ndarray]
) -> np.ndarray:
    """Every score's mid-rank quantile among the sorted ``reference`` scores of its class:
    what :func:`score_quantiles` gives a box of the reference set, for a box of any frame.
    NaN for a class the reference lacks.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn.label_free import quantiles_against
    >>> ref = {"Car": np.array([0.1, 0.9, 0.9, 120.0])}
    >>> quantiles_against(np.array(["Car", "Car", "Van"]), np.array([0.9, 200.0, 0.5]), ref)
    array([0.5, 1. , nan])
    """
    out = np.full(len(scores), np.nan)
    for name in np.unique(types):  # a handful of classes
        ref = reference.get(str(name))
        if ref is None:
            continue
        rows = types == name
        s = scores[rows]
        out[rows] = (np.searchsorted(ref, s, "left") + np.searchsorted(ref, s, "right")) / (
            2.0 * len(ref)
        )
    return out


def score_reference(lidar: pd.DataFrame, camera: pd.DataFrame, camera_name: str) -> dict:
    """A detector's and its camera's unlabelled outputs, kept as what a label-free model
    needs to rank one frame's scores: each class's sorted scores, and the LiDAR's boxes a
    frame for the guard (see :func:`with_reference`).

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import score_reference
    >>> lidar = pd.DataFrame({"frame": ["000001"] * 3, "type": ["Car"] * 3,
    ...                       "score": [0.9, 0.2, 0.5]})
    >>> ref = score_reference(lidar, lidar, "rgb")
    >>> ref["lidar"]["Car"].tolist(), ref["boxes_per_frame"], ref["camera_name"]
    ([0.2, 0.5, 0.9], {'Car': 3.0}, 'rgb')
    """

    def sorted_scores(table):
        types = table["type"].astype(str).to_numpy()
        return _sorted_by_class(types, table["score"].to_numpy(dtype=np.float64))

    return {
        "lidar": sorted_scores(lidar),
        "camera": sorted_scores(camera),
        "camera_name": str(camera_name),
        "boxes_per_frame": boxes_per_frame(lidar),
    }


def with_reference(model, lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame]):
    """A label-free model with a reference of the detector's unlabelled outputs stored in
    it (``features['reference']``, :func:`score_reference`), so that it ranks one frame's
    scores as it ranks a result set's.

    Parameters
    ----------
    model : SavedModel
        A label-free model (:func:`~valid_sklearn.load_pretrained`).
    lidar : DataFrame
        The detector's outputs on frames like the ones it will verify (a few hundred
        frames); only ``frame``, ``type`` and ``score`` are read, no label.
    cameras : dict of str to DataFrame
        The one camera of any name, on the same frames; ``verify`` then takes it by
        that name.

    Returns
    -------
    model : SavedModel
        A copy holding each class's sorted LiDAR and camera scores and the LiDAR's boxes a
        frame (which the guard checks once). With the whole result set as its reference a
        frame's answer is what ``rescore`` gives that set, bit for bit.

    Examples
    --------
    >>> from valid_sklearn import FrameVerifier, load_pretrained
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["pointrcnn"], data.cameras["fpointnet"]
    >>> model = load_pretrained().with_reference(lidar, {"rgb": cam})
    >>> verifier = FrameVerifier.from_saved(model, image_sizes=data.image_sizes)
    >>> out = verifier.verify(lidar[lidar["frame"] == "000008"],
    ...                       {"rgb": cam[cam["frame"] == "000008"]})
    >>> whole = load_pretrained().rescore(lidar, {"rgb": cam}, data.image_sizes,
    ...                                   drop_rejected=False)
    >>> bool((out["score"] == whole.loc[out.index, "score"]).all())
    True
    """
    from dataclasses import replace

    from .tables import validate_table

    if model.features.get("scores") != "quantile":
        raise ValueError(
            "with_reference: the model reads the detector's own scores; a reference is for a "
            "label-free model (load_pretrained)"
        )
    if len(cameras) != len(model.camera_names):
        raise ValueError(
            f"with_reference: the model takes {len(model.camera_names)} camera(s) of any "
            f"name; got {len(cameras)}"
        )
    ((name, camera),) = cameras.items()
    lidar = validate_table(lidar, require_score=True, name="lidar")
    camera = validate_table(camera, require_score=True, name=f"camera {name!r}")
    if not len(lidar):
        raise ValueError("with_reference: lidar holds no box; expected the detector's outputs")
    reference = score_reference(lidar, camera, name)
    return replace(model, features={**model.features, "reference": reference})


def say_passed_once(types: np.ndarray, known, warned: set, stacklevel: int) -> None:
    """One warning for the classes of ``types`` outside ``known`` not yet in ``warned``
    (a per-frame verifier's passed-through classes, said once each)."""
    import warnings

    from .tables import ValidSklearnWarning

    new = sorted(set(types.tolist()) - set(known) - warned)
    if new:
        warned.update(new)
        warnings.warn(
            f"boxes of {', '.join(new)} pass through unchanged: the model and its reference "
            f"know {', '.join(known)}",
            ValidSklearnWarning,
            stacklevel=stacklevel,
        )


def _frame_counts(table: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(class names, boxes of each class in each frame holding a box: classes x frames)."""
    frame = pd.factorize(table["frame"].astype(str))[0]
    names, cls = np.unique(table["type"].astype(str).to_numpy(), return_inverse=True)
    counts = np.zeros((len(names), frame.max() + 1 if len(frame) else 0), dtype=np.int64)
    np.add.at(counts, (cls, frame), 1)
    return names, counts


def boxes_per_frame(table: pd.DataFrame) -> dict[str, float]:
    """Each class's boxes per frame, over the frames holding a box of ``table``.

    Examples
    --------
    >>> import pandas as pd
    >>> from valid_sklearn.label_free import boxes_per_frame
    >>> boxes_per_frame(pd.DataFrame({"frame": ["000001", "000001", "000002"],
    ...                               "type": ["Car", "Car", "Cyclist"]}))
    {'Car': 1.0, 'Cyclist': 0.5}
    """
    names, counts = _frame_counts(table)
    return {str(n): float(c.mean()) for n, c in zip(names, counts)}


def density_limits(lidars: Mapping[str, pd.DataFrame]) -> dict[str, list[float]]:
    """The guard's limits per class: the :data:`GUARD_PERCENTILES` of the boxes a frame
    of the class, pooled over every training detector's frames that hold a box.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.label_free import density_limits
    >>> density_limits(load_kitti_val().lidar)["Car"]
    [1.0, 15.0]
    """
    pooled: dict[str, list] = {}
    for table in lidars.values():
        names, counts = _frame_counts(table)
        for name, c in zip(names, counts):
            pooled.setdefault(str(name), []).append(c)
    return {
        name: [float(v) for v in np.percentile(np.concatenate(parts), GUARD_PERCENTILES)]
        for name, parts in sorted(pooled.items())
    }


def _guarded(model, lidar: pd.DataFrame, camera: str) -> list[str]:
    """The classes of ``lidar`` whose boxes a frame lie outside the model's limits, said
    in one warning with the numbers."""
    import warnings

    from .tables import ValidSklearnWarning

    limits = model.features.get("density_limits")
    reference = model.features.get("reference")
    if not limits or not (len(lidar) or reference):
        return []
    density = reference["boxes_per_frame"] if reference else boxes_per_frame(lidar)
    out = {
        c: d for c, d in density.items() if c in limits and not limits[c][0] <= d <= limits[c][1]
    }
    if out:
        said = "; ".join(
            f"{c} {d:.1f} boxes a frame (the teachers' frames: {limits[c][0]:g} to "
            f"{limits[c][1]:g}, percentiles {GUARD_PERCENTILES[0]:g} to {GUARD_PERCENTILES[1]:g})"
            for c, d in out.items()
        )
        warnings.warn(
            f"the label-free model was not trained on a detector like this one: {said}; "
            f"{', '.join(out)} keep{'s' if len(out) == 1 else ''} the LiDAR scores (nothing "
            f"rejected; camera {camera!r} still reported). guard=False (verify --no-guard) "
            "verifies them all the same",
            ValidSklearnWarning,
            stacklevel=4,
        )
    return list(out)


def _shifted(table: pd.DataFrame, k: int) -> pd.DataFrame:
    frame = table["frame"].astype(str).astype(np.int64) + k * FRAME_OFFSET
    return table.assign(frame=frame.map(frame_id))


def pool_pairs(
    lidars: Mapping[str, pd.DataFrame],
    cameras: Mapping[str, pd.DataFrame],
    ground_truth: pd.DataFrame,
    image_sizes: pd.DataFrame,
    frames: Sequence[str],
    camera: str = "camera",
) -> dict:
    """Every (LiDAR, camera) pair on ``frames`` as one table, scores as quantiles.

    The ``k``-th pair's frames are renamed ``frame + k * FRAME_OFFSET`` (its ground truth
    and image sizes with them), so that pairs never share a frame; every camera is named
    ``camera``. Quantiles are computed within each detector's own outputs on ``frames``.

    Returns
    -------
    pooled : dict
        ``lidar``, ``cameras`` (``{camera: table}``), ``ground_truth``, ``image_sizes``
        and ``detector`` (the LiDAR name of every row of ``lidar``).
    """
    if (len(lidars) * len(cameras) + 1) * FRAME_OFFSET >= 1_000_000:
        raise ValueError(f"pool_pairs: at most {1_000_000 // FRAME_OFFSET - 1} pairs")
    keep = pd.Index([str(f) for f in frames])

    def on(table):
        return table[table["frame"].astype(str).isin(keep)].reset_index(drop=True)

    parts: dict[str, list] = {"lidar": [], "camera": [], "gt": [], "sizes": [], "who": []}
    gt, sizes = on(ground_truth), on(image_sizes)
    lidar_q = {name: with_quantiles(on(t)) for name, t in lidars.items()}
    camera_q = {name: with_quantiles(on(t)) for name, t in cameras.items()}
    k = 0
    for name, det in lidar_q.items():
        for cam in camera_q.values():
            k += 1
            parts["lidar"].append(_shifted(det, k))
            parts["camera"].append(_shifted(cam, k))
            parts["gt"].append(_shifted(gt, k))
            parts["sizes"].append(_shifted(sizes, k))
            parts["who"].append(np.full(len(det), name, dtype=object))
    return {
        "lidar": pd.concat(parts["lidar"], ignore_index=True),
        "cameras": {camera: pd.concat(parts["camera"], ignore_index=True)},
        "ground_truth": pd.concat(parts["gt"], ignore_index=True),
        "image_sizes": pd.concat(parts["sizes"], ignore_index=True),
        "detector": np.concatenate(parts["who"]),
    }


def verified_classes(model) -> list[str]:
    """The classes a label-free model verifies: its own, and of those, with a reference,
    the ones the reference's LiDAR wrote."""
    classes = list(model.features["classes"])
    reference = model.features.get("reference")
    return [c for c in classes if c in reference["lidar"]] if reference else classes


def _ranked(table: pd.DataFrame, reference) -> pd.DataFrame:
    """``table``'s scores as quantiles: within it, or among ``reference``'s (its rows of
    a class the reference lacks left out)."""
    if reference is None:
        return with_quantiles(table)
    q = quantiles_against(table["type"].astype(str).to_numpy(),
                          table["score"].to_numpy(dtype=np.float64), reference)  # fmt: skip
    return table.assign(score=q)[~np.isnan(q)]


def rescore_label_free(model, lidar, cameras, image_sizes=None, drop_rejected=None, guard=True):
    """Rescore ``lidar`` with a label-free model: scores ranked within the tables given.

    The LiDAR scores become their quantiles within ``lidar`` (per class), the camera's
    within its table (or, for a model given a reference of the detector's outputs, among
    the reference's scores: :func:`quantiles_against`; a camera box of a class the
    reference's camera never wrote is not used), and the one camera of any name takes the
    model's camera's place;
    the final score is the model's rule on the quantile score (the same order within a
    class), ``score_lidar`` keeps the detector's own. Boxes of a class the model does not
    know pass through unchanged (``p_valid`` NaN, accepted), with a
    :class:`~valid_sklearn.tables.ValidSklearnWarning`.

    The guard (``guard=True``, needing no label): a class whose boxes a frame lie outside
    what the training detectors wrote (``features['density_limits']``, see
    :func:`density_limits`) keeps the detector's scores, every box accepted (``p_valid``
    and the camera evidence still given), said in one warning with the numbers: its
    quantiles would not mean what the model learnt (a detector writing 30 weak candidates
    a frame puts a weak box where a teacher keeps its confident ones).

    Returns
    -------
    rescored : DataFrame
        As :func:`~valid_sklearn.rescore_detections`, every input row in its place.
    """
    import warnings

    from .rescoring import rescore_detections
    from .tables import ValidSklearnWarning, validate_table

    names = list(model.camera_names)
    if len(cameras) != len(names):
        raise ValueError(
            f"the label-free model takes {len(names)} camera(s) of any name; got "
            f"{len(cameras)} ({', '.join(map(str, cameras)) or 'none'})"
        )
    lidar = validate_table(lidar, require_score=True, name="lidar")
    reference = model.features.get("reference")
    classes = verified_classes(model)
    known = lidar["type"].astype(str).isin(classes).to_numpy()
    if not known.all():
        other = sorted(set(lidar.loc[~known, "type"].astype(str)))
        warnings.warn(
            f"{int((~known).sum())} boxes of {', '.join(other)} pass through unchanged: the "
            f"model {'and its reference know' if reference else 'knows'} {', '.join(classes)}",
            ValidSklearnWarning,
            stacklevel=3,
        )
    mine = lidar[known]
    ranked = {n: _ranked(validate_table(t, require_score=True, name=f"camera {c!r}"),
                         reference and reference["camera"])
              for n, (c, t) in zip(names, cameras.items())}  # fmt: skip
    with warnings.catch_warnings(record=True) as said:  # in the caller's camera names
        warnings.simplefilter("always", ValidSklearnWarning)
        pipe = model.pipeline(mine, ranked, image_sizes)
    for w in said:
        text = str(w.message)
        for n, c in zip(names, cameras):
            text = text.replace(f"cameras[{n!r}]", f"cameras[{c!r}]")
        warnings.warn(text, w.category, stacklevel=3)  # at the caller of SavedModel.rescore
    out = rescore_detections(pipe, _ranked(mine, reference and reference["lidar"]),
                             drop_rejected=False)  # fmt: skip
    out["score_lidar"] = mine["score"].to_numpy(dtype=np.float64)
    if "camera" in out:  # the match named by the caller's camera, not the model's
        out["camera"] = out["camera"].replace(dict(zip(names, map(str, cameras))))
    if guard:
        kept = mine["type"].astype(str).isin(_guarded(model, mine, next(iter(cameras)))).to_numpy()
        out.loc[kept, "score"] = out["score_lidar"].to_numpy()[kept]
        out.loc[kept, "accepted"] = True
    rest = lidar[~known].assign(
        score_lidar=lambda t: t["score"].astype(np.float64),
        p_valid=np.nan,
        accepted=True,
        camera="none",
        camera_iou=0.0,
        camera_score=0.0,
    )
    if "distance" in out and {"x", "z"} <= set(rest.columns):
        rest["distance"] = np.hypot(rest["x"].to_numpy(float), rest["z"].to_numpy(float))
    both = out
    if len(rest):  # back in the input's order (its index may repeat)
        order = np.argsort(np.r_[np.flatnonzero(known), np.flatnonzero(~known)], kind="stable")
        both = pd.concat([out, rest.reindex(columns=out.columns)]).iloc[order]
    if drop_rejected is None:
        drop_rejected = getattr(model.verifier, "rejected", "drop") == "drop"
    return both[both["accepted"].to_numpy()] if drop_rejected else both
