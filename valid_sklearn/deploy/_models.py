"""The verifier's part of the graph: the trees (``ai.onnx.ml``'s ``TreeEnsemble``) or the
paper's MLP, each to the bits of its Python ``_predict_p`` (see :mod:`._graph`)."""

from __future__ import annotations

import numpy as np

from ._builder import _Builder

#: How far the runtime's value of a feature may lie from numpy's: onnxruntime's ``sin`` and
#: ``cos`` are within 7e-16 of the C library's for angles within 50 rad, its
#: ``sqrt(x*x + z*z)`` within one unit in the last place of ``hypot``; (absolute, relative).
_FEATURE_SLACK = {"lidar_range": (0.0, 4 * np.finfo(float).eps), "lidar_sin_ry": (2e-15, 0.0),
                  "lidar_cos_ry": (2e-15, 0.0)}  # fmt: skip


def _split_slack(feature_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per feature, the (absolute, relative) room a split threshold is widened by."""
    slack = np.array([_FEATURE_SLACK.get(n, (0.0, 0.0)) for n in feature_names])
    return slack[:, 0], slack[:, 1]


def _trees(g: _Builder, X: str, models, slack) -> str:
    """The ``p`` of HistGradientBoostingClassifiers: (n, k), one column per ``(model,
    columns)`` of ``models`` (``columns``: the columns of ``X`` the model reads, in its order;
    ``None``: all), each model a ``TreeEnsemble`` of one target (onnxruntime's fast path: one
    walk with a target per model took 1.1-1.25x the time of two), one logistic for all.

    Each model's sum starts with a lone leaf of its baseline, then adds its trees in order:
    the runtime's running sum is ``FlatTrees.raw``'s, ``((0 + baseline) + tree 1) + ...``.
    A bin edge is often a training value itself (a weighted quantile), so a box whose
    feature equals it goes left in Python; where the runtime computes the feature a few
    units in the last place off (``slack``), the edge is raised by that much, so the box
    goes left here too. A box goes the other way only if its value lies within the slack
    above an edge.
    """
    width = len(slack[0])

    def padded():
        # a frame without LiDAR boxes walks one row of zeros, cut off after: runtimes that
        # cannot walk trees for no row (onnx's reference evaluator) run such frames too,
        # and the others walk no row more than the frame's
        n = g.dims(X)
        pad = g.op("Slice", g.const(np.zeros((1, width))), n, g.const([1], np.int64))
        return g.op("Concat", X, pad, axis=0), n

    rows, n = g.once(("padded", X), padded)
    raws = [_ensemble(g, rows, model, columns, slack) for model, columns in models]
    raw = raws[0] if len(raws) == 1 else g.op("Concat", *raws, axis=1)
    return _sigmoid(g, g.op("Slice", raw, g.const([0], np.int64), n))


def _ensemble(g: _Builder, X: str, model, columns, slack) -> str:
    """One model's summed leaves (log-odds, (n, 1)) as a ``TreeEnsemble``."""
    from onnx import numpy_helper

    feature, split, true_id, true_leaf, false_id, false_leaf, missing, roots, leaves = (
        [] for _ in range(9)
    )

    def lone_leaf(value: float) -> None:
        # a split whose two sides are leaves of the value (onnx's reference evaluator reads
        # a split whose both sides reach one leaf as a leaf numbered as the split)
        roots.append(len(feature))
        feature.append(0), split.append(0.0), missing.append(1)
        true_id.append(len(leaves)), true_leaf.append(1)
        false_id.append(len(leaves) + 1), false_leaf.append(1)
        leaves.extend([value, value])

    column_of = np.arange(len(slack[0])) if columns is None else np.asarray(columns)
    lone_leaf(float(np.asarray(model._baseline_prediction).ravel()[0]))
    for (tree,) in model._predictors:
        nodes = tree.nodes
        is_leaf = nodes["is_leaf"].astype(bool)
        inner, leaf = np.flatnonzero(~is_leaf), np.flatnonzero(is_leaf)
        if not len(inner):
            lone_leaf(float(nodes["value"][0]))
            continue
        # interior nodes and leaves are numbered apart in ai.onnx.ml's TreeEnsemble
        number = np.empty(len(nodes), dtype=np.int64)
        number[inner] = len(feature) + np.arange(len(inner))
        number[leaf] = len(leaves) + np.arange(len(leaf))
        roots.append(int(number[0]))
        left, right = nodes["left"][inner], nodes["right"][inner]
        feature += column_of[nodes["feature_idx"][inner].astype(int)].tolist()
        split += nodes["num_threshold"][inner].astype(float).tolist()
        missing += nodes["missing_go_to_left"][inner].astype(int).tolist()
        true_id += number[left].tolist()
        true_leaf += is_leaf[left].astype(int).tolist()
        false_id += number[right].tolist()
        false_leaf += is_leaf[right].astype(int).tolist()
        leaves += nodes["value"][leaf].astype(float).tolist()
    feature_at = np.asarray(feature, dtype=np.intp)
    split = np.asarray(split, dtype=np.float64)
    split = split + slack[0][feature_at] + slack[1][feature_at] * np.abs(split)
    return g.op(
        "TreeEnsemble",
        X,
        domain="ai.onnx.ml",
        nodes_featureids=feature,
        nodes_splits=numpy_helper.from_array(split),
        nodes_modes=numpy_helper.from_array(np.zeros(len(feature), dtype=np.uint8)),  # x <= t
        nodes_truenodeids=true_id,
        nodes_trueleafs=true_leaf,
        nodes_falsenodeids=false_id,
        nodes_falseleafs=false_leaf,
        nodes_missing_value_tracks_true=missing,
        tree_roots=roots,
        leaf_targetids=[0] * len(leaves),
        leaf_weights=numpy_helper.from_array(np.asarray(leaves, dtype=np.float64)),
        n_targets=1,
        aggregate_function=1,  # sum
        post_transform=0,
    )


def _sigmoid(g: _Builder, z: str) -> str:
    """``1 / (1 + exp(-z))``, scipy's ``expit`` step for step: only the runtime's ``exp`` is
    not the C library's (the same bits on 94% of a million log-odds, within 3.8e-16
    relative). onnxruntime's double ``Sigmoid`` loses relative precision below ``z = -20``
    (8.7e-7 at -23) and gives 0 below about -37, which a final score ``p**b`` magnifies."""
    one = g.once(("one",), lambda: g.const(1.0))
    return g.op("Div", one, g.op("Add", one, g.op("Exp", g.op("Neg", z))))


def _network(g: _Builder, X: str, verifier) -> str:
    """The paper's MLP (a Linear/ReLU stack behind a standardisation) and its sigmoid."""
    from ..verifiers._nn import plain_layers

    h = g.op("Div", g.op("Sub", X, g.const(verifier.mean_)), g.const(verifier.scale_))
    layers = plain_layers(verifier.net_.module_)
    for k, (weight_t, bias) in enumerate(layers):
        if k == len(layers) - 1:  # its one unit's weights a vector: the logits (n,)
            weight_t, bias = weight_t[:, 0], bias[:1]
        h = g.op("Add", g.op("MatMul", h, g.const(weight_t)), g.const(bias))
        if k < len(layers) - 1:
            h = g.op("Relu", h)
    return _sigmoid(g, h)


def exportable(verifier) -> str | None:
    """Why a pipeline's final step cannot be exported, or ``None``."""
    from ..verifiers import HGBVerifier, VaLIDVerifier
    from ..verifiers._nn import plain_layers

    if isinstance(verifier, HGBVerifier):
        return None
    if isinstance(verifier, VaLIDVerifier):
        if getattr(verifier, "quantiles_", None) is not None:
            return "an MLP with quantiles (its rank transform)"
        if plain_layers(verifier.net_.module_) is None:
            return f"module {verifier.module!r} (only the paper's Linear/ReLU network)"
        return None
    return f"a {type(verifier).__name__} (expected HGBVerifier or VaLIDVerifier)"
