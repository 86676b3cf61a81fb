"""VaLID outside Python: a fitted model as one ONNX graph, and a verifier that runs it.

:func:`to_onnx` writes everything :class:`~valid_sklearn.FrameVerifier` does to one frame
(each camera's best same-class match, the features, the verifier, the class thresholds, the
final score) as one graph of standard operators (``ai.onnx``, and ``ai.onnx.ml``'s
``TreeEnsemble`` for the trees) that any ONNX runtime runs: onnxruntime from C++ in a
perception stack, or :class:`OnnxFrameVerifier` here. Needs the ``onnx`` extra
(``pip install valid-sklearn[onnx]``).

The graph's inputs, outputs and metadata are in the user guide ("Deploying VaLID").
"""

from __future__ import annotations

from ._graph import ML_OPSET, OPSET, exportable, graph_inputs
from ._runtime import FORMAT, OnnxFrameVerifier, read_metadata

__all__ = ["FORMAT", "ML_OPSET", "OPSET", "OnnxFrameVerifier", "read_metadata", "to_onnx"]

#: The LiDAR-side columns of the graph's ``lidar_3d`` input, in order.
LIDAR_3D_COLUMNS = ("h", "w", "l", "x", "y", "z", "ry")


def _prepared(model):
    """The :class:`~valid_sklearn._prepared.PreparedModel`, summary, threshold and (for a
    label-free model with its reference) lookups of a FrameVerifier, a SavedModel or a
    fitted pipeline."""
    from .._prepared import PreparedModel
    from ..frame_reader import NEEDS_REFERENCE, FrameReader, saved_pipeline, saved_reference
    from ..persistence import SavedModel
    from ._label_free import tables

    summary, threshold, reference = {}, None, None
    if isinstance(model, SavedModel):
        kept = {k: v for k, v in model.features.items() if k != "reference"}  # arrays: below
        summary = {"versions": model.versions, "features": kept}
        reference = saved_reference(model)
        prepared = PreparedModel(saved_pipeline(model)[0])
    elif isinstance(model, FrameReader):
        prepared, threshold, reference = model._export_parts()
    elif getattr(model, "_label_free", False):
        raise ValueError(NEEDS_REFERENCE)
    else:
        prepared = PreparedModel(model)
    lookups = None
    if reference is not None:
        summary["label_free"] = _label_free_summary(reference)
        lookups = tables(reference, [str(c) for c in prepared.features.classes_])
    if prepared.pair_fusion:  # its own graph (._pairs)
        return prepared, summary, threshold, lookups
    if prepared._middle:
        raise TypeError("to_onnx: steps between FeatureBuilder and the verifier; expected "
                        "FeatureBuilder then the verifier")  # fmt: skip
    why = exportable(prepared._final)
    if why is not None:
        raise TypeError(f"to_onnx: {why} has no ONNX form here")
    return prepared, summary, threshold, lookups


def _label_free_summary(parts: dict) -> dict:
    """What a C++ caller of a label-free model's graph needs to know of its reference."""
    reference = parts["reference"]
    return {
        "camera_name": reference["camera_name"],
        "lidar_classes": sorted(reference["lidar"]),
        "camera_classes": sorted(reference["camera"]),
        "verified": [str(c) for c in parts["known"]],
        "guarded": [str(c) for c in parts["guarded"]],
        "boxes_per_frame": dict(reference["boxes_per_frame"]),
        **({"quantile_share": dict(parts["share"])} if "confirmation" in reference else {}),
    }


def _metadata(prepared, summary: dict, threshold: float | None) -> dict:
    from .. import __version__
    from ._pairs import pair_metadata

    if prepared.pair_fusion:
        return {
            "format": FORMAT,
            "valid_sklearn_version": __version__,
            **pair_metadata(prepared, threshold),
            "lidar_3d_columns": list(LIDAR_3D_COLUMNS),
            "inputs": [list(i) for i in graph_inputs(len(prepared.camera_names))],
            "training": summary,
        }
    features, verifier = prepared.features, prepared._final
    fusion = getattr(verifier, "fusion_", verifier.fusion)
    label_free = summary.get("label_free")
    return {
        "format": FORMAT,
        "valid_sklearn_version": __version__,
        "classes": [str(c) for c in features.classes_],
        "class_feature": bool(features.class_feature),
        "cameras": [label_free["camera_name"]] if label_free else list(prepared.camera_names),
        "scores": (
            ("confirmed" if "quantile_share" in label_free else "quantile")
            + " among the reference"
            if label_free
            else "own"
        ),
        "camera_iou_thresholds": [float(t) for t in prepared.thresholds],
        "normalised": bool(prepared.normalised),
        "feature_names": [str(n) for n in features.get_feature_names_out()],
        "lidar_3d_columns": list(LIDAR_3D_COLUMNS),
        "inputs": [list(i) for i in graph_inputs(len(prepared.camera_names))],
        "verifier": type(verifier).__name__,
        "fusion": fusion,
        "final_scores": verifier.final_scores(),
        # how the image model enters p: p_3d**(1 - a) * p_2d**a, kept >= floor * p_2d
        "image_model": {
            "weight": float(getattr(verifier, "weight_2d_", 0.0)),
            "floor": float(getattr(verifier, "floor_2d_", 0.0)),
        },
        "class_thresholds": {}
        if threshold is not None
        else {str(k): float(v) for k, v in verifier.class_thresholds_.items()},
        "threshold": float(verifier.threshold_ if threshold is None else threshold),
        "rejected": verifier.rejected,
        "training": summary,
    }


