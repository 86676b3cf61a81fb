"""VaLID late fusion for scikit-learn: verify LiDAR 3D detections with camera 2D detections.

The data flow, one module each: files (:mod:`valid_sklearn.io`) -> box tables
(:mod:`valid_sklearn.tables`) -> features (:class:`FeatureBuilder`) -> verifier
(:class:`VaLIDVerifier`) -> rescored detections (:func:`rescore_detections`) -> evaluation
(:mod:`valid_sklearn.metrics`) -> reports, plots and the ``valid-sklearn`` command line.

The public names load on first use: ``import valid_sklearn`` and the ``evaluate`` command
pay neither for torch and skorch nor for scikit-learn.
"""

import importlib

__version__ = "0.2.0"

#: public name -> the module that defines it
_WHERE = {
    "FeatureBuilder": ".features",
    "KittiAPScorer": ".metrics",
    "VaLIDVerifier": ".verifier",
    "kitti_evaluate": ".metrics",
    "label_detections": ".labels",
    "rescore_detections": ".rescoring",
}

__all__ = [
    "FeatureBuilder",
    "KittiAPScorer",
    "VaLIDVerifier",
    "__version__",
    "kitti_evaluate",
    "label_detections",
    "rescore_detections",
]


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
        globals()[name] = value  # once loaded, a plain attribute
        return value
    raise AttributeError(f"module 'valid_sklearn' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
