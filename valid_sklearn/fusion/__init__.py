"""Verifier probability + LiDAR score -> the final score of every box.

:mod:`._rules` holds the rules (``fuse_scores``: blend, product, power, LiDAR score; what
becomes of rejected boxes); :mod:`._race` chooses the blend per class by KITTI AP on
out-of-fold frames. Free of torch and scikit-learn.
"""

from ._race import (
    ADMISSIONS,
    BLEND_GRID,
    HARM_FLOOR,
    HARM_SHARE,
    RACE_SIGMAS,
    RACE_TOLERANCE,
    choose_blends,
    race_blends,
    race_choice,
    race_choice_across,
)
from ._rules import (
    FUSIONS,
    GAMMA_GRID,
    REJECTED,
    choose_gamma,
    class_values,
    describe_blend,
    fuse_scores,
    label_ap,
    row_gammas,
)

__all__ = [
    "BLEND_GRID",
    "FUSIONS",
    "GAMMA_GRID",
    "ADMISSIONS",
    "HARM_FLOOR",
    "HARM_SHARE",
    "RACE_SIGMAS",
    "RACE_TOLERANCE",
    "REJECTED",
    "choose_blends",
    "choose_gamma",
    "class_values",
    "describe_blend",
    "fuse_scores",
    "label_ap",
    "race_blends",
    "race_choice",
    "race_choice_across",
    "row_gammas",
]
