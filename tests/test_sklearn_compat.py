"""scikit-learn's private names, one test each: a release that moves or changes one fails
here, by name; and no module but valid_sklearn._sklearn_compat imports a private module or
name of another package."""

import ast
import re
import sys
from numbers import Real
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.base import BaseEstimator
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.utils._param_validation import InvalidParameterError

from valid_sklearn import _sklearn_compat as compat

PACKAGE = Path(__file__).resolve().parents[1] / "valid_sklearn"


def test_fit_context_validates_the_parameters_table():
    class Tiny(BaseEstimator):
        _parameter_constraints = {"b": [compat.Interval(Real, 0, 1, closed="both")],
                                  "mode": [compat.StrOptions({"blend"})]}  # fmt: skip

        def __init__(self, b=0.5, mode="blend"):
            self.b, self.mode = b, mode

        @compat._fit_context(prefer_skip_nested_validation=True)
        def fit(self, X=None, y=None):
            return self

    assert Tiny().fit() is not None
    with pytest.raises(InvalidParameterError, match="'b' parameter"):
        Tiny(b=2.0).fit()
    with pytest.raises(InvalidParameterError, match="'mode' parameter"):
        Tiny(mode="product").fit()


def test_check_sample_weight_gives_ones_or_the_weights():
    X = np.zeros((3, 2))
    np.testing.assert_array_equal(compat._check_sample_weight(None, X, dtype=np.float64), 1.0)
    w = compat._check_sample_weight([1, 10, 1], X, dtype=np.float64)
    assert w.dtype == np.float64 and w.tolist() == [1.0, 10.0, 1.0]
    with pytest.raises(ValueError):
        compat._check_sample_weight([1.0, 2.0], X)


def test_the_tree_ensembles_parts_are_what_a_fitted_ensemble_holds():
    rng = np.random.default_rng(0)
    X = rng.random((200, 3))
    model = HistGradientBoostingClassifier(max_iter=3).fit(X, X[:, 0] > 0.5)
    parts = compat.hgb_parts()
    assert type(model._loss) is parts.HalfBinomialLoss
    assert type(model._bin_mapper) is parts.BinMapper
    predictor = model._predictors[0][0]
    assert type(predictor) is parts.TreePredictor
    assert predictor.nodes.dtype == parts.PREDICTOR_RECORD_DTYPE
    binning = compat.hgb_binning()
    assert callable(binning._find_binning_thresholds) and np.isfinite(binning.ALMOST_INF)


def test_no_other_module_imports_another_packages_private_names():
    private = re.compile(
        r"^\s*(from\s+(sklearn|skorch|torch|pandas|numpy|scipy|onnx|onnxruntime)(\.\w+)*\s+"
        r"import\s+.*\b_\w+|from\s+(sklearn|skorch|torch|pandas|numpy|scipy)(\.\w+)*\._\w+"
        r"|import\s+(sklearn|skorch|torch|pandas|numpy|scipy)(\.\w+)*\._\w+)",
        re.MULTILINE,
    )
    found = [
        f"{path.relative_to(PACKAGE)}: {m.group(0).strip()}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "_sklearn_compat.py"
        for m in private.finditer(path.read_text())
    ]
    assert found == []


def _another_package(module: str) -> bool:
    """A third-party package (the standard library's hooks, such as ``warnings.showwarning``
    inside ``catch_warnings``, are made to be set)."""
    top = module.split(".")[0]
    return top != "valid_sklearn" and top not in sys.stdlib_module_names


def _foreign_assignments(source: str) -> list[str]:
    """Assignments to an attribute of another package's module or object: a name imported
    from another package, or one bound to what the compatibility module hands over."""
    tree = ast.parse(source)
    foreign = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            foreign |= {(a.asname or a.name).split(".")[0] for a in node.names
                        if _another_package(a.name)}  # fmt: skip
        elif isinstance(node, ast.ImportFrom) and not node.level:
            if _another_package(node.module or ""):
                foreign |= {a.asname or a.name for a in node.names}
        elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            func = node.value.func
            name = getattr(func, "attr", getattr(func, "id", ""))
            if name in ("hgb_binning", "hgb_parts"):
                foreign |= {t.id for t in node.targets if isinstance(t, ast.Name)}

    def root(node):
        while isinstance(node, ast.Attribute | ast.Subscript):
            node = node.value
        return node.id if isinstance(node, ast.Name) else None

    found = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        elif isinstance(node, ast.Call) and getattr(node.func, "id", "") in ("setattr", "delattr"):
            targets = [ast.Attribute(value=node.args[0], attr="?")] if node.args else []
        elif isinstance(node, ast.Delete):
            targets = node.targets
        found += [f"line {t.lineno if hasattr(t, 'lineno') else node.lineno}: {ast.unparse(t)}"
                  for t in targets
                  if isinstance(t, ast.Attribute) and root(t) in foreign]  # fmt: skip
    return found


