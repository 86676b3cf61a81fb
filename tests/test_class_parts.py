"""Each class its own feature set: the shipped model's classes read the trees their held-out
races chose, and a model file of parts is checked field by field."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from conftest import tampered_model_file
from valid_sklearn import HGBVerifier, load_pretrained
from valid_sklearn.persistence import SavedModel
from valid_sklearn.tables import ValidSklearnWarning
from valid_sklearn.verifiers import ClassPartsVerifier

BLOCK = ("lidar_range", "lidar_h3d", "lidar_w3d", "lidar_l3d", "lidar_sin_ry", "lidar_cos_ry",
         "lidar_max_iou_other")  # fmt: skip


def test_each_class_reads_the_feature_set_its_held_out_races_chose():
    model = load_pretrained("kitti")
    v = model.verifier
    assert isinstance(v, ClassPartsVerifier)
    race, reading = model.features["reading_race"], model.features["class_reading"]
    classes = model.features["classes"]
    gain = {(r["lidar_3d"], r["quantile_share"], c): r["gains"][c] for r in race for c in classes}
    shares = sorted({r["quantile_share"] for r in race})
    block = {}
    for c in classes:  # the feature set of the larger mean over the readings
        mean = {b: np.mean([gain[b, s, c] for s in shares]) for b in (False, True)}
        block[c] = mean[True] > mean[False]
    total = {s: sum(gain[block[c], s, c] for c in classes) for s in shares}
    share = max(total, key=total.get)
    assert len(set(total.values())) == len(shares)  # no tie decided the share
    for c in classes:
        assert reading[c] == {"lidar_3d": block[c], "quantile_share": share}
        assert model.features["quantile_share"][c] == share
        (k,) = [k for k, part in enumerate(v.part_classes_) if c in part]
        names = [model.feature_names[i] for i in v.part_columns_[k]]
        assert any(n in BLOCK for n in names) == block[c]
    # where it was measured: Car transfers best without the 3D sizes and crowding, the
    # classes one teacher alone writes with them (benchmarks/README.md)
    assert not block["Car"] and block["Pedestrian"] and block["Cyclist"]
    assert v.part_classes_ == [["Car"], ["Cyclist", "Pedestrian"]]


def test_a_car_verdict_reads_no_3d_size_a_pedestrians_does(kitti_val):
    model = load_pretrained("kitti")
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["frame"].isin(sorted(kitti_val.frames)[:600])].reset_index(drop=True)
    cam = {"rgb": kitti_val.cameras["fpointnet"]}
    stretched = det.assign(l=det["l"] * 1.5, w=det["w"] * 0.7, ry=det["ry"] + 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidSklearnWarning)
        out = model.rescore(det, cam, kitti_val.image_sizes, drop_rejected=False, guard=False)
        moved = model.rescore(stretched, cam, kitti_val.image_sizes, drop_rejected=False,
                              guard=False)  # fmt: skip
    car = (det["type"] == "Car").to_numpy()
    np.testing.assert_array_equal(out["p_valid"].to_numpy()[car], moved["p_valid"].to_numpy()[car])
    ped = (det["type"] == "Pedestrian").to_numpy()
    assert ped.sum() > 100
    changed = out["p_valid"].to_numpy()[ped] != moved["p_valid"].to_numpy()[ped]
    assert changed.mean() > 0.5


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda v: v["fitted"]["part_columns_"][0].append(99), "part_columns_"),
        (lambda v: v["fitted"]["part_classes_"].pop(), "part_classes_"),
        (lambda v: v["fitted"]["class_columns_"].pop("Car"), "class_columns_"),
        (lambda v: v["models"].pop(), "part_columns_"),
        (lambda v: v["models"].reverse(), "models[0]"),
    ],
)
def test_a_damaged_file_of_parts_names_its_field(tmp_path, change, field):
    path = tampered_model_file(tmp_path, load_pretrained("kitti"), change)
    with pytest.raises(
        ValueError, match=rf"{re.escape(str(path))}: verifier.*'{re.escape(field)}'"
    ):
        SavedModel.load(path)


def test_parts_are_fitted_verifiers_of_one_final_score_kind():
    rng = np.random.RandomState(0)
    X = np.column_stack([rng.normal(size=(300, 2)), rng.rand(300) < 0.5])
    y = (X[:, 0] > 0).astype(int)
    a = HGBVerifier(max_iter=5, random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="each once"):
        ClassPartsVerifier.from_parts([(["A"], [0, 1, 2], a), (["A"], [0, 1, 2], a)],
                                      {"A": 2}, 3)  # fmt: skip
    with pytest.raises(ValueError, match="reads columns"):
        ClassPartsVerifier.from_parts([(["A"], [0, 1], a)], {"A": 2}, 3)
    product = HGBVerifier(max_iter=5, fusion="product", random_state=0).fit(X, y)
    with pytest.raises(ValueError, match="differ in kind"):
        ClassPartsVerifier.from_parts([(["A"], [0, 1, 2], a), (["B"], [0, 1, 2], product)],
                                      {"A": 2, "B": 2}, 3)  # fmt: skip
    both = ClassPartsVerifier.from_parts([(["A"], [0, 1, 2], a)], {"A": 2}, 3)
    with pytest.raises(TypeError, match="fit the parts"):
        both.fit(X, y)
