"""A fitted VaLID pipeline -> one ONNX graph of everything :class:`FrameVerifier` does to a
frame: the camera matching, the features, the verifier, the class thresholds and the final
score.

The graph computes in double precision with the operators of the default ``ai.onnx`` domain
and ``ai.onnx.ml``'s ``TreeEnsemble`` for the trees, each step the formula of the Python room
it mirrors (:func:`~valid_sklearn.features.feature_matrix`,
:func:`~valid_sklearn.geometry.iou_2d`, the verifier's ``_predict_p``, its ``fuse``), so the
two agree to a few units in the last place: the runtime's ``exp``, ``sin`` and ``pow`` are not
the C library's.
"""

from __future__ import annotations

import json

import numpy as np

from ._builder import _Builder
from ._models import _network, _split_slack, _trees, exportable

__all__ = ["OPSET", "ML_OPSET", "build_graph", "exportable", "graph_inputs", "graph_model"]

#: ``ai.onnx`` opset: onnxruntime runs it since 1.18.
OPSET = 21
#: ``ai.onnx.ml`` opset 5 has ``TreeEnsemble`` with double thresholds and leaf values.
ML_OPSET = 5
#: A class code no LiDAR box has: a label-free model's camera boxes of the classes its
#: reference's camera never wrote.
_NO_CLASS = -(2**40)
#: Camera ``k``'s boxes are keyed by their class code plus ``k`` times this: a LiDAR box's
#: key for each camera sees that camera's boxes of its class alone (codes within +-2**40).
_CAMERA_STRIDE = 2**41
#: The key of the frame's padding row: no box's.
_NO_KEY = -(2**62)


#: (x1, y1, x2, y2) @ _CORNERS_TO_CENTRE = (cx, cy, w, h) in pixels, to the last bit of
#: ``0.5 * (x1 + x2)`` and ``x2 - x1``: halving is exact, and the terms of 0 add nothing, so
#: each column is one rounding of the same exact sum in any order of summation.
_CORNERS_TO_CENTRE = np.array(
    [[0.5, 0.0, -1.0, 0.0], [0.0, 0.5, 0.0, -1.0], [0.5, 0.0, 1.0, 0.0], [0.0, 0.5, 0.0, 1.0]]
)


def _normalised(g: _Builder, box: str, wh: str) -> str:
    """``_feature_arrays._normalised_boxes``: (..., 4) boxes (x1, y1, x2, y2) -> (cx, cy, w,
    h) / (W, H), ``wh`` the vector ``W, H, W, H``."""
    matrix = g.once(("corners",), lambda: g.const(_CORNERS_TO_CENTRE))
    return g.op("Div", g.op("MatMul", box, matrix), wh)


def _sides(g: _Builder, boxes: str, axis: int) -> tuple[str, str, str]:
    """A box tensor's (x1, y1) and (x2, y2) pairs and its areas, ready to broadcast: (n, 1,
    2), (n, 1, 2), (n, 1) at ``axis`` 1; (m, 2), (m, 2), (m,) at ``axis`` 0, which broadcast
    as (1, m, ...)."""

    def make():
        lo, hi = g.split(g.unsqueeze(boxes, 1) if axis == 1 else boxes, (2, 2), axis=-1)
        area = g.op("ReduceProd", g.op("Sub", hi, lo), g.const([-1], np.int64), keepdims=0)
        return lo, hi, area

    return g.once(("sides", boxes, axis), make)


def _iou(g: _Builder, a: str, b: str) -> str:
    """``geometry.iou_2d(a[:, None], b[None])`` of (n, 4) and (m, 4) boxes: (n, m); each
    element the same operations in the same order."""
    a_lo, a_hi, area_a = _sides(g, a, 1)
    b_lo, b_hi, area_b = _sides(g, b, 0)
    zero = g.once(("zero",), lambda: g.const(0.0))
    # (min(x2, x2') - max(x1, x1'), min(y2, y2') - max(y1, y1')), each clipped at 0: their
    # product is w * h where both are positive, else 0 (inputs hold no NaN)
    wh = g.op("Max", g.op("Sub", g.op("Min", a_hi, b_hi), g.op("Max", a_lo, b_lo)), zero)
    inter = g.op("ReduceProd", wh, g.const([2], np.int64), keepdims=0)
    denom = g.op("Sub", g.op("Add", area_a, area_b), inter)
    # a positive denominator is at least the least double, so it divides as it is; where
    # it is not positive the boxes do not overlap and 0 / tiny is the 0 iou_2d gives
    tiny = g.once(("tiny",), lambda: g.const(np.nextafter(0.0, 1.0)))
    return g.op("Div", inter, g.op("Max", denom, tiny))


