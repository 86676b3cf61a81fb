"""VaLID late fusion for scikit-learn: verify LiDAR 3D detections with camera 2D detections.

The data flow, one module each: files (:mod:`valid_sklearn.io`) -> box tables
(:mod:`valid_sklearn.tables`) -> features (:class:`FeatureBuilder`) -> verifier
(:class:`VaLIDVerifier`) -> rescored detections (:func:`rescore_detections`) -> evaluation
(:mod:`valid_sklearn.metrics`) -> reports, plots and the ``valid-sklearn`` command line.
"""

__version__ = "0.1.0"

from .features import FeatureBuilder
from .labels import label_detections
from .metrics import KittiAPScorer, kitti_evaluate
from .rescoring import rescore_detections
from .verifier import VaLIDVerifier

__all__ = [
    "FeatureBuilder",
    "KittiAPScorer",
    "VaLIDVerifier",
    "__version__",
    "kitti_evaluate",
    "label_detections",
    "rescore_detections",
]
