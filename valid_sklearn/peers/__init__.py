"""Peers: other late-fusion methods in the same harness, to judge VaLID against.

:class:`PairFusion` follows CLOCs (a network over LiDAR-camera box pairs whose output
replaces the LiDAR score); :func:`pair_features` and :func:`pair_fusion_weights` are its
inputs and training weights. ``PairFusion`` loads torch on first use.
"""

from .._lazy import lazy_exports

__all__ = ["MAX_DISTANCE", "SENTINEL", "PairFusion", "pair_features", "pair_fusion_weights"]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "MAX_DISTANCE": "._pair_features",
        "SENTINEL": "._pair_features",
        "PairFusion": "._clocs",
        "pair_features": "._pair_features",
        "pair_fusion_weights": "._pair_features",
    },
    globals(),
)
