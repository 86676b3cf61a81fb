"""Verifiers: whether a LiDAR box is real, from its VaLID feature vector.

- :class:`VaLIDVerifier` -- the paper's 3-layer ReLU MLP (skorch, class weight 1:10);
- :class:`HGBVerifier` -- a gradient-boosted tree ensemble, the pipeline's default;
- :class:`ClassPartsVerifier` -- fitted tree verifiers, one per group of classes, each on its
  own columns (the label-free model's per-class feature set);
- :class:`MatchVerifier` -- a non-learned rule (a camera box matched well enough), a control;
- :class:`OperatingPointMixin` -- what the learned ones share: thresholds for a
  true-positive-loss target and the final score per class, chosen out of fold.

Names load on first use: importing this package pays for neither torch nor scikit-learn.
"""

from .._lazy import lazy_exports

__all__ = [
    "ClassPartsVerifier",
    "HGBVerifier",
    "MatchVerifier",
    "OperatingPointMixin",
    "PAPER_RECIPE",
    "VaLIDVerifier",
    "class_tp_loss_thresholds",
    "mix_2d",
    "tp_loss_threshold",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "ClassPartsVerifier": "._class_parts",
        "HGBVerifier": "._hgb",
        "MatchVerifier": "._match",
        "OperatingPointMixin": "._operating_point",
        "PAPER_RECIPE": ".._defaults",
        "VaLIDVerifier": "._mlp",
        "class_tp_loss_thresholds": "._operating_point",
        "mix_2d": "._operating_point",
        "tp_loss_threshold": "._operating_point",
    },
    globals(),
)
