"""VaLID late fusion for scikit-learn: verify LiDAR 3D detections with camera 2D detections.

The data flow, one room each: files (:mod:`valid_sklearn.io`) -> box tables
(:mod:`valid_sklearn.tables`) -> features (:class:`FeatureBuilder`) -> verifiers
(:mod:`valid_sklearn.verifiers`: :class:`HGBVerifier`, the paper's :class:`VaLIDVerifier`)
-> final scores (:mod:`valid_sklearn.fusion`) -> rescored detections
(:func:`rescore_detections`; one frame at a time at sensor rate, :class:`FrameVerifier`;
on a detector without labels, :func:`load_pretrained`)
-> evaluation (:mod:`valid_sklearn.metrics`) -> reports, plots,
the experiment and the ``valid-sklearn`` command line. :class:`PairFusion`
(:mod:`valid_sklearn.peers`) is the CLOCs-style peer judged in the same harness.

The public names load on first use: ``import valid_sklearn`` and the ``evaluate`` command
pay neither for torch and skorch nor for scikit-learn.
"""

from ._lazy import lazy_exports

__version__ = "0.5.0.dev0"

__all__ = [
    "FeatureBuilder",
    "FrameVerifier",
    "HGBVerifier",
    "KittiAPScorer",
    "PairFusion",
    "VaLIDVerifier",
    "__version__",
    "kitti_evaluate",
    "label_detections",
    "load_pretrained",
    "make_valid_pipeline",
    "rescore_detections",
]

__getattr__, __dir__ = lazy_exports(
    __name__,
    {
        "FeatureBuilder": ".features",
        "FrameVerifier": ".frame_verifier",
        "HGBVerifier": ".verifiers",
        "KittiAPScorer": ".metrics",
        "PairFusion": ".peers",
        "VaLIDVerifier": ".verifiers",
        "kitti_evaluate": ".metrics",
        "label_detections": ".labels",
        "load_pretrained": ".pretrained",
        "make_valid_pipeline": ".pipeline",
        "rescore_detections": ".rescoring",
    },
    globals(),
)
