"""A tree ensemble read from a model file, checked array by array before it predicts.

scikit-learn's compiled predictor trusts its node arrays: a child index past the end, a
feature index beyond the row, a categorical bitset index out of range read memory they do
not own, and a child pointing back at its parent loops forever. So every tree of a loaded
:class:`~sklearn.ensemble.HistGradientBoostingClassifier` is checked first, the way the
grower writes it (``_fill_predictor_arrays``: nodes in depth-first order, so every child
comes after its parent): indices in range, children after their parent, finite values, no
categorical split (VaLID's features are numbers), one tree per iteration, the loss and
preprocessing VaLID fits with, as many iterations as ``max_iter``.

:class:`FlatTrees` is the same ensemble laid out once as flat numpy arrays, for a handful of
rows: scikit-learn's predictor validates its input and calls every tree on its own, which
costs far more than the arithmetic for the five boxes of a frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FlatTrees", "check_tree_model"]


def check_tree_model(
    model, n_features: int, n_trees: int, where: str, part: str = "model"
) -> None:
    """Refuse, naming the field, a fitted ensemble VaLID could not have written."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    from .._sklearn_compat import hgb_parts

    parts = hgb_parts()
    HalfBinomialLoss, _BinMapper = parts.HalfBinomialLoss, parts.BinMapper
    PREDICTOR_RECORD_DTYPE, TreePredictor = parts.PREDICTOR_RECORD_DTYPE, parts.TreePredictor

    at = f"{where}, field '{part}'"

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


class FlatTrees:
    """Fitted binary :class:`~sklearn.ensemble.HistGradientBoostingClassifier` ensembles'
    trees as one set of node arrays, walked level by level for every row and tree at once.

    The result equals each estimator's ``predict_proba(X)[:, 1]`` bit for bit: the same
    comparisons (``x <= threshold`` goes left, NaN follows ``missing_go_to_left``), the leaf
    values added to the baseline tree after tree in the estimator's order, and the same
    ``expit``. A leaf points at itself, so the walk takes a fixed number of steps (the
    deepest leaf's depth) with no test of which rows are done. Numeric splits only (what
    :func:`check_tree_model` lets through). Several ensembles on the same rows (a verifier's
    3D and image models) take one walk: a frame's few rows cost the walk's steps, not its
    trees.

    Parameters
    ----------
    *models : fitted HistGradientBoostingClassifier
        One tree per iteration (two classes), no categorical split; at least one.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.ensemble import HistGradientBoostingClassifier
    >>> from valid_sklearn.verifiers._trees import FlatTrees
    >>> rng = np.random.RandomState(0)
    >>> X = rng.normal(size=(300, 4))
    >>> model = HistGradientBoostingClassifier(max_iter=20).fit(X, X[:, 0] > 0)
    >>> bool((FlatTrees(model).predict_p(X[:7]) == model.predict_proba(X[:7])[:, 1]).all())
    True
    >>> other = HistGradientBoostingClassifier(max_iter=5).fit(X, X[:, 1] > 0)
    >>> FlatTrees(model, other).predict_p(X[:7]).shape
    (7, 2)
    """

    def __init__(self, *models):
        if not models:
            raise TypeError("FlatTrees: expected at least one fitted ensemble")
        counts = [len(m._predictors) for m in models]
        trees = [iteration[0] for m in models for iteration in m._predictors]
        nodes = np.concatenate([t.nodes for t in trees])
        sizes = np.array([len(t.nodes) for t in trees], dtype=np.intp)
        roots = np.cumsum(sizes) - sizes
        base = np.repeat(roots, sizes)
        leaf = nodes["is_leaf"].astype(bool)
        own = np.arange(len(nodes), dtype=np.intp)
        # a node's id is doubled, each of its fields held twice: ``children[node + right]``
        # is the (doubled) id of its left (``right`` 0) or right child, with no product a step
        children = np.column_stack(
            [
                np.where(leaf, own, nodes["left"].astype(np.intp) + base),
                np.where(leaf, own, nodes["right"].astype(np.intp) + base),
            ]
        ).ravel()
        self.roots, self.children = 2 * roots, 2 * children
        twice = lambda v: np.repeat(v, 2)  # noqa: E731
        self.feature = twice(np.where(leaf, 0, nodes["feature_idx"]).astype(np.intp))
        self.threshold = twice(nodes["num_threshold"].astype(np.float64))
        self.missing_left = twice(nodes["missing_go_to_left"].astype(bool))
        self.value = twice(nodes["value"].astype(np.float64))
        self.depth = int(nodes["depth"][leaf].max()) if leaf.any() else 0
        self.baselines = np.array(
            [np.asarray(m._baseline_prediction, dtype=np.float64).ravel()[0] for m in models]
        )
        self.bounds = np.cumsum([0, *counts])  # model k's trees: bounds[k]:bounds[k + 1]

    def raw(self, X: np.ndarray) -> np.ndarray:
        """The summed leaf values (log-odds) of every row of ``X`` (float64, C order): (n,)
        for one ensemble, (n, k) for k."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        n, width = X.shape
        node = np.broadcast_to(self.roots, (n, len(self.roots))).copy()
        flat, row_start = X.ravel(), (np.arange(n) * width)[:, None]
        missing = bool(np.isnan(flat).any())
        for _ in range(self.depth):
            x = flat[row_start + self.feature[node]]
            right = x > self.threshold[node]  # for numbers, not (x <= threshold)
            if missing:
                right = np.where(np.isnan(x), ~self.missing_left[node], right)
            node = self.children[node + right]
        values = self.value[node]
        out = np.empty((n, len(self.baselines)))
        for k, (start, stop) in enumerate(zip(self.bounds[:-1], self.bounds[1:])):
            # the estimator adds tree after tree to the baseline: a running sum, in order
            terms = np.empty((n, stop - start + 1))
            terms[:, 0] = self.baselines[k]
            terms[:, 1:] = values[:, start:stop]
            out[:, k] = np.cumsum(terms, axis=1)[:, -1]
        return out[:, 0] if len(self.baselines) == 1 else out

    def predict_p(self, X: np.ndarray) -> np.ndarray:
        """``predict_proba(X)[:, 1]`` of each ensemble: (n,) for one, (n, k) for k."""
        from scipy.special import expit

        return expit(self.raw(X))
