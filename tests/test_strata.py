"""KITTI AP by stratum (distance, occlusion, any column or function) on the real val data:
a stratum equal to a difficulty's filter is the devkit's number for it, and the strata add
up to the whole."""

import numpy as np
import pandas as pd
import pytest

from conftest import KITTI, REFERENCE
from valid_sklearn import KittiAPScorer, kitti_evaluate
from valid_sklearn.cli import main
from valid_sklearn.tables import KittiFormatError

FILES = {"2d": "detection", "bev": "detection_ground", "3d": "detection_3d", "aos": "orientation"}
COUNTS = ["n_gt", "tp", "fp", "fn"]


def _moderate(table: pd.DataFrame):
    """The devkit's moderate limits on a ground-truth box, as a stratum label."""
    if "occluded" not in table or table["occluded"].isna().all():  # detections: every stratum
        return [None] * len(table)
    ok = (
        (table["occluded"] <= 1) & (table["truncated"] <= 0.3) & ((table["y2"] - table["y1"]) > 25)
    )
    return np.where(ok, "moderate limits", None)


def test_a_stratum_equal_to_a_difficulty_is_the_devkits_number(pointgnn, gt_val, val_frames):
    """Hard's limits, cut down to moderate's by a stratum of the ground truth, give every
    precision the official devkit printed for moderate."""
    res = kitti_evaluate(pointgnn, gt_val, frames=val_frames, by=_moderate)
    assert list(res["stratum"].cat.categories) == ["moderate limits"]
    hard = res[res["difficulty"] == "hard"]
    assert sorted(hard["metric"]) == ["2d", "3d", "aos", "bev"]
    for row in hard.itertuples():
        expected = np.loadtxt(REFERENCE / "pointgnn_val" / f"stats_car_{FILES[row.metric]}.txt")
        np.testing.assert_allclose(row.precision, expected[1], atol=5e-7 + 1e-12, rtol=0)
    plain = kitti_evaluate(pointgnn, gt_val, frames=val_frames)
    moderate = plain[plain["difficulty"] == "moderate"].set_index("metric")[COUNTS]
    pd.testing.assert_frame_equal(hard.set_index("metric")[COUNTS], moderate.loc[hard["metric"]])


def test_strata_add_up_to_the_whole(pointrcnn, gt_val, val_frames):
    whole = kitti_evaluate(pointrcnn, gt_val, frames=val_frames, metrics=["2d", "bev", "3d"])
    whole = whole.set_index(["class", "metric", "difficulty"])[COUNTS].sort_index()
    keys = ["class", "metric", "difficulty"]
    for by in ("distance", "height"):  # every detection in the stratum of its own box
        res = kitti_evaluate(
            pointrcnn, gt_val, frames=val_frames, metrics=["2d", "bev", "3d"], by=by
        )
        assert len(res) == 3 * len(whole)
        pd.testing.assert_frame_equal(res.groupby(keys)[COUNTS].sum(), whole)
    # PointRCNN writes no occlusion: its false positives count in every level
    res = kitti_evaluate(pointrcnn, gt_val, frames=val_frames, metrics=["3d"], by="occlusion")
    sums = res.groupby(keys)[["n_gt", "tp", "fn"]].sum()
    pd.testing.assert_frame_equal(sums, whole.loc[sums.index, ["n_gt", "tp", "fn"]])
    fps = res.groupby(keys)["fp"].agg(["min", "max"])
    assert (fps["min"] == fps["max"]).all()
    assert (fps["min"] == whole.loc[fps.index, "fp"]).all()
    # easy holds only fully visible objects: its ground truth is all in level 0
    easy = res[(res["class"] == "Car") & (res["difficulty"] == "easy")].set_index("stratum")
    assert easy.loc["3", "n_gt"] == 0 and easy.loc["0", "n_gt"] > 0  # easy: occlusion 0


def test_columns_functions_and_bands(pointgnn, gt_val, val_frames):
    gt = gt_val.assign(side=np.where(gt_val["x"] < 0, "left", "right"))
    by_column = kitti_evaluate(pointgnn, gt, frames=val_frames, metrics=["3d"], by="side")
    assert list(by_column["stratum"].cat.categories) == ["left", "right"]
    by_function = kitti_evaluate(
        pointgnn,
        gt_val,
        frames=val_frames,
        metrics=["3d"],
        by=lambda t: np.where(t["x"] < 0, "left", np.where(t["x"] >= 0, "right", None)),
    )
    # a column the detections lack: every detection in both sides; a function: its own side
    assert (by_column.groupby("difficulty", observed=True)["fp"].nunique() == 1).all()
    pd.testing.assert_series_equal(
        by_function.groupby("difficulty", observed=True)["tp"].sum(),
        by_column.groupby("difficulty", observed=True)["tp"].sum(),
    )
    near = kitti_evaluate(
        pointgnn, gt_val, frames=val_frames, metrics=["3d"], by="distance", bands=[0, 30, 50]
    )
    assert list(near["stratum"].cat.categories) == ["0-30 m", "30-50 m"]
    with pytest.raises(KittiFormatError, match="by: got 'weather', which is neither"):
        kitti_evaluate(pointgnn, gt_val, by="weather")
    with pytest.raises(KittiFormatError, match="bands: got .*expected two or more increasing"):
        kitti_evaluate(pointgnn, gt_val, by="distance", bands=[20, 10])


