import pickle

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import (
    check_get_params_invariance,
    check_no_attributes_set_in_init,
    check_parameters_default_constructible,
    check_set_params,
)

from valid_sklearn import FeatureBuilder
from valid_sklearn.tables import KittiFormatError


@pytest.fixture(scope="module")
def builder(kitti_val):
    return FeatureBuilder(kitti_val.cameras, image_sizes=kitti_val.image_sizes)


def _reference_row(lidar_row, cameras, sizes, threshold=0.5):
    """A box-by-box reading of the paper's Eq. 1, the slow way."""
    w, h = sizes.loc[lidar_row["frame"], ["width", "height"]]

    def norm(r):
        return [
            (r["x1"] + r["x2"]) / 2 / w,
            (r["y1"] + r["y2"]) / 2 / h,
            (r["x2"] - r["x1"]) / w,
            (r["y2"] - r["y1"]) / h,
        ]

    out = norm(lidar_row) + [lidar_row["score"]]
    for cam in cameras.values():
        same = cam[(cam["frame"] == lidar_row["frame"]) & (cam["type"] == lidar_row["type"])]
        best, best_iou = None, 0.0
        for _, c in same.iterrows():
            iw = min(c["x2"], lidar_row["x2"]) - max(c["x1"], lidar_row["x1"])
            ih = min(c["y2"], lidar_row["y2"]) - max(c["y1"], lidar_row["y1"])
            inter = max(iw, 0) * max(ih, 0)
            union = (
                (c["x2"] - c["x1"]) * (c["y2"] - c["y1"])
                + (lidar_row["x2"] - lidar_row["x1"]) * (lidar_row["y2"] - lidar_row["y1"])
                - inter
            )
            iou = inter / union
            if iou >= threshold and iou > best_iou:
                best, best_iou = c, iou
        out += [0.0] * 6 if best is None else norm(best) + [best["score"], best_iou]
    return out