def _rows_of(g: _Builder, x: str, value: float, width: int) -> str:
    """A (rows of ``x``, ``width``) tensor filled with ``value``."""
    shape = g.op("Concat", g.dims(x), g.const([width], np.int64), axis=0)
    return g.op("Expand", g.const([[value]]), shape)


def _lidar_3d(g: _Builder, iou: str, box_3d: str, absent: str | None = None) -> str:
    """``_feature_arrays._lidar_3d_block``: range, h, w, l, sin and cos of the yaw, crowding
    from the LiDAR boxes' IoUs with each other ``iou`` (among the boxes not ``absent``: a
    label-free model's passed-through boxes are not in its table)."""
    h, w, l_, x, _, z, ry = g.split(box_3d, 7, axis=1)  # (n, 1) each
    rng = g.op("Sqrt", g.op("Add", g.op("Mul", x, x), g.op("Mul", z, z)))
    if absent is None:  # the IoUs (>= 0) times 1 off the diagonal, 0 on it: no Where
        others = g.op("Mul", iou, g.op("Sub", g.const(1.0), g.op("EyeLike", iou)))
    else:
        eye = g.op("Or", g.op("Cast", g.op("EyeLike", iou), to=9), g.unsqueeze(absent, 0))
        others = g.where(eye, g.const(0.0), iou)
    # the diagonal's 0 is the floor, as crowding starts at 0 in the Python room
    crowd = g.op("ReduceMax", others, g.const([1], np.int64), keepdims=1)
    block = g.op("Concat", rng, h, w, l_, g.op("Sin", ry), g.op("Cos", ry), crowd, axis=1)
    return g.where(g.op("IsNaN", block), g.const(0.0), block)  # unknown: 0, as nan_to_num


def _frame_ious(g: _Builder, box: str, cameras: list, lidar_too: bool) -> tuple:
    """Each LiDAR box's IoU with every 2D box of the frame, in one tensor: the LiDAR's own
    boxes first where ``lidar_too`` (the crowding), then each camera's in order and one row
    that matches nothing (the arg max has a column without camera boxes). -> the camera
    boxes (T, 4) and scores (T, 1), their IoUs (n, T) and the LiDAR's own IoUs (n, n) or
    ``None``; each element ``geometry.iou_2d``'s operations in its order."""
    if not cameras:
        return None, None, None, _iou(g, box, box) if lidar_too else None
    pad = g.const(np.zeros((1, 4)))
    boxes = g.op("Concat", *(cbox for cbox, _, _ in cameras), pad, axis=0)
    scores = g.unsqueeze(g.op("Concat", *(s for _, s, _ in cameras), g.const([0.0]), axis=0), 1)
    if not lidar_too:
        return boxes, scores, _iou(g, box, boxes), None
    n = g.dims(box)
    iou = _iou(g, box, g.op("Concat", box, boxes, axis=0))
    axis = g.const([1], np.int64)
    own = g.op("Slice", iou, g.const([0], np.int64), n, axis)
    return boxes, scores, g.op("Slice", iou, n, g.const([2**62], np.int64), axis), own


