"""The CLOCs-style pair fusion: its pair features against a plain loop on real frames, and
the estimator in the package's harness (rescoring, scorer, search, model files)."""

import numpy as np
import pytest
from sklearn.model_selection import GridSearchCV, GroupKFold

from valid_sklearn import KittiAPScorer, label_detections, rescore_detections
from valid_sklearn.geometry import iou_2d
from valid_sklearn.peers import (
    MAX_DISTANCE,
    SENTINEL,
    PairFusion,
    pair_features,
    pair_fusion_weights,
)
from valid_sklearn.persistence import SavedModel
from valid_sklearn.training import fit_model


@pytest.fixture(scope="module")
def part(kitti_val):
    lidar = kitti_val.lidar["pointrcnn"]  # three classes
    return lidar[lidar["frame"].isin(kitti_val.frames[:250])]


def _loop_pairs(lidar, cameras):
    """CLOCs' pairs written box by box, frame by frame, as its own code reads."""
    rows = []
    for i, (_, box) in enumerate(lidar.iterrows()):
        dist = np.hypot(box["x"], box["z"]) / MAX_DISTANCE
        found = []
        for k, cam in enumerate(cameras.values()):
            same = cam[(cam["frame"] == box["frame"]) & (cam["type"] == box["type"])]
            for _, c in same.iterrows():
                iou = iou_2d(
                    box[["x1", "y1", "x2", "y2"]].to_numpy(float)[None],
                    c[["x1", "y1", "x2", "y2"]].to_numpy(float)[None],
                )[0]
                if iou > 0:
                    onehot = [1.0 if j == k else 0.0 for j in range(len(cameras))]
                    found.append((i, [iou, box["score"], c["score"], dist, *onehot]))
        if not found:
            found = [(i, [SENTINEL, box["score"], SENTINEL, dist] + [0.0] * len(cameras))]
        rows += found
    return np.array([r for _, r in rows]), np.array([i for i, _ in rows])


def test_pair_features_equal_a_plain_loop_on_real_frames(kitti_val, part):
    lidar = part[part["frame"].isin(kitti_val.frames[:40])]
    got, owner = pair_features(lidar, kitti_val.cameras)
    want, want_owner = _loop_pairs(lidar, kitti_val.cameras)
    np.testing.assert_array_equal(owner, want_owner)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    alone = got[:, 0] == SENTINEL
    assert alone.any() and (~alone).any()  # both kinds of row occur on real frames
    assert (got[alone, 2] == SENTINEL).all() and (got[alone, 4:] == 0).all()
    # every LiDAR box has at least one row, and the rows of a box are contiguous
    assert set(owner) == set(range(len(lidar))) and (np.diff(owner) >= 0).all()


def test_ignore_band_weights(kitti_val, part):
    gt = kitti_val.ground_truth
    w = pair_fusion_weights(part, gt)
    y = label_detections(part, gt)
    loose = label_detections(part, gt, {"Car": 0.5, "Pedestrian": 0.3, "Cyclist": 0.3})
    np.testing.assert_array_equal(w == 0, (loose == 1) & (y == 0))
    assert (w[y == 1] == 1).all() and (w == 0).sum() > 20


def test_fits_rescore_score_search_and_round_trip(tmp_path, kitti_val, part):
    gt = kitti_val.ground_truth
    y = label_detections(part, gt)
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    fusion = PairFusion(cams, max_epochs=4, random_state=0)
    fusion.fit(part, y, sample_weight=pair_fusion_weights(part, gt))
    again = PairFusion(cams, max_epochs=4, random_state=0)
    again.fit(part, y, sample_weight=pair_fusion_weights(part, gt))
    s = fusion.predict_proba(part)[:, 1]
    np.testing.assert_array_equal(s, again.predict_proba(part)[:, 1])  # reproducible
    # its score replaces the LiDAR score; nothing is dropped at threshold 0
    out = rescore_detections(fusion, part)
    assert len(out) == len(part) and out.index.equals(part.index)
    np.testing.assert_allclose(out["score"], s)
    from sklearn.metrics import roc_auc_score

    assert roc_auc_score(y, s) > 0.8  # it learned which boxes are real
    ap = KittiAPScorer(gt)(fusion, part)
    assert 50 < ap <= 100
    search = GridSearchCV(
        PairFusion(cams, max_epochs=2, random_state=0),
        {"lr": [3e-4, 3e-3]},
        scoring=KittiAPScorer(gt),
        cv=GroupKFold(2),
    ).fit(part, y, groups=part["frame"].astype(str))
    assert search.best_params_["lr"] in (3e-4, 3e-3)
    # through a model file: same scores, refuses other cameras
    model = fit_model(
        part, cams, gt, kitti_val.image_sizes, method="clocs", max_epochs=3, random_state=0
    )
    path = tmp_path / "clocs.skops"
    model.save(path)
    loaded = SavedModel.load(path)
    a = model.rescore(part, cams, kitti_val.image_sizes)
    b = loaded.rescore(part, cams, kitti_val.image_sizes)
    np.testing.assert_array_equal(a["score"], b["score"])
    with pytest.raises(ValueError, match="trained with cameras"):
        loaded.rescore(part, {"yolo": kitti_val.cameras["yolo"]})


@pytest.mark.parametrize(
    "check",
    [
        "check_no_attributes_set_in_init",
        "check_get_params_invariance",
        "check_set_params",
        "check_parameters_default_constructible",
    ],
)
def test_applicable_sklearn_checks(check, kitti_val):
    """PairFusion reads box tables, not numeric matrices (as FeatureBuilder does): the
    construction and parameter checks apply, the ones feeding random matrices do not."""
    from sklearn.utils import estimator_checks

    getattr(estimator_checks, check)("PairFusion", PairFusion(kitti_val.cameras))
