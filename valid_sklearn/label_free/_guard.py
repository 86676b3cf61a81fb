"""The label-free model's guard: the boxes a frame its teachers wrote (the limits a detector's
outputs are held against) and the classes it verifies or leaves as they are."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

#: The guard's limits: a detector whose average frame holds fewer boxes of a class than
#: the teachers' 1st percentile frame, or more than their 99th, is outside what the model
#: learnt quantiles from.
GUARD_PERCENTILES = (1.0, 99.0)


def say_passed_once(types: np.ndarray, known, warned: set, stacklevel: int) -> None:
    """One warning for the classes of ``types`` outside ``known`` not yet in ``warned``
    (a per-frame verifier's passed-through classes, said once each)."""
    import warnings

    from ..tables import ValidSklearnWarning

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

    from ..tables import ValidSklearnWarning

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


def verified_classes(model) -> list[str]:
    """The classes a label-free model verifies: its own, and of those, with a reference,
    the ones the reference's LiDAR wrote."""
    classes = list(model.features["classes"])
    reference = model.features.get("reference")
    return [c for c in classes if c in reference["lidar"]] if reference else classes
