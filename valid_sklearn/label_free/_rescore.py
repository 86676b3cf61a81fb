"""A label-free model on a result set: scores ranked, the pipeline run, the guard applied."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ._confirmed import confirmed_scores, match_threshold, with_confirmed
from ._guard import _guarded, verified_classes
from ._quantiles import quantiles_against, with_quantiles


def _ranked(table: pd.DataFrame, reference) -> pd.DataFrame:
    """``table``'s scores as quantiles: within it, or among ``reference``'s (its rows of
    a class the reference lacks left out)."""
    if reference is None:
        return with_quantiles(table)
    q = quantiles_against(table["type"].astype(str).to_numpy(),
                          table["score"].to_numpy(dtype=np.float64), reference)  # fmt: skip
    return table.assign(score=q)[~np.isnan(q)]


def rescore_label_free(model, lidar, cameras, image_sizes=None, drop_rejected=None, guard=True):
    """Rescore ``lidar`` with a label-free model: scores read within the tables given.

    The LiDAR scores become their quantiles within ``lidar`` (per class), the camera's
    within its table (or, for a model given a reference of the detector's outputs, among
    the reference's scores: :func:`quantiles_against`; a camera box of a class the
    reference's camera never wrote is not used), and the one camera of any name takes the
    model's camera's place (a model with ``features['scores'] == 'confirmed'`` reads the
    LiDAR's quantiles through the share of boxes the camera confirms, fitted on the tables
    given: :func:`with_confirmed`);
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

    from ..rescoring import rescore_detections
    from ..tables import ValidSklearnWarning, validate_table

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
    given = {n: validate_table(t, require_score=True, name=f"camera {c!r}")
             for n, (c, t) in zip(names, cameras.items())}  # fmt: skip
    ranked = {n: _ranked(t, reference and reference["camera"]) for n, t in given.items()}
    with warnings.catch_warnings(record=True) as said:  # in the caller's camera names
        warnings.simplefilter("always", ValidSklearnWarning)
        pipe = model.pipeline(mine, ranked, image_sizes)
    for w in said:
        text = str(w.message)
        for n, c in zip(names, cameras):
            text = text.replace(f"cameras[{n!r}]", f"cameras[{c!r}]")
        warnings.warn(text, w.category, stacklevel=3)  # at the caller of SavedModel.rescore
    confirmed, share = (
        model.features["scores"] == "confirmed",
        model.features.get("quantile_share"),
    )
    if confirmed and not reference:  # through the curves fitted on the tables given
        scored = with_confirmed(mine, given[names[0]], match_threshold(model), share)
    else:
        scored = _ranked(mine, reference and reference["lidar"])
    if confirmed and reference:  # through the reference's curves
        types = scored["type"].astype(str).to_numpy()
        q = scored["score"].to_numpy(dtype=np.float64)
        scored = scored.assign(score=confirmed_scores(q, types, reference["confirmation"], share))
    out = rescore_detections(pipe, scored, drop_rejected=False)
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