def _camera_blocks(g, code, cameras, boxes, scores, iou, wh, thresholds, matched_flag: bool):
    """Every camera's features (``_feature_arrays.best_matches`` and its zero-filled block,
    (n, cameras x width)) and evidence (matched IoU, score: (n, cameras, 2)), all cameras
    at once: row ``k`` of the (n, cameras, T) tensors sees camera ``k``'s boxes of the LiDAR
    box's class, by their keys (:data:`_CAMERA_STRIDE`)."""
    count = len(cameras)
    keys = [ccode if k == 0 else g.op("Add", ccode, g.const(k * _CAMERA_STRIDE, np.int64))
            for k, (_, _, ccode) in enumerate(cameras)]  # fmt: skip
    keys = g.op("Concat", *keys, g.const([_NO_KEY], np.int64), axis=0)  # (T,)
    strides = g.const(np.arange(count)[:, None] * _CAMERA_STRIDE, np.int64)
    wanted = g.op("Add", g.op("Unsqueeze", code, g.const([1, 2], np.int64)), strides)  # (n, C, 1)
    same = g.op("Equal", wanted, keys)  # (n, C, T)
    masked = g.where(same, g.unsqueeze(iou, 1), g.const(-1.0))
    # the best IoU among the class's boxes is the best of those >= the threshold when it is
    # one of them; of equal IoUs the first camera box wins, as in best_matches
    best = g.op("ArgMax", masked, axis=2, keepdims=0, select_last_index=0)  # (n, C)
    best_iou = g.op("ReduceMax", masked, g.const([2], np.int64), keepdims=1)  # (n, C, 1)
    cut = g.const(np.asarray(thresholds, dtype=np.float64)[:, None])
    hit = g.op("GreaterOrEqual", best_iou, cut)
    parts = [_normalised(g, g.op("Gather", boxes, best, axis=0), wh),
             g.op("Gather", scores, best, axis=0), best_iou]  # fmt: skip
    if matched_flag:  # 1 where the block is kept, as it is kept only where it matched
        parts.append(g.op("Cast", hit, to=11))
    block = g.where(hit, g.op("Concat", *parts, axis=2), g.const(0.0))  # (n, C, width)
    evidence = g.op("Gather", block, g.const([5, 4], np.int64), axis=2)  # its IoU, score
    # (n, C * width): the row count copied (a 0 in Reshape's shape), so no row is inferred
    flat = g.const([0, count * (7 if matched_flag else 6)], np.int64)
    return g.op("Reshape", block, flat), evidence


def _part_trees(g: _Builder, X: str, code: str, verifier, vocabulary: list[str], slack) -> str:
    """A :class:`~valid_sklearn.verifiers.ClassPartsVerifier`'s ``p``: every part's trees on
    its columns of the feature row, each row given its class's part (any other class the
    first part's, as its ``row_parts``)."""
    models = list(zip(verifier.part_models_, verifier.part_columns_))
    ps = _trees(g, X, models, slack)
    part_of = np.zeros(len(vocabulary) + 1, dtype=np.int64)
    for k, classes in enumerate(verifier.part_classes_):
        part_of[[vocabulary.index(c) for c in classes if c in vocabulary]] = k
    part, p = _per_class(g, code, part_of), g.col(ps, 0)
    for k in range(1, len(models)):
        p = g.where(g.op("Equal", part, g.const(k, np.int64)), g.col(ps, k), p)
    return p


def _class_rules(verifier, vocabulary: list[str], threshold=None) -> dict[str, np.ndarray]:
    """Per class code (the vocabulary's, then one for every other class): the threshold and
    the final score's exponent, as the verifier's ``row_thresholds`` and ``fuse`` read them."""
    from ..fusion._rules import row_gammas
    from ..rescoring import row_thresholds

    names = np.asarray([*vocabulary, "\x00 any other class"], dtype=str)
    fusion = getattr(verifier, "fusion_", verifier.fusion)
    cut = row_thresholds(verifier, names) if threshold is None else np.full(len(names), threshold)
    rules = {"threshold": np.asarray(cut, dtype=np.float64)}
    if fusion == "blend":
        rules["b"] = row_gammas(verifier.fusion_b_, names, 0.0)
        rules["1 - b"] = 1.0 - rules["b"]  # as fuse_scores computes it
    elif fusion == "power":
        rules["gamma"] = row_gammas(verifier.fusion_gamma_, names, verifier._fixed_gamma())
    return rules


def _per_class(g: _Builder, code: str, values: np.ndarray) -> str:
    """``values[code]`` for codes of the vocabulary, the last value for any other code."""
    k = len(values) - 1

    def position():
        # a code past the vocabulary's becomes k, a negative one -1: Gather reads both as
        # the last value (one node for the two comparisons, And and Where it replaces)
        return g.op("Clip", code, g.const(-1, np.int64), g.const(k, np.int64))

    index = g.once(("class position", code, k), position)
    return g.op("Gather", g.const(values, np.asarray(values).dtype), index, axis=0)


