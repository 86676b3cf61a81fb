import numpy as np
import pandas as pd
import pytest

from valid_sklearn.tables import (
    COLUMNS,
    KittiFormatError,
    empty_table,
    known_frames,
    validate_table,
)


def _table(**overrides):
    base = {
        "frame": ["000001", "000002"],
        "type": ["Car", "Car"],
        "x1": [10.0, 0.0],
        "y1": [5.0, 0.0],
        "x2": [50.0, 20.0],
        "y2": [40.0, 30.0],
        "score": [0.9, 0.1],
        "h": [1.5, 1.4],
        "w": [1.6, 1.7],
        "l": [3.9, 4.2],
    }
    base.update(overrides)
    return pd.DataFrame(base)


def test_canonical_columns_and_dtypes():
    out = validate_table(_table(extra=[1, 2]))
    assert list(out.columns) == [*COLUMNS, "extra"]
    assert isinstance(out["frame"].dtype, pd.CategoricalDtype)
    assert out["x1"].dtype == np.float64
    assert np.isnan(out["alpha"]).all()  # absent numeric columns become NaN
    assert known_frames(out) == ["000001", "000002"]


def test_empty_table_keeps_frames():
    t = empty_table(["000009", "000003"])
    assert len(t) == 0 and known_frames(t) == ["000003", "000009"]
    assert validate_table(t, require_score=True).shape == (0, len(COLUMNS))


@pytest.mark.parametrize(
    ("overrides", "kwargs", "match"),
    [
        (
            {"x2": [5.0, 20.0]},
            {},
            r"dets row 0 \(index 0\), field 'x2': got 5.0; expected x2 >= x1",
        ),
        ({"y2": [40.0, -1.0]}, {}, r"row 1 .*field 'y2'.*expected y2 >= y1"),
        ({"x1": [np.nan, 0.0]}, {}, r"row 0 .*field 'x1': got nan; expected a finite pixel"),
        ({"x1": ["a", 0.0]}, {}, r"row 0 .*field 'x1': got 'a'; expected a number"),
        ({"frame": ["1", "000002"]}, {}, r"row 0 .*field 'frame': got '1'; expected a six-digit"),
        ({"w": [-1.0, 1.0]}, {}, r"row 0 .*field 'w'.*expected a size >= 0"),
        ({"score": [np.nan, 1.0]}, {"require_score": True}, r"field 'score'.*finite detection"),
    ],
)
def test_bad_rows_name_row_column_and_expectation(overrides, kwargs, match):
    with pytest.raises(KittiFormatError, match=match):
        validate_table(_table(**overrides), name="dets", **kwargs)


def test_the_extremes_of_valid_numbers_pass_and_an_infinite_score_is_named():
    """A box as wide as doubles go, a size of -0.0, an unknown size and a score of 0 are
    valid; a score of inf is named as the score, not as an infinity elsewhere."""
    table = _table(x1=[-1e308, 0.0], x2=[1e308, 0.0], w=[-0.0, np.nan], score=[0.0, 5e-324])
    out = validate_table(table, require_score=True)
    np.testing.assert_array_equal(out["x2"] - out["x1"], [np.inf, 0.0])
    with pytest.raises(KittiFormatError, match=r"row 1 .*field 'score': got inf; expected a fin"):
        validate_table(_table(score=[1.0, np.inf]), require_score=True)
    assert validate_table(_table(score=[1.0, np.inf]))["score"].iloc[1] == np.inf  # not required


def test_missing_column_and_not_a_dataframe():
    with pytest.raises(KittiFormatError, match=r"dets: missing column\(s\) 'score'"):
        validate_table(_table().drop(columns="score"), require_score=True, name="dets")
    with pytest.raises(KittiFormatError, match="got ndarray; expected a pandas DataFrame"):
        validate_table(np.zeros((2, 3)), name="dets")


def test_kitti_format_error_is_value_error():
    assert issubclass(KittiFormatError, ValueError)


def test_one_class_name_rule_everywhere(kitti_val):
    """KITTI's names match regardless of case, as the devkit's strcasecmp does, in labels,
    features and evaluation alike."""
    from valid_sklearn import FeatureBuilder, kitti_evaluate, label_detections

    lidar = kitti_val.lidar["pointrcnn"]
    lidar = lidar[lidar["frame"].isin(kitti_val.frames[:300])]
    lower = lidar.assign(type=lidar["type"].str.lower())
    shouting = {k: v.assign(type=v["type"].str.upper()) for k, v in kitti_val.cameras.items()}
    gt = kitti_val.ground_truth
    y = label_detections(lidar, gt)
    assert y.sum() > 500
    np.testing.assert_array_equal(label_detections(lower, gt), y)
    a = FeatureBuilder(kitti_val.cameras, kitti_val.image_sizes).fit(lidar).transform(lidar)
    b = FeatureBuilder(shouting, kitti_val.image_sizes).fit(lower).transform(lower)
    np.testing.assert_array_equal(a, b)
    frames = kitti_val.frames[:300]
    want = kitti_evaluate(lidar, gt, frames=frames, metrics=["3d"])
    got = kitti_evaluate(lower, gt, frames=frames, metrics=["3d"])
    np.testing.assert_array_equal(got["ap_r40"], want["ap_r40"])


def test_values_no_box_can_hold_are_refused():
    base = pd.DataFrame(
        {
            "frame": ["000001"],
            "type": ["Car"],
            "x1": [1.0],
            "y1": [2.0],
            "x2": [3.0],
            "y2": [4.0],
            "z": [10.0],
            "score": [0.5],
        }
    )
    with pytest.raises(KittiFormatError, match="field 'z': got inf; expected a finite number"):
        validate_table(base.assign(z=np.inf), require_score=True)
    with pytest.raises(KittiFormatError, match="field 'score': got True; expected a real"):
        validate_table(base.assign(score=True), require_score=True)
    with pytest.raises(KittiFormatError, match=r"field 'h': got \(1\+2j\); expected a real"):
        validate_table(base.assign(h=1 + 2j), require_score=True)
    with pytest.raises(KittiFormatError, match="field 'type': got None; expected a class"):
        validate_table(base.assign(type=[None]), require_score=True)
