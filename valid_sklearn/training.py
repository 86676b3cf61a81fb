"""Training a model for the ``fit`` command: label the LiDAR boxes, fit, keep what ``verify``
needs (:class:`~valid_sklearn.persistence.SavedModel`)."""

from __future__ import annotations

from .labels import label_detections
from .persistence import SavedModel
from .pipeline import make_valid_pipeline

__all__ = ["fit_model"]


def fit_model(
    lidar,
    cameras,
    ground_truth,
    image_sizes,
    iou_threshold=0.5,
    method: str = "valid",
    **pipeline_params,
) -> SavedModel:
    """Label the LiDAR boxes, train the pipeline and keep what ``verify`` needs.

    Parameters
    ----------
    lidar : DataFrame
        LiDAR box table of the training frames.
    cameras : dict of str to DataFrame
        Camera tables, in feature-block order (``{}``: the no-camera control).
    ground_truth : DataFrame
        KITTI labels of the same frames.
    image_sizes : DataFrame or dict
        See :class:`~valid_sklearn.FeatureBuilder`.
    iou_threshold : float or dict, default=0.5
        The camera-matching 2D IoU of :class:`~valid_sklearn.FeatureBuilder`.
    method : {'valid', 'clocs'}, default='valid'
        ``'clocs'`` trains :class:`~valid_sklearn.peers.PairFusion` (CLOCs-style,
        with its ignore band as sample weights) instead of the VaLID pipeline.
    **pipeline_params
        :func:`~valid_sklearn.pipeline.make_valid_pipeline` (and so the verifier's)
        parameters, or :class:`~valid_sklearn.peers.PairFusion`'s. The verifier gets
        ``ground_truth`` too: it chooses the final score of every class by KITTI AP.

    Returns
    -------
    model : SavedModel
        See :class:`~valid_sklearn.persistence.SavedModel` for an example.
    """
    y = label_detections(lidar, ground_truth)
    if method == "clocs":
        from .peers import PairFusion, pair_fusion_weights

        fusion = PairFusion(dict(cameras), **pipeline_params)
        w = pair_fusion_weights(lidar, ground_truth)
        return SavedModel.from_pipeline(fusion.fit(lidar, y, sample_weight=w))
    if method != "valid":
        raise ValueError(f"method must be 'valid' or 'clocs'; got {method!r}")
    pipe = make_valid_pipeline(
        cameras,
        image_sizes,
        iou_threshold=iou_threshold,
        ground_truth=ground_truth,
        **pipeline_params,
    )
    return SavedModel.from_pipeline(pipe.fit(lidar, y))