def _mixed(g: _Builder, ps: str, a: float, floor: float) -> str:
    """``verifiers.mix_2d`` of the (n, 1) or (n, 2) trees' ``p``: the 3D model's, or with its
    image model ``max(p**(1 - a) * p_2d**a, floor * p_2d)``, the row's two powers
    multiplied and ``1 * p`` and ``floor * p_2d`` compared in one reduction each (a product
    of two, and a 1 times p, are the same bits)."""
    if a > 0:
        powers = g.op("Pow", ps, g.const([1.0 - a, a]))
        p = g.op("ReduceProd", powers, g.const([1], np.int64), keepdims=0)
        if floor > 0:
            p = g.op("Max", p, g.op("Mul", g.const(floor), g.col(ps, 1)))
        return p
    if floor > 0:
        scaled = g.op("Mul", ps, g.const([1.0, floor]))
        return g.op("ReduceMax", scaled, g.const([1], np.int64), keepdims=0)
    return g.col(ps, 0)


def _final_score(
    g: _Builder, verifier, rules, score: str, p: str, accepted: str, out: str | None = "score"
) -> str:
    """The verifier's ``fuse``: its fusion rule, then the rejected boxes' rule."""
    fusion = getattr(verifier, "fusion_", verifier.fusion)
    if fusion == "blend":
        fused = g.op("Mul", g.op("Pow", score, rules["1 - b"]), g.op("Pow", p, rules["b"]))
    elif fusion == "power":
        fused = g.op("Mul", score, g.op("Pow", p, rules["gamma"]))
    elif fusion == "product":
        fused = g.op("Mul", score, p)
    else:  # 'lidar': the score as it is (an Identity where it is named as the output)
        fused = score
    if verifier.rejected == "demote":  # below every accepted box, in their own order
        demoted = g.op("Div", g.const(-1.0), g.op("Add", g.const(1.0), fused))
        fused = g.where(accepted, fused, demoted)
    return fused if out is None else g.name(fused, out)


def graph_inputs(camera_count: int) -> list[tuple[str, str, list]]:
    """``(name, element type, shape)`` of the graph's inputs, in order."""
    inputs = [
        ("lidar_boxes", "double", ["N", 4]),
        ("lidar_scores", "double", ["N"]),
        ("lidar_classes", "int64", ["N"]),
        ("lidar_3d", "double", ["N", 7]),
        ("image_size", "double", [2]),
    ]
    for k in range(camera_count):
        inputs += [
            (f"camera{k}_boxes", "double", [f"M{k}", 4]),
            (f"camera{k}_scores", "double", [f"M{k}"]),
            (f"camera{k}_classes", "int64", [f"M{k}"]),
        ]
    return inputs