def test_no_module_assigns_to_another_packages_attributes():
    found = {
        str(path.relative_to(PACKAGE)): hits
        for path in sorted(PACKAGE.rglob("*.py"))
        if (hits := _foreign_assignments(path.read_text()))
    }
    assert found == {}
    # the check sees a swap of scikit-learn's private function, as 0.5's binning made
    swap = "binning = hgb_binning()\nbinning._find_binning_thresholds = fast\n"
    assert _foreign_assignments(swap) == ["line 2: binning._find_binning_thresholds"]
    assert _foreign_assignments("import sklearn\nsetattr(sklearn, 'x', 1)\n") == [
        "line 2: sklearn.?"
    ]


def test_deprecate_positional_args_warns_and_passes_them_on():
    @compat._deprecate_positional_args(version="0.7")
    def f(a, *, b=1, c=2):
        return a, b, c

    assert f(0, b=5) == (0, 5, 2)
    with pytest.warns(FutureWarning, match=r"Pass b=5, c=6 as keyword args\. From version 0\.7"):
        assert f(0, 5, 6) == (0, 5, 6)


def test_options_after_the_data_are_keyword_only(kitti_val):
    from valid_sklearn import make_valid_pipeline, rescore_detections

    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    with pytest.warns(FutureWarning, match="Pass iou_threshold=0.6 as keyword args"):
        pipe = make_valid_pipeline(cams, kitti_val.image_sizes, 0.6)
    assert pipe.named_steps["features"].iou_threshold == 0.6

    class Half:
        def predict_proba(self, X):
            return np.full((len(X), 2), 0.5)

    det = kitti_val.lidar["pointgnn"].head(5)
    with pytest.warns(FutureWarning, match="Pass drop_rejected=True as keyword args"):
        out = rescore_detections(Half(), det, True)
    assert out["score"].tolist() == (det["score"] * 0.5).tolist()


def test_pandas_hands_a_columns_array_as_the_series_would():
    from valid_sklearn import _pandas_compat

    frame = pd.DataFrame({"x": [1.0, 2.5], "type": pd.array(["Car", "Van"], dtype="string"),
                          "n": [1, 2], "name": ["Car", "Van"],  # pandas' default strings
                          "frame": pd.Categorical(["000001", "000002"]),
                          "k": pd.array([1, None], dtype="Int64")})  # fmt: skip
    assert callable(frame._get_column_array)  # the private name, where pandas has it
    numbers, arrays = _pandas_compat.column_numbers(frame), _pandas_compat.column_arrays(frame)
    for name in frame.columns:
        np.testing.assert_array_equal(numbers(name), frame[name].to_numpy())
        assert numbers(name).dtype == frame[name].to_numpy().dtype
        assert pd.Series(arrays(name)).dtype == frame[name].dtype
    twice = pd.DataFrame([[1.0, 2.0]], columns=["x", "x"])  # duplicates: pandas' own answer
    np.testing.assert_array_equal(_pandas_compat.column_numbers(twice)("x"), [[1.0, 2.0]])


def test_a_frames_answer_built_from_blocks_is_the_constructors(kitti_val):
    from valid_sklearn._pandas_compat import column_arrays, frame_of

    three = pd.Index([4, 9, 2])
    kinds = {
        "x": np.array([1.0, np.nan, 2.5]),
        "n": np.arange(3),
        "ok": np.array([True, False, True]),
        "name": np.array(["Car", None, np.nan], dtype=object),  # strings, missing
        "text": np.array(["a", "bb", "c"]),  # numpy's own strings
        "mixed": np.array([1, "a", 2.0], dtype=object),
        "frame": pd.Categorical(["000001", "000002", "000001"]),
        "type": pd.array(["Car", "Van", None], dtype="string"),
        "k": pd.array([1, None, 3], dtype="Int64"),
        "when": np.array(["2026-01-01", "2026-01-02", "NaT"], dtype="datetime64[ns]"),
    }
    for subset in (list(kinds), [c for c in kinds if c != "when"]):  # the constructor's way too
        columns = {c: kinds[c] for c in subset}
        want = pd.DataFrame(columns, index=three)
        got = frame_of(columns, three)
        pd.testing.assert_frame_equal(got, want, check_exact=True)
        assert list(got.dtypes) == list(want.dtypes)
        kinds["frame"][0] = "000002"  # its own copy of an extension array, as the constructor's
        assert got["frame"].iloc[0] == want["frame"].iloc[0] == "000001"
        kinds["frame"][0] = "000001"
    empty = {c: v[:0] for c, v in kinds.items()}
    pd.testing.assert_frame_equal(frame_of(empty, three[:0]), pd.DataFrame(empty, index=three[:0]))
    lidar = kitti_val.lidar["pointrcnn"]  # real frames, as the per-frame path answers them
    for frame in kitti_val.frames[::300]:
        boxes = lidar[lidar["frame"] == frame]
        column = column_arrays(boxes)
        columns = {c: column(c) for c in boxes.columns}
        columns["camera"] = np.array(["rgb"] * len(boxes), dtype=object)
        pd.testing.assert_frame_equal(frame_of(columns, boxes.index),
                                      pd.DataFrame(columns, index=boxes.index))  # fmt: skip
