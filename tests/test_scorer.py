import warnings

import numpy as np
import pytest
from sklearn.dummy import DummyClassifier
from sklearn.model_selection import GridSearchCV, GroupKFold, cross_validate

from valid_sklearn import KittiAPScorer, kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline


class _Fixed:
    """A fitted 'classifier' whose probabilities are given."""

    def __init__(self, p):
        self.p = np.asarray(p, dtype=float)

    def predict_proba(self, X):
        return np.column_stack([1 - self.p, self.p])


def test_scorer_is_kitti_evaluate_of_the_rescored_table(kitti_val):
    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    y = label_detections(lidar, gt)
    p = np.where(y == 1, 0.9, 0.3)  # an oracle that keeps exactly the true positives
    est = _Fixed(p)
    scorer = KittiAPScorer(gt, metric="bev", difficulty="hard", recall_points=11)
    expected = kitti_evaluate(
        rescore_detections(est, lidar, threshold=0.5), gt, classes=["Car"], metrics=["bev"]
    )
    assert scorer(est, lidar) == pytest.approx(expected["ap_r11"].iloc[2])
    lidar_only = KittiAPScorer(gt)(_Fixed(np.ones(len(lidar))), lidar)
    # over the 3503 frames that hold a box; over all 3769 the devkit gives 82.2949
    with_boxes = sorted(set(lidar["frame"].astype(str)))
    assert len(with_boxes) == 3769 - 266
    on_them = kitti_evaluate(lidar, gt, frames=with_boxes, metrics=["3d"])["ap_r40"].iloc[1]
    assert lidar_only == pytest.approx(on_them) and on_them == pytest.approx(82.3115, abs=1e-4)
    assert KittiAPScorer(gt)(est, lidar) > lidar_only
    assert KittiAPScorer(gt)(_Fixed(np.zeros(len(lidar))), lidar) == 0.0


def test_fold_covers_the_frames_present(kitti_val):
    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    first, _ = split_frames(kitti_val.frames, seed=1)
    part = lidar[lidar["frame"].isin(first)]
    keep = _Fixed(np.ones(len(part)))
    got = KittiAPScorer(gt, metric="2d")(keep, part)
    frames = sorted(set(part["frame"].astype(str)))
    want = kitti_evaluate(part, gt, frames=frames, metrics=["2d"])["ap_r40"].iloc[1]
    assert got == pytest.approx(want)


def test_bad_scorer_parameter(kitti_val):
    with pytest.raises(ValueError, match="The 'metric' parameter of KittiAPScorer must be one"):
        KittiAPScorer(kitti_val.ground_truth, metric="map")(None, kitti_val.lidar["pointgnn"])


def test_grid_search_and_cross_validate_with_group_folds(kitti_val):
    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    frames, _ = split_frames(kitti_val.frames, seed=0)
    part = lidar[lidar["frame"].isin(frames[:600])]
    y = label_detections(part, gt)
    groups = part["frame"].astype(str)
    pipe = make_valid_pipeline(
        {"yolo": kitti_val.cameras["yolo"]},
        kitti_val.image_sizes,
        verifier="mlp",
        max_epochs=8,
        batch_size=64,
        max_tp_loss=None,
        b=0.5,  # a fixed final score: what the networks learned shows in it
        random_state=0,
    )
    scoring = {"ap3d": KittiAPScorer(gt), "ap2d": KittiAPScorer(gt, metric="2d")}
    search = GridSearchCV(
        pipe,
        {"verifier__lr": [1e-4, 1e-2]},
        scoring=scoring,
        refit="ap3d",
        cv=GroupKFold(n_splits=2),
    )
    search.fit(part, y, groups=groups)
    scores = search.cv_results_["mean_test_ap3d"]
    assert np.all((scores > 50) & (scores <= 100))
    assert search.best_params_["verifier__lr"] in (1e-4, 1e-2)
    # a stronger learning rate learns more in 8 epochs: the scorer sees the difference
    assert scores[1] != scores[0]
    cv = cross_validate(
        DummyClassifier(strategy="constant", constant=1),
        part,
        y,
        groups=groups,
        cv=GroupKFold(n_splits=2),
        scoring=scoring,
    )
    # keep-everything: each fold scores the LiDAR detector alone on that fold's frames
    assert np.all(cv["test_ap3d"] > 60)


def test_scorer_warns_about_row_level_folds_and_absent_classes(kitti_val):
    from sklearn.model_selection import KFold

    from valid_sklearn.tables import ValidSklearnWarning

    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    part = lidar[lidar["frame"].isin(kitti_val.frames[:300])]
    y = label_detections(part, gt)
    pipe = make_valid_pipeline(
        {}, kitti_val.image_sizes, verifier="mlp", max_epochs=2, max_tp_loss=None, ground_truth=gt
    )
    with pytest.warns(ValidSklearnWarning, match="scored frames were also in the training"):
        cross_validate(pipe, part, y, cv=KFold(3), scoring=KittiAPScorer(gt))
    fitted = pipe.fit(part, y)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # frames apart, or all shared (a train score): silent
        KittiAPScorer(gt)(fitted, part)
    with pytest.warns(ValidSklearnWarning, match="X holds no 'Pedestrian' box, so its AP is 0"):
        assert KittiAPScorer(gt, class_name="Pedestrian")(fitted, part) == 0.0


def test_scorer_measures_the_operating_point_verify_applies(kitti_val):
    """A tuned pipeline (class thresholds well below 0.5, its fusion and rejection rules) is
    scored on what rescore_detections -- and so `verify` -- outputs, not at p >= 0.5."""
    lidar, gt = kitti_val.lidar["pointrcnn"], kitti_val.ground_truth
    train, test = split_frames(kitti_val.frames, seed=3)
    tr, te = lidar[lidar["frame"].isin(train[:700])], lidar[lidar["frame"].isin(test[:700])]
    pipe = make_valid_pipeline(
        {"rgb": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        max_iter=40,
        max_tp_loss=0.01,
        fusion="power",  # keeps the LiDAR score in the ranking, so the cut shows in AP
        random_state=0,
    ).fit(tr, label_detections(tr, gt))
    thresholds = pipe.named_steps["verifier"].class_thresholds_
    assert set(thresholds) == {"Car", "Pedestrian", "Cyclist"}
    assert max(thresholds.values()) < 0.5  # so p >= 0.5 would be another operating point
    for cls in ("Car", "Pedestrian"):
        out = rescore_detections(pipe, te)
        frames = sorted(set(te["frame"].astype(str)))
        want = kitti_evaluate(out, gt, frames=frames, classes=[cls], metrics=["3d"])
        got = KittiAPScorer(gt, class_name=cls)(pipe, te)
        assert got == pytest.approx(want["ap_r40"].iloc[1], abs=1e-12)
        at_half = KittiAPScorer(gt, class_name=cls, threshold=0.5)(pipe, te)
        assert at_half != pytest.approx(got)