def to_onnx(model, path=None):
    """A fitted VaLID model as one ONNX graph of a frame's whole verification.

    Parameters
    ----------
    model : FrameVerifier, SavedModel, fitted pipeline or fitted PairFusion
        A pipeline of :func:`~valid_sklearn.make_valid_pipeline` (FeatureBuilder, then
        :class:`~valid_sklearn.HGBVerifier` or the paper's
        :class:`~valid_sklearn.VaLIDVerifier`), the CLOCs-style peer, a model file loaded by
        :meth:`~valid_sklearn.persistence.SavedModel.load`, or a FrameVerifier of either.
    path : str or Path, default=None
        Where to write the graph (atomically); ``None`` only returns it.

    Returns
    -------
    graph : onnx.ModelProto
        Checked by ``onnx.checker.check_model(graph, full_check=True)``. Inputs per frame:
        ``lidar_boxes`` (N, 4) pixels, ``lidar_scores`` (N,), ``lidar_classes`` (N,) int64
        (positions in the ``classes`` metadata; a code past them: a class the model was not
        trained on, matched only with camera boxes of the same code), ``lidar_3d`` (N, 7)
        ``h, w, l, x, y, z, ry`` (NaN where unknown), ``image_size`` (width, height), and
        per camera ``k`` in the ``cameras`` metadata's order ``camera{k}_boxes``,
        ``camera{k}_scores``, ``camera{k}_classes`` (zero rows allowed). Outputs:
        ``p_valid``, ``accepted``, ``score`` (the final score), ``evidence`` (N, cameras, 2:
        matched IoU and score) and ``features`` (the verifier's input).

    Raises
    ------
    TypeError
        For a model that has no graph here (steps between the features and the
        verifier, the MLP's tabular options). The CLOCs-style peer
        (:class:`~valid_sklearn.peers.PairFusion`) has a graph of its own with the same
        inputs and outputs (``evidence`` zeros, ``features`` its pooled logit). A
        label-free model needs its reference (:meth:`SavedModel.with_reference
        <valid_sklearn.persistence.SavedModel.with_reference>`): the graph ranks a frame's
        scores among it.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline
    >>> from valid_sklearn.deploy import to_onnx
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["pointgnn"], data.cameras["fpointnet"]
    >>> train = lidar[lidar["frame"].isin(data.frames[:300])]
    >>> pipe = make_valid_pipeline({"rgb": cam}, data.image_sizes, max_iter=20,
    ...                            ground_truth=data.ground_truth, random_state=0)
    >>> pipe = pipe.fit(train, label_detections(train, data.ground_truth))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "valid.onnx"
    >>> graph = to_onnx(pipe, path)
    >>> [i.name for i in graph.graph.input][:3], [o.name for o in graph.graph.output][:3]
    (['lidar_boxes', 'lidar_scores', 'lidar_classes'], ['p_valid', 'accepted', 'score'])
    >>> onnx_verifier = FrameVerifier.load(path, image_sizes=data.image_sizes)
    >>> frame = data.frames[3000]
    >>> boxes = lidar[lidar["frame"] == frame]
    >>> cams = {"rgb": cam[cam["frame"] == frame]}
    >>> got = onnx_verifier.verify(boxes, cams)
    >>> want = FrameVerifier(pipe).verify(boxes, cams)
    >>> bool((got["accepted"] == want["accepted"]).all())
    True
    >>> float(abs(got["score"] - want["score"]).max()) < 1e-12
    True
    """
    import onnx

    from .._atomic import atomic_file
    from ._graph import build_graph
    from ._pairs import build_pair_graph

    prepared, summary, threshold, lookups = _prepared(model)
    metadata = _metadata(prepared, summary, threshold)
    if prepared.pair_fusion:
        graph = build_pair_graph(prepared, metadata, threshold)
    else:
        graph = build_graph(prepared, metadata, threshold, lookups)
    onnx.checker.check_model(graph, full_check=True)
    if path is not None:
        with atomic_file(path, "wb") as f:
            f.write(graph.SerializeToString())
    return graph
