"""Trees of their own for each class: a verifier whose classes read fitted ensembles on
columns of their own (the label-free model's per-class feature set)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier

from ._hgb import HGBVerifier
from ._trees import check_tree_model

__all__ = ["ClassPartsVerifier"]


class ClassPartsVerifier(HGBVerifier):
    """An :class:`HGBVerifier` whose classes each walk the trees of a verifier of their own,
    on that verifier's columns of the feature vector.

    Built from fitted verifiers (:meth:`from_parts`), not fitted itself: each part was fitted
    and raced on its own features, and keeps for its classes its trees, threshold and final
    score. A row is routed by its class's one-hot column (a row of no part's class: the
    first part). :func:`~valid_sklearn.fit_label_free` builds one where the held-out races
    choose another feature set for some classes than for others.

    Attributes
    ----------
    part_models_ : list of HistGradientBoostingClassifier
    part_columns_ : list of list of int
        The feature-vector columns each part reads, in its order.
    part_classes_ : list of list of str
        The classes each part verifies.
    class_columns_ : dict of str to int
        Every part class's one-hot column.
    threshold_, class_thresholds_, fusion_, fusion_b_, fusion_gamma_
        Each class's from its part (``threshold_``: the first part's).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn import HGBVerifier
    >>> from valid_sklearn.verifiers import ClassPartsVerifier
    >>> rng = np.random.RandomState(0)
    >>> is_a = rng.rand(400) < 0.5
    >>> X = np.column_stack([rng.normal(size=(400, 2)), is_a, ~is_a])  # two one-hot columns
    >>> y = (X[:, 0] > 0).astype(int)
    >>> a = HGBVerifier(random_state=0).fit(X[:, [0, 2, 3]], y)  # A's trees: not column 1
    >>> b = HGBVerifier(random_state=0).fit(X, y)
    >>> both = ClassPartsVerifier.from_parts(
    ...     [(["A"], [0, 2, 3], a), (["B"], [0, 1, 2, 3], b)], {"A": 2, "B": 3}, n_features=4)
    >>> p = both.predict_proba(X)
    >>> bool(np.array_equal(p[is_a], a.predict_proba(X[is_a][:, [0, 2, 3]])))
    True
    >>> bool(np.array_equal(p[~is_a], b.predict_proba(X[~is_a])))
    True
    """

    _KIND = "hgb_parts"
    _SAVED_FITTED = ("part_columns_", "part_classes_", "class_columns_")
    _SAVED_PARTS = ("models",)
    _OPTIONAL_PARTS = ()
    _SAVED_OPTIONAL = ()
    _SAVED_NONZERO = ()
    _IMAGE_MODEL = False

    @classmethod
    def from_parts(
        cls,
        parts: Sequence[tuple[Sequence[str], Sequence[int], HGBVerifier]],
        class_columns: dict[str, int],
        n_features: int,
    ) -> ClassPartsVerifier:
        """The fitted verifier of ``parts``: ``(classes, columns, fitted HGBVerifier)``, each
        fitted on those columns; ``class_columns``: each class's one-hot column."""
        if not parts:
            raise ValueError("ClassPartsVerifier.from_parts: expected one part or more")
        first = parts[0][2]
        self = cls(**first.get_params())
        fusions = {getattr(v, "fusion_", v.fusion) for _, _, v in parts}
        rejected = {v.rejected for _, _, v in parts}
        if len(fusions) > 1 or len(rejected) > 1:
            raise ValueError(
                f"ClassPartsVerifier.from_parts: the parts' final scores differ in kind "
                f"(fusion {sorted(fusions)}, rejected {sorted(rejected)}); expected one of each"
            )
        image = [k for k, (_, _, v) in enumerate(parts) if v.weight_2d_ > 0 or v.floor_2d_ > 0]
        if image:
            raise ValueError(
                f"ClassPartsVerifier.from_parts: part {image[0]} weighs an image model in; "
                "expected parts of the 3D model alone"
            )
        named = [c for classes, _, _ in parts for c in classes]
        if len(set(named)) != len(named) or set(named) - set(class_columns):
            raise ValueError(
                f"ClassPartsVerifier.from_parts: classes {named}; expected each once, each with "
                f"a one-hot column (given for {sorted(class_columns)})"
            )
        for k, (_, columns, v) in enumerate(parts):
            if len(columns) != v.n_features_in_ or not all(0 <= c < n_features for c in columns):
                raise ValueError(
                    f"ClassPartsVerifier.from_parts: part {k} reads columns {list(columns)}; "
                    f"expected {v.n_features_in_} of the {n_features}"
                )
        self.classes_ = first.classes_
        self.n_features_in_ = int(n_features)
        self.fusion_ = fusions.pop()
        self.threshold_ = float(first.threshold_)
        self.class_thresholds_, self.fusion_b_, self.fusion_gamma_ = {}, {}, {}
        for name in ("fusion_b_", "fusion_gamma_"):  # the classes not raced: the first's
            if "" in getattr(first, name):
                getattr(self, name)[""] = getattr(first, name)[""]
        for classes, _, v in parts:
            for c in classes:
                for name in ("class_thresholds_", "fusion_b_", "fusion_gamma_"):
                    if c in getattr(v, name):
                        getattr(self, name)[c] = getattr(v, name)[c]
        self.part_models_ = [v.model_ for _, _, v in parts]
        self.part_columns_ = [[int(c) for c in columns] for _, columns, _ in parts]
        self.part_classes_ = [[str(c) for c in classes] for classes, _, _ in parts]
        self.class_columns_ = {str(c): int(class_columns[c]) for c in named}
        self.model_ = self.part_models_[0]
        self.model_2d_, self.weight_2d_, self.floor_2d_ = None, 0.0, 0.0
        self.n_iter_ = int(self.model_.n_iter_)
        return self

    def fit(self, X, y, **fit_params):
        """Refused: the parts are fitted (and raced) on their own features.

        Raises
        ------
        TypeError
        """
        raise TypeError(
            "ClassPartsVerifier is built from fitted verifiers (ClassPartsVerifier.from_parts),"
            " each fitted on its own columns; fit the parts instead"
        )

    def row_parts(self, X: np.ndarray) -> np.ndarray:
        """The part of every row of ``X``, by its class's one-hot column."""
        part = np.zeros(len(X), dtype=np.intp)
        for k, classes in enumerate(self.part_classes_):
            for c in classes:
                part[X[:, self.class_columns_[c]] == 1] = k
        return part

    def _predict_p(self, X: np.ndarray) -> np.ndarray:
        part = self.row_parts(X)
        p = np.empty(len(X))
        for k, (model, columns) in enumerate(zip(self.part_models_, self.part_columns_)):
            rows = np.flatnonzero(part == k)
            if len(rows):
                p[rows] = self._model_p(model, X[np.ix_(rows, columns)])
        return p

    def _saved_parts(self) -> dict:
        return {"models": list(self.part_models_)}

    def _restore(self, fitted: dict, arrays: dict, where: str, n_features: int) -> None:
        at = f"{where} fitted, field"
        columns, classes, one_hot = (
            fitted["part_columns_"],
            fitted["part_classes_"],
            fitted["class_columns_"],
        )
        models = arrays["models"]
        if not isinstance(models, list) or not models:
            raise ValueError(f"{where}, field 'models': expected a list of one fitted ensemble "
                             "or more")  # fmt: skip
        if (
            not isinstance(columns, list)
            or len(columns) != len(models)
            or not all(
                isinstance(c, list)
                and c
                and all(isinstance(i, int) and 0 <= i < n_features for i in c)
                for c in columns
            )
        ):
            raise ValueError(
                f"{at} 'part_columns_': expected {len(models)} lists of column numbers below "
                f"{n_features}"
            )
        if (
            not isinstance(classes, list)
            or len(classes) != len(models)
            or not all(isinstance(c, list) and all(isinstance(x, str) for x in c) for c in classes)
        ):
            raise ValueError(f"{at} 'part_classes_': expected {len(models)} lists of class names")
        named = [c for part in classes for c in part]
        if (
            not isinstance(one_hot, dict)
            or sorted(one_hot) != sorted(named)
            or len(set(named)) != len(named)
            or not all(isinstance(i, int) and 0 <= i < n_features for i in one_hot.values())
        ):
            raise ValueError(
                f"{at} 'class_columns_': expected one column below {n_features} for each "
                f"class of the parts ({named}), each class in one part"
            )
        for k, (model, cols) in enumerate(zip(models, columns)):
            field = f"models[{k}]"
            if not isinstance(model, HistGradientBoostingClassifier) or getattr(
                model, "n_features_in_", None
            ) != len(cols):
                raise ValueError(
                    f"{where}, field '{field}': expected a fitted "
                    f"HistGradientBoostingClassifier on {len(cols)} features"
                )
            check_tree_model(model, len(cols), int(self.max_iter), where, field)
        self.part_models_, self.part_columns_, self.part_classes_ = models, columns, classes
        self.class_columns_ = dict(one_hot)
        self.model_, self.model_2d_ = models[0], None
        self.n_iter_ = int(self.model_.n_iter_)
