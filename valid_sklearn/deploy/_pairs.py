"""The CLOCs-style peer as one ONNX graph: every pair of a LiDAR box and an overlapping
camera box of its class (:func:`~valid_sklearn.peers.pair_features`), the pair network in
single precision with each unit's inputs summed in the order
:func:`~valid_sklearn.verifiers._nn.exact_forward` sums them (the same bits), max-pooled per
LiDAR box, and its sigmoid, which replaces the LiDAR score."""

from __future__ import annotations

import numpy as np

from ..peers._pair_features import MAX_DISTANCE, SENTINEL
from ._builder import _Builder

__all__ = ["build_pair_graph", "pair_metadata"]

_FLOAT = 1  # onnx TensorProto.FLOAT
_DOUBLE = 11


def pair_metadata(prepared, threshold: float | None) -> dict:
    """The graph's metadata fields that differ from a VaLID pipeline's."""
    est = prepared.estimator
    return {
        "classes": [str(c) for c in est.class_names_],
        "class_feature": True,  # a LiDAR box of another class is refused, as PairFusion does
        "cameras": list(prepared.camera_names),
        "scores": "own",
        "camera_iou_thresholds": [0.0 for _ in prepared.camera_names],  # pairs: IoU > 0
        "normalised": False,
        "feature_names": ["pair_logit"],
        "verifier": type(est).__name__,
        "fusion": "pair network",
        "final_scores": {"": "the pair network's score replaces the LiDAR score"},
        "image_model": {"weight": 0.0, "floor": 0.0},
        "class_thresholds": {},
        "threshold": float(est.threshold_ if threshold is None else threshold),
        "rejected": est.rejected,
        "evidence": False,
    }


def _per_pair(g: _Builder, x: str, shape: str) -> str:
    """A per-box (n, w) or per-camera-box (1, m, w) tensor broadcast to (n, m, w)."""
    return g.op("Expand", x, shape)


def _network(g: _Builder, h: str, layers) -> str:
    """The pair network on (n, m, inputs) float32 rows: each unit's products (one rounding
    each) summed in the order of the inputs (one rounding a step), then its bias, as
    ``exact_forward``; -> (n, m) logits."""
    for k, (weight_t, bias) in enumerate(layers):
        terms = g.op("Mul", g.unsqueeze(h, 3), g.const(weight_t, np.float32))  # (n, m, I, O)
        parts = g.split(terms, weight_t.shape[0], axis=2) if weight_t.shape[0] > 1 else [terms]
        total = parts[0]
        for part in parts[1:]:
            total = g.op("Add", total, part)
        h = g.op("Add", g.op("Squeeze", total, g.const([2], np.int64)),
                 g.const(bias, np.float32))  # fmt: skip
        if k < len(layers) - 1:
            h = g.op("Relu", h)
    return g.op("Squeeze", h, g.const([2], np.int64))