def build_graph(prepared, metadata: dict, threshold: float | None = None, label_free=None):
    """The ONNX model of a :class:`~valid_sklearn._prepared.PreparedModel` of a
    FeatureBuilder pipeline ending in an exportable verifier (see :func:`exportable`);
    ``threshold`` replaces the class thresholds (as FrameVerifier's); ``label_free``: the
    lookups of a label-free model (:func:`~valid_sklearn.deploy._label_free.tables`)."""

    from . import _label_free as lf

    features, verifier = prepared.features, prepared._final
    vocabulary = [str(c) for c in features.classes_]
    g = _Builder()
    box, code = "lidar_boxes", "lidar_classes"
    if prepared.normalised:
        wh = g.op("Concat", "image_size", "image_size", axis=0)  # (4,): W, H, W, H
    else:
        wh = g.const([1.0] * 4)
    score, unknown = "lidar_scores", None
    if label_free:
        score = lf.quantiles(g, score, code, label_free["lidar"], _per_class)
        if "confirmation" in label_free:
            score = lf.confirmed(g, score, code, label_free["confirmation"], _per_class)
        unknown = g.op("Not", lf.flag(g, code, label_free["verified"], _per_class))
    blocks = [_normalised(g, box, wh), g.unsqueeze(score, 1)]
    cameras = []
    for k in range(len(prepared.thresholds)):
        ranked = lf.camera(g, k, label_free, _per_class, _NO_CLASS) if label_free else {}
        cameras.append((f"camera{k}_boxes", ranked.get("cscore", f"camera{k}_scores"),
                        ranked.get("ccode", f"camera{k}_classes")))  # fmt: skip
    boxes, scores, iou, own_iou = _frame_ious(g, box, cameras, bool(features.lidar_3d))
    if features.lidar_3d:
        blocks.append(_lidar_3d(g, own_iou, "lidar_3d", unknown))
    if cameras:
        flag = bool(features.matched_flag)
        block, evidence = _camera_blocks(
            g, code, cameras, boxes, scores, iou, wh, prepared.thresholds, flag
        )
        blocks.append(block)
    if features.class_feature:
        arange = g.const([np.arange(len(vocabulary))], np.int64)
        column = g.once(("column", code), lambda: g.unsqueeze(code, 1))
        blocks.append(g.op("Cast", g.op("Equal", column, arange), to=11))
    X = g.op("Concat", *blocks, axis=1, out="features")
    g.same_rows(X, box)
    if hasattr(verifier, "part_models_"):  # each class its part's trees
        slack = _split_slack([str(n) for n in features.get_feature_names_out()])
        p = _part_trees(g, X, code, verifier, vocabulary, slack)
    elif hasattr(verifier, "model_"):  # the trees
        slack = _split_slack([str(n) for n in features.get_feature_names_out()])
        a = float(getattr(verifier, "weight_2d_", 0.0))
        k = float(getattr(verifier, "floor_2d_", 0.0))
        image = a > 0 or k > 0
        models = [(verifier.model_, None)] + ([(verifier.model_2d_, None)] if image else [])
        p = _mixed(g, _trees(g, X, models, slack), a, k)
    else:
        p = _network(g, X, verifier)
    rules = _class_rules(verifier, vocabulary, threshold)
    rules = {name: _per_class(g, code, values) for name, values in rules.items()}
    n_cameras = len(cameras)
    if not label_free:
        p = g.name(p, "p_valid")
        accepted = g.op("GreaterOrEqual", p, rules["threshold"], out="accepted")
        _final_score(g, verifier, rules, score, p, accepted)
    else:  # a class it or its reference lacks, or its guard keeps: the detector's score
        accepted = g.op("GreaterOrEqual", p, rules["threshold"])
        fused = _final_score(g, verifier, rules, score, p, accepted, out=None)
        own = lf.flag(g, code, label_free["own_score"], _per_class)
        g.where(own, "lidar_scores", fused, out="score")
        g.op("Or", accepted, own, out="accepted")
        g.where(unknown, g.const(np.nan), p, out="p_valid")
        if n_cameras:
            column = g.op("Unsqueeze", unknown, g.const([1, 2], np.int64))
            evidence = g.where(column, g.const(0.0), evidence)
    if n_cameras:
        g.name(evidence, "evidence")
    else:
        g.op("Reshape", _rows_of(g, box, 0.0, 0), g.const([-1, 0, 2], np.int64), out="evidence")
    return graph_model(g, "valid_sklearn", "VaLID: a LiDAR box verified by the camera boxes "
                       "of its frame", n_cameras, "F", metadata)  # fmt: skip


def graph_model(g: _Builder, name: str, doc: str, n_cameras: int, width, metadata: dict):
    """The ONNX model of ``g``'s nodes: the inputs of :func:`graph_inputs`, the five outputs
    (``features`` ``width`` wide), readable by onnxruntime >= 1.18, ``metadata`` (JSON where
    not a string) as its properties."""
    from onnx import TensorProto, helper

    types = {"double": TensorProto.DOUBLE, "int64": TensorProto.INT64}
    inputs = [
        helper.make_tensor_value_info(name, types[kind], shape)
        for name, kind, shape in graph_inputs(n_cameras)
    ]
    outputs = [
        helper.make_tensor_value_info("p_valid", TensorProto.DOUBLE, ["N"]),
        helper.make_tensor_value_info("accepted", TensorProto.BOOL, ["N"]),
        helper.make_tensor_value_info("score", TensorProto.DOUBLE, ["N"]),
        helper.make_tensor_value_info("evidence", TensorProto.DOUBLE, ["N", n_cameras, 2]),
        helper.make_tensor_value_info("features", TensorProto.DOUBLE, ["N", width]),
    ]
    graph = helper.make_graph(g.nodes, name, inputs, outputs, g.constants)
    model = helper.make_model(
        graph,
        opset_imports=[
            helper.make_opsetid("", OPSET),
            helper.make_opsetid("ai.onnx.ml", ML_OPSET),
        ],
        producer_name="valid_sklearn",
        doc_string=doc,
    )
    model.ir_version = 10  # what onnxruntime >= 1.18 reads
    helper.set_model_props(model, {k: v if isinstance(v, str) else json.dumps(v)
                                   for k, v in metadata.items()})  # fmt: skip
    return model
