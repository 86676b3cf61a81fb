import numpy as np
import pandas as pd
import pytest

from conftest import REFERENCE
from valid_sklearn.metrics import kitti_evaluate
from valid_sklearn.tables import KittiFormatError

FILES = {"2d": "detection", "bev": "detection_ground", "3d": "detection_3d", "aos": "orientation"}


@pytest.fixture(scope="module")
def summary(shared):
    return pd.read_csv(REFERENCE / "summary.csv")


@pytest.fixture(scope="module")
def sets(pointgnn, pointrcnn, ted_s, fpointnet, yolo):
    return {
        "pointgnn_val": pointgnn,
        "pointrcnn_val": pointrcnn,
        "ted_s_val": ted_s,
        "fpointnet_rgb_val": fpointnet,
        "yolo_2d_val": yolo,
    }


@pytest.mark.parametrize(
    "name", ["pointgnn_val", "pointrcnn_val", "ted_s_val", "fpointnet_rgb_val", "yolo_2d_val"]
)
def test_reproduces_official_devkit(name, sets, gt_val, val_frames, summary):
    res = kitti_evaluate(sets[name], gt_val, frames=val_frames)
    ref = summary[summary["set"] == name]
    # the same (class, metric) rows as the devkit wrote: nothing more, nothing less
    assert sorted(map(tuple, res[["class", "metric", "difficulty"]].to_numpy())) == sorted(
        map(tuple, ref[["class", "metric", "difficulty"]].to_numpy())
    )
    for (cls, metric), rows in res.groupby(["class", "metric"], sort=False):
        expected = np.loadtxt(REFERENCE / name / f"stats_{cls.lower()}_{FILES[metric]}.txt")
        got = np.stack(rows["precision"].to_numpy())
        # the devkit prints six decimals: half a unit of the last one (and float noise)
        np.testing.assert_allclose(
            got, expected, atol=5e-7 + 1e-12, rtol=0, err_msg=f"{cls} {metric}"
        )
        want = ref[(ref["class"] == cls) & (ref["metric"] == metric)].set_index("difficulty")
        for col in ("ap_r11", "ap_r40"):
            np.testing.assert_allclose(
                rows[col].to_numpy(),
                want.loc[rows["difficulty"], col].to_numpy(),
                atol=0.01,
                err_msg=f"{cls} {metric} {col}",
            )


def test_ground_truth_against_itself_is_100(gt_val):
    det = gt_val[gt_val["type"].isin(["Car", "Pedestrian", "Cyclist"])].assign(score=1.0)
    res = kitti_evaluate(det, gt_val)
    assert len(res) == 3 * 4 * 3  # every class, every metric, every difficulty
    np.testing.assert_allclose(res["ap_r40"], 100.0, atol=1e-9)
    np.testing.assert_allclose(res["ap_r11"], 100.0, atol=1e-9)
    # every evaluated box found, nothing spurious (neutral ones count as neither)
    assert (res["fp"] == 0).all() and (res["fn"] == 0).all()
    np.testing.assert_array_equal(res["tp"], res["n_gt"])


def test_n_gt_counts_the_devkit_denominator(pointgnn, gt_val):
    res = kitti_evaluate(pointgnn, gt_val, metrics=["2d"])
    cars = gt_val[gt_val["type"] == "Car"]
    height = cars["y2"] - cars["y1"]
    easy = ((cars["occluded"] <= 0) & (cars["truncated"] <= 0.15) & (height > 40)).sum()
    assert res["n_gt"].iloc[0] == easy
    assert res["n_gt"].is_monotonic_increasing
    # counts with every box kept: (tp, fp, fn) easy / moderate / hard for Point-GNN 2D
    assert res[["tp", "fp", "fn"]].to_numpy().tolist() == [
        [2832, 830, 19],
        [7476, 2210, 268],
        [10123, 2210, 700],
    ]


def test_frames_restrict_the_evaluation(pointgnn, gt_val, val_frames):
    half = val_frames[: len(val_frames) // 2]
    res = kitti_evaluate(pointgnn, gt_val, frames=half, metrics=["3d"])
    sub = kitti_evaluate(
        pointgnn[pointgnn["frame"].isin(half)],
        gt_val[gt_val["frame"].isin(half)],
        frames=half,
        metrics=["3d"],
    )
    pd.testing.assert_frame_equal(res.drop(columns="precision"), sub.drop(columns="precision"))
    # frames with no detections count their ground truth as missed
    none = kitti_evaluate(pointgnn[pointgnn["frame"].isin(half)], gt_val, metrics=["3d"])
    assert (none["ap_r40"] < res["ap_r40"]).all()


def test_one_class_is_its_rows_of_the_full_evaluation(pointrcnn, gt_val):
    # the devkit counts a detection too small for a difficulty as neutral whatever its class:
    # a 20 px high Pedestrian box on a car's 3D box absorbs that car in BEV and 3D
    easy = (gt_val["occluded"] == 0) & (gt_val["truncated"] <= 0.15)
    car = gt_val[(gt_val["type"] == "Car") & easy & (gt_val["y2"] - gt_val["y1"] > 40)].iloc[[0]]
    small = car.assign(type="Pedestrian", score=0.9, y2=car["y1"] + 20.0)
    det = pd.concat([pointrcnn[pointrcnn["frame"] != car["frame"].iloc[0]], small])
    metrics = ["bev", "3d"]
    full = kitti_evaluate(det, gt_val, metrics=metrics)
    car_only = kitti_evaluate(det, gt_val, classes=["Car"], metrics=metrics)
    pd.testing.assert_frame_equal(
        full[full["class"] == "Car"].reset_index(drop=True).drop(columns="precision"),
        car_only.drop(columns="precision"),
    )
    without = kitti_evaluate(det.iloc[:-1], gt_val, classes=["Car"], metrics=metrics)
    assert (without["fn"] - car_only["fn"]).tolist() == [1, 1, 1] * 2


def test_empty_and_undetected_classes(pointgnn, gt_val):
    empty = pointgnn.iloc[:0]
    assert kitti_evaluate(empty, gt_val).empty
    # Point-GNN detects only cars: no Pedestrian or Cyclist rows, as in the devkit
    assert set(kitti_evaluate(pointgnn, gt_val, metrics=["2d"])["class"]) == {"Car"}


def test_aos_needs_every_orientation(pointgnn, gt_val):
    no_alpha = pointgnn.copy()
    no_alpha.loc[no_alpha.index[0], "alpha"] = np.nan
    res = kitti_evaluate(no_alpha, gt_val, metrics=["2d", "aos"])
    assert set(res["metric"]) == {"2d"}


def test_bad_arguments(pointgnn, gt_val):
    with pytest.raises(KittiFormatError, match="frame 999999 .* has no ground truth"):
        kitti_evaluate(pointgnn, gt_val, frames=["999999"])
    with pytest.raises(KittiFormatError, match="classes: got 'Truck'"):
        kitti_evaluate(pointgnn, gt_val, classes=["Truck"])
    with pytest.raises(KittiFormatError, match="metrics: got 'map'"):
        kitti_evaluate(pointgnn, gt_val, metrics=["map"])
    with pytest.raises(KittiFormatError, match="detections: missing column"):
        kitti_evaluate(pointgnn.drop(columns="score"), gt_val)