def build_pair_graph(prepared, metadata: dict, threshold: float | None = None):
    """The ONNX model of a :class:`~valid_sklearn._prepared.PreparedModel` of a fitted
    :class:`~valid_sklearn.peers.PairFusion` (inputs and outputs as a VaLID graph's;
    ``evidence`` zeros, ``features`` the pooled logit)."""
    from ..verifiers._nn import plain_layers
    from ._graph import _iou, graph_model

    est = prepared.estimator
    n_classes, n_cameras = len(est.class_names_), len(prepared.camera_names)
    g = _Builder()
    box, code, score = "lidar_boxes", "lidar_classes", "lidar_scores"
    _, _, _, x, _, z, _ = g.split("lidar_3d", 7, axis=1)  # (n, 1) each
    dist = g.op("Sqrt", g.op("Add", g.op("Mul", x, x), g.op("Mul", z, z)))
    dist = g.op("Div", g.where(g.op("IsNaN", dist), g.const(0.0), dist), g.const(MAX_DISTANCE))
    standard = g.op("Div", g.op("Sub", g.unsqueeze(score, 1), g.const(float(est.score_mean_))),
                    g.const(float(est.score_scale_)))  # fmt: skip
    column = g.unsqueeze(code, 1)
    one_hot = g.op("Cast", g.op("Equal", column, g.const([np.arange(n_classes)], np.int64)),
                   to=_DOUBLE)  # fmt: skip
    rows, masks = [], []
    for k in range(n_cameras):
        cbox, cscore, ccode = f"camera{k}_boxes", f"camera{k}_scores", f"camera{k}_classes"
        iou = _iou(g, box, cbox)  # (n, m)
        same = g.op("Equal", column, g.unsqueeze(ccode, 0))
        masks.append(g.op("And", same, g.op("Greater", iou, g.const(0.0))))
        iou = g.unsqueeze(iou, 2)  # (n, m, 1)
        nm = g.dims(iou, 2)
        shape = lambda w, nm=nm: g.op("Concat", nm, g.const([w], np.int64), axis=0)  # noqa: E731
        camera = np.zeros((1, 1, n_cameras))
        camera[0, 0, k] = 1.0
        rows.append(g.op("Concat", iou,
                         _per_pair(g, g.unsqueeze(standard, 1), shape(1)),
                         _per_pair(g, g.unsqueeze(g.unsqueeze(cscore, 0), 2), shape(1)),
                         _per_pair(g, g.unsqueeze(dist, 1), shape(1)),
                         _per_pair(g, g.const(camera), shape(n_cameras)),
                         _per_pair(g, g.unsqueeze(one_hot, 1), shape(n_classes)),
                         axis=2))  # fmt: skip
    # CLOCs' row of a box no camera box overlaps: its pairs' place, its own logit
    n1 = g.dims(box)
    fill = lambda v, w: g.op("Expand", g.const([[v] * w]),  # noqa: E731
                             g.op("Concat", n1, g.const([w], np.int64), axis=0))  # fmt: skip
    alone = g.op("Concat", fill(SENTINEL, 1), standard, fill(SENTINEL, 1), dist,
                 *([fill(0.0, n_cameras)] if n_cameras else []), one_hot, axis=1)  # fmt: skip
    rows.append(g.unsqueeze(alone, 1))
    pairs = g.op("Cast", g.op("Concat", *rows, axis=1), to=_FLOAT)  # (n, m + 1, features)
    logit = _network(g, pairs, plain_layers(est.net_.module_.layers))  # (n, m + 1)
    none = fill(0.0, 1)
    paired = g.op("Cast", g.op("Concat", *masks, g.op("Cast", none, to=9), axis=1), to=_DOUBLE)
    any_pair = g.op("Greater", g.op("ReduceMax", paired, g.const([1], np.int64), keepdims=1),
                    g.const(0.0))  # fmt: skip
    valid = g.op("Concat", *masks, g.op("Not", any_pair), axis=1)
    masked = g.where(valid, logit, g.const(-np.inf, np.float32))
    pooled = g.op("Cast", g.op("ReduceMax", masked, g.const([1], np.int64), keepdims=0),
                  to=_DOUBLE)  # fmt: skip
    # PairFusion.new_score: 1 / (1 + exp(-logit)), as written
    p = g.op("Div", g.const(1.0), g.op("Add", g.const(1.0), g.op("Exp", g.op("Neg", pooled))),
             out="p_valid")  # fmt: skip
    cut = float(est.threshold_ if threshold is None else threshold)
    g.op("GreaterOrEqual", p, g.const(cut), out="accepted")
    g.op("Identity", p, out="score")
    evidence = g.op("Concat", n1, g.const([n_cameras, 2], np.int64), axis=0)
    g.op("Expand", g.const(np.zeros((1, 1, 2))), evidence, out="evidence")
    g.op("Unsqueeze", pooled, g.const([1], np.int64), out="features")
    return graph_model(g, "valid_sklearn_pairs", "The CLOCs-style peer: a LiDAR box rescored "
                       "from its pairs with camera boxes", n_cameras, 1, metadata)  # fmt: skip