def test_matches_box_by_box_reference(builder, kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    X = builder.fit(lidar).transform(lidar)
    assert X.shape == (16057, 18)  # LiDAR 5, two cameras 6 each, the class one-hot
    assert (X[:, -1] == 1).all()  # Point-GNN: every box a Car
    sizes = kitti_val.image_sizes.set_index("frame")
    rows = np.random.default_rng(0).choice(len(lidar), 60, replace=False)
    expected = np.array([_reference_row(lidar.iloc[i], kitti_val.cameras, sizes) for i in rows])
    np.testing.assert_allclose(X[rows, :-1], expected, rtol=1e-12, atol=1e-12)
    # both cameras see most Point-GNN boxes; misses are all-zero blocks
    matched = X[:, [10, 16]] > 0
    assert 0.5 < matched.mean() < 1
    assert (X[~matched[:, 0], 5:11] == 0).all()


def test_names_and_pandas_output(builder, kitti_val):
    lidar = kitti_val.lidar["pointgnn"].head(50)
    out = clone(builder).set_output(transform="pandas").fit_transform(lidar)
    assert isinstance(out, pd.DataFrame)
    assert list(out.columns) == list(builder.get_feature_names_out())
    assert out.columns[5] == "fpointnet_cx" and out.columns[-2] == "yolo_iou"
    assert out.columns[-1] == "class_Car"
    np.testing.assert_array_equal(out.index, lidar.index)  # rows stay aligned


def test_matched_flag_and_per_camera_threshold(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    fb = FeatureBuilder(
        kitti_val.cameras,
        image_sizes=kitti_val.image_sizes,
        iou_threshold={"fpointnet": 0.5, "yolo": 0.9},
        matched_flag=True,
    ).fit(lidar)
    X = fb.transform(lidar)
    names = list(fb.get_feature_names_out())
    assert names[11] == "fpointnet_matched" and X.shape[1] == 20
    np.testing.assert_array_equal(X[:, 11] == 1, X[:, 10] >= 0.5)
    iou = X[:, names.index("yolo_iou")]
    assert ((iou == 0) | (iou >= 0.9)).all() and (iou >= 0.9).any()


def test_unseen_frames_clone_and_pickle(builder, kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    first = lidar["frame"].isin(kitti_val.frames[:100])
    fitted = clone(builder).fit(lidar[first])
    np.testing.assert_array_equal(
        fitted.transform(lidar[~first]), clone(builder).fit(lidar).transform(lidar[~first])
    )
    again = pickle.loads(pickle.dumps(fitted))
    np.testing.assert_array_equal(
        again.transform(lidar.head(20)), fitted.transform(lidar.head(20))
    )


def test_missing_image_size_is_an_error(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    sizes = kitti_val.image_sizes[kitti_val.image_sizes["frame"] != "000001"]
    fb = FeatureBuilder(kitti_val.cameras, image_sizes=sizes).fit(lidar)
    with pytest.raises(
        KittiFormatError,
        match=r"X row 0 \(index 0\), field 'frame': got "
        r"'000001'.*expected a frame listed in image_sizes",
    ):
        fb.transform(lidar)


def test_bad_parameters(kitti_val):
    lidar = kitti_val.lidar["pointgnn"].head(5)
    with pytest.raises(ValueError, match="'iou_threshold' parameter of FeatureBuilder"):
        FeatureBuilder(kitti_val.cameras, iou_threshold=1.5).fit(lidar)
    with pytest.raises(ValueError, match="no entry for camera 'yolo'"):
        FeatureBuilder(kitti_val.cameras, iou_threshold={"fpointnet": 0.5}).fit(lidar)
    assert FeatureBuilder({}).fit(lidar).transform(lidar).shape == (5, 6)  # LiDAR, class
    with pytest.raises(KittiFormatError, match="X: missing column"):
        FeatureBuilder(kitti_val.cameras).fit(lidar.drop(columns="score"))


# scikit-learn's checks that apply to a table-in transformer; the others feed numeric
# matrices, which a detection table is not (see docs/user_guide.rst, "Estimator checks").
@pytest.mark.parametrize(
    "check",
    [
        check_no_attributes_set_in_init,
        check_get_params_invariance,
        check_set_params,
        check_parameters_default_constructible,
    ],
)
def test_applicable_sklearn_checks(check, kitti_val):
    check("FeatureBuilder", FeatureBuilder(kitti_val.cameras))


def test_class_feature_tells_classes_apart_and_refuses_unseen_ones(kitti_val):
    lidar = kitti_val.lidar["pointrcnn"]
    fb = FeatureBuilder({}).set_output(transform="pandas").fit(lidar)
    X = fb.transform(lidar)
    assert list(X.columns[-3:]) == ["class_Car", "class_Cyclist", "class_Pedestrian"]
    counts = X.iloc[:, -3:].sum().tolist()
    assert counts == [22839, 4113, 10788] and (X.iloc[:, -3:].sum(axis=1) == 1).all()
    cars = lidar[lidar["type"] == "Car"]
    with pytest.raises(KittiFormatError, match="field 'type': got 'Pedestrian'; expected a class"):
        FeatureBuilder({}).fit(cars).transform(lidar)
    # the saved model's classes: the one-hot block keeps its layout whatever the new table
    fixed = FeatureBuilder({}, classes=["Car", "Cyclist", "Pedestrian"]).fit(cars)
    assert fixed.transform(cars).shape[1] == 5 + 3


def test_lidar_3d_block(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    fb = FeatureBuilder({}, lidar_3d=True).set_output(transform="pandas").fit(lidar)
    X = fb.transform(lidar)
    np.testing.assert_allclose(X["lidar_range"], np.hypot(lidar["x"], lidar["z"]))
    np.testing.assert_allclose(X["lidar_l3d"], lidar["l"])
    np.testing.assert_allclose(X["lidar_sin_ry"] ** 2 + X["lidar_cos_ry"] ** 2, 1)
    crowd = X["lidar_max_iou_other"].to_numpy()
    assert crowd.min() == 0 and 0 < crowd.max() <= 1
    # a frame's only box has no neighbour
    alone = lidar.groupby("frame", observed=True)["frame"].transform("size").to_numpy() == 1
    assert (crowd[alone] == 0).all()


def test_pairs_in_blocks_give_the_same_features(kitti_val, monkeypatch):
    from valid_sklearn import features

    lidar = kitti_val.lidar["pointrcnn"]
    fb = FeatureBuilder(kitti_val.cameras, image_sizes=kitti_val.image_sizes, lidar_3d=True)
    whole = fb.fit(lidar).transform(lidar)
    monkeypatch.setattr(features, "PAIR_BLOCK", 997)  # blocks that cut frames anywhere
    np.testing.assert_array_equal(fb.transform(lidar), whole)
    names = list(fb.get_feature_names_out())
    assert (whole[:, names.index("yolo_iou")] > 0).mean() > 0.3  # matches were made
    assert (whole[:, names.index("lidar_max_iou_other")] > 0).mean() > 0.3