def test_scorer_and_command_line_score_a_stratum(tmp_path, pointgnn, gt_val, val_frames):
    from sklearn.dummy import DummyClassifier

    from valid_sklearn import label_detections

    y = label_detections(pointgnn, gt_val)
    keep_all = DummyClassifier(strategy="constant", constant=1).fit(pointgnn, y)
    frames = sorted(pointgnn["frame"].astype(str).unique())
    res = kitti_evaluate(
        pointgnn, gt_val, frames=frames, classes=["Car"], metrics=["3d"], by="distance"
    )
    far = res[(res["difficulty"] == "moderate") & (res["stratum"] == "40+ m")]["ap_r40"]
    scorer = KittiAPScorer(gt_val, by="distance", stratum="40+ m")
    assert scorer(keep_all, pointgnn) == pytest.approx(float(far.iloc[0]), abs=1e-12)
    assert "by='distance', stratum='40+ m'" in repr(scorer)
    with pytest.raises(ValueError, match="'by' and 'stratum' go together"):
        KittiAPScorer(gt_val, by="distance")(keep_all, pointgnn)
    with pytest.raises(ValueError, match="stratum 'far' is not among the strata"):
        KittiAPScorer(gt_val, by="distance", stratum="far")(keep_all, pointgnn)
    csv = tmp_path / "by.csv"
    argv = ["evaluate", "--gt", str(KITTI / "label_2.tar.gz"), "--frames"]
    argv += [
        str(KITTI / "splits" / "val.txt"),
        "--det",
        str(KITTI / "lidar" / "pointgnn_val.tar.gz"),
    ]
    assert main([*argv, "--by", "distance", "--bands", "0,20,40", "--output", str(csv)]) == 0
    got = pd.read_csv(csv)
    want = kitti_evaluate(pointgnn, gt_val, frames=val_frames, by="distance")
    np.testing.assert_allclose(got["ap_r40"], want["ap_r40"], atol=1e-9)
    assert got["stratum"].tolist() == want["stratum"].astype(str).tolist()
    assert main([*argv, "--bands", "0,20"]) == 2


def test_rescored_boxes_carry_their_range_and_camera_evidence(kitti_val):
    """``groupby`` material: every rescored box's range and the camera match behind it,
    checked box by box against the camera tables."""
    from valid_sklearn import label_detections, make_valid_pipeline, rescore_detections
    from valid_sklearn.geometry import iou_2d

    lidar = kitti_val.lidar["pointrcnn"]
    part = lidar[lidar["frame"].isin(sorted(kitti_val.frames)[:300])]
    pipe = make_valid_pipeline(kitti_val.cameras, kitti_val.image_sizes, max_iter=10)
    pipe.set_params(verifier__fusion="power")  # no race needed here
    out = rescore_detections(pipe.fit(part, label_detections(part, kitti_val.ground_truth)), part)
    np.testing.assert_allclose(out["distance"], np.hypot(part["x"], part["z"]))
    assert set(out["camera"]) == {"fpointnet", "yolo", "none"}
    none = out["camera"] == "none"
    assert (out.loc[none, ["camera_iou", "camera_score"]] == 0).all().all()
    assert (out.loc[~none, "camera_iou"] >= 0.5).all()
    box = ["x1", "y1", "x2", "y2"]
    rows = out.sample(60, random_state=0)
    for _, r in rows.iterrows():
        best, best_cam, best_score = 0.0, "none", 0.0
        for name, cam in kitti_val.cameras.items():
            mine = cam[(cam["frame"] == r["frame"]) & (cam["type"] == r["type"])]
            if len(mine):
                ious = iou_2d(r[box].to_numpy(float)[None], mine[box].to_numpy(float))
                k = int(np.argmax(ious))
                if ious[k] >= 0.5 and ious[k] > best:
                    best, best_cam, best_score = ious[k], name, mine["score"].iloc[k]
        assert r["camera"] == best_cam and r["camera_iou"] == pytest.approx(best, abs=1e-9)
        assert r["camera_score"] == pytest.approx(best_score, abs=1e-9)
