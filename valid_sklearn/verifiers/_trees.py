"""A tree ensemble read from a model file, checked array by array before it predicts.

scikit-learn's compiled predictor trusts its node arrays: a child index past the end, a
feature index beyond the row, a categorical bitset index out of range read memory they do
not own, and a child pointing back at its parent loops forever. So every tree of a loaded
:class:`~sklearn.ensemble.HistGradientBoostingClassifier` is checked first, the way the
grower writes it (``_fill_predictor_arrays``: nodes in depth-first order, so every child
comes after its parent): indices in range, children after their parent, finite values, no
categorical split (VaLID's features are numbers), one tree per iteration, the loss and
preprocessing VaLID fits with, as many iterations as ``max_iter``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_tree_model"]


def check_tree_model(model, n_features: int, n_trees: int, where: str) -> None:
    """Refuse, naming the field, a fitted ensemble VaLID could not have written."""
    from sklearn._loss.loss import HalfBinomialLoss
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.ensemble._hist_gradient_boosting.binning import _BinMapper
    from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE
    from sklearn.ensemble._hist_gradient_boosting.predictor import TreePredictor

    at = f"{where}, field 'model'"

    def fail(field: str, expected: str):
        raise ValueError(f"{at}.{field}: {expected}")

    if type(model) is not HistGradientBoostingClassifier:
        fail("type", f"got {type(model).__name__}; expected HistGradientBoostingClassifier")
    if getattr(model, "n_features_in_", None) != n_features:
        fail("n_features_in_", f"expected {n_features} features")
    if type(getattr(model, "_loss", None)) is not HalfBinomialLoss:
        fail("_loss", "expected the binary log loss VaLID fits with")
    if getattr(model, "_preprocessor", None) is not None:
        fail("_preprocessor", "expected none (VaLID's features are numbers)")
    if getattr(model, "n_trees_per_iteration_", None) != 1:
        fail("n_trees_per_iteration_", "expected one tree per iteration (two classes)")
    if getattr(model, "is_categorical_", None) is not None:
        fail("is_categorical_", "expected no categorical feature")
    mapper = getattr(model, "_bin_mapper", None)
    flags = getattr(mapper, "is_categorical_", None)
    if (
        type(mapper) is not _BinMapper
        or not isinstance(flags, np.ndarray)
        or flags.shape != (n_features,)
        or flags.any()
        or getattr(mapper, "known_categories", None) is not None
    ):
        fail("_bin_mapper", "expected a bin mapper of numeric features")
    baseline = getattr(model, "_baseline_prediction", None)
    if (
        not isinstance(baseline, np.ndarray)
        or baseline.shape != (1, 1)
        or baseline.dtype.kind != "f"
        or not np.isfinite(baseline).all()
    ):
        fail("_baseline_prediction", "expected one finite number")
    trees = getattr(model, "_predictors", None)
    # no early stopping: as many iterations as the verifier's max_iter, each one tree
    if not isinstance(trees, list) or len(trees) != n_trees:
        fail("_predictors", f"expected one list of trees per iteration ({n_trees})")
    for i, iteration in enumerate(trees):
        if not isinstance(iteration, list) or len(iteration) != 1:
            fail(f"_predictors[{i}]", "expected exactly one tree")
        tree = iteration[0]
        if type(tree) is not TreePredictor:
            fail(f"_predictors[{i}][0]", "expected a TreePredictor")
        _check_nodes(tree, n_features, f"_predictors[{i}][0]", fail, PREDICTOR_RECORD_DTYPE)


def _check_nodes(tree, n_features: int, field: str, fail, record_dtype) -> None:
    nodes = getattr(tree, "nodes", None)
    if not isinstance(nodes, np.ndarray) or nodes.dtype != record_dtype or nodes.ndim != 1:
        fail(f"{field}.nodes", "expected the predictor's node records")
    n = len(nodes)
    if n == 0:
        fail(f"{field}.nodes", "expected at least the root")
    for name in ("binned_left_cat_bitsets", "raw_left_cat_bitsets"):
        bits = getattr(tree, name, None)
        if not isinstance(bits, np.ndarray) or bits.dtype != np.uint32 or bits.ndim != 2:
            fail(f"{field}.{name}", "expected a uint32 bitset array")
    leaf = nodes["is_leaf"]
    if not np.isin(leaf, (0, 1)).all() or not np.isin(nodes["missing_go_to_left"], (0, 1)).all():
        fail(f"{field}.nodes", "expected 0 or 1 in is_leaf and missing_go_to_left")
    if nodes["is_categorical"].any():
        fail(f"{field}.nodes", "expected no categorical split")
    inner = np.flatnonzero(leaf == 0)
    own = inner.astype(np.int64)
    left, right = nodes["left"][inner].astype(np.int64), nodes["right"][inner].astype(np.int64)
    # children after their parent and inside the array: every path ends, nothing is read
    # out of bounds
    if ((left <= own) | (right <= own) | (left >= n) | (right >= n)).any():
        fail(
            f"{field}.nodes",
            "expected every child index after its parent and below the node count",
        )
    feature = nodes["feature_idx"][inner]
    if ((feature < 0) | (feature >= n_features)).any():
        fail(f"{field}.nodes", f"expected split features in [0, {n_features})")
    if not np.isfinite(nodes["num_threshold"][inner]).all():
        fail(f"{field}.nodes", "expected finite split thresholds")
    if not np.isfinite(nodes["value"][leaf == 1]).all() or not (leaf == 1).any():
        fail(f"{field}.nodes", "expected finite leaf values")
