"""Detector-agnostic inputs without labels: every detector's scores as their quantile within
its own outputs, and the pooled table of several detector pairs that a shipped verifier
learns from.

A detector's scores mean nothing to another detector's verifier (Point-GNN's run to 200,
PointRCNN's are logits squashed to [0, 1], TED-S's are calibrated); their order within the
detector's own outputs does. :func:`score_quantiles` maps each score to the share of the
detector's boxes of its class that score lower (ties counted half), computed from the
unlabeled outputs alone. :func:`with_confirmed` reads a quantile as the share of the
detector's boxes about that high that the camera confirms (the same for a detector writing 4
boxes a frame or 30).
"""

from ._confirmed import (
    QUANTILE_SHARE,
    camera_confirmed,
    confirmation_curves,
    confirmed_scores,
    with_confirmed,
)
from ._guard import (
    GUARD_PERCENTILES,
    _guarded,  # noqa: F401 - the per-frame verifiers' guard
    boxes_per_frame,
    density_limits,
    say_passed_once,
    verified_classes,
)
from ._pool import FRAME_OFFSET, pool_pairs
from ._quantiles import quantiles_against, score_quantiles, with_quantiles
from ._reference import score_reference, with_reference
from ._rescore import rescore_label_free

__all__ = [
    "FRAME_OFFSET",
    "GUARD_PERCENTILES",
    "QUANTILE_SHARE",
    "boxes_per_frame",
    "camera_confirmed",
    "confirmation_curves",
    "confirmed_scores",
    "density_limits",
    "pool_pairs",
    "quantiles_against",
    "verified_classes",
    "with_reference",
    "rescore_label_free",
    "say_passed_once",
    "score_quantiles",
    "score_reference",
    "with_confirmed",
    "with_quantiles",
]
