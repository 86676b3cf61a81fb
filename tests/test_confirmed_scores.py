"""Confirmed scores (a label-free model's LiDAR score as the share of the detector's boxes the
camera confirms at that quantile): the match, the order kept, the density they ignore, and a
model reading them (fit, file, rescore, one frame at a time from its reference; the graph
reading the curves is tested on the shipped model, test_label_free_frames)."""

import warnings

import numpy as np
import pandas as pd
import pytest
from skops.io import dumps, loads

from valid_sklearn import FrameVerifier, kitti_evaluate
from valid_sklearn.frame_columns import iter_frames
from valid_sklearn.label_free import (
    QUANTILE_SHARE,
    camera_confirmed,
    pool_pairs,
    score_quantiles,
    with_confirmed,
)
from valid_sklearn.persistence import SavedModel
from valid_sklearn.pretrained import QUANTILE_SHARES, fit_label_free
from valid_sklearn.tables import ValidSklearnWarning


def _best_iou(lidar: pd.DataFrame, camera: pd.DataFrame) -> np.ndarray:
    """Each LiDAR box's best 2D IoU with a camera box of its class and frame, by a merge."""
    a = lidar[["frame", "type", "x1", "y1", "x2", "y2"]].reset_index(drop=True)
    a["row"] = np.arange(len(a))
    b = camera[["frame", "type", "x1", "y1", "x2", "y2"]]
    m = a.merge(b, on=["frame", "type"], suffixes=("", "_c"))
    w = (np.minimum(m.x2, m.x2_c) - np.maximum(m.x1, m.x1_c)).clip(lower=0)
    h = (np.minimum(m.y2, m.y2_c) - np.maximum(m.y1, m.y1_c)).clip(lower=0)
    inter = w * h
    union = (m.x2 - m.x1) * (m.y2 - m.y1) + (m.x2_c - m.x1_c) * (m.y2_c - m.y1_c) - inter
    best = (inter / union).groupby(m["row"]).max()
    return best.reindex(range(len(a)), fill_value=0.0).to_numpy()


def test_confirmed_is_the_best_same_class_match(kitti_val):
    det, cam = kitti_val.lidar["pointrcnn"], kitti_val.cameras["fpointnet"]
    got = camera_confirmed(det, cam)
    best = _best_iou(det, cam)
    near = np.abs(best - 0.5) < 1e-9  # a box on the threshold itself: float order decides
    np.testing.assert_array_equal(got[~near], best[~near] >= 0.5)
    assert 0.4 < got.mean() < 0.9  # the camera confirms many of PointRCNN's boxes, not all
    stricter = camera_confirmed(det, cam, iou_threshold=0.7)
    assert (stricter <= got).all() and stricter.sum() < got.sum()


def test_confirmed_scores_keep_each_class_order_and_the_share_confirmed(kitti_val):
    det, cam = kitti_val.lidar["pointrcnn"], kitti_val.cameras["fpointnet"]
    c = with_confirmed(det, cam)["score"].to_numpy()
    q = score_quantiles(det)
    hit = camera_confirmed(det, cam)
    types = det["type"].astype(str).to_numpy()
    for cls in ("Car", "Pedestrian", "Cyclist"):
        own = types == cls
        s = det["score"].to_numpy()[own]
        i, j = np.triu_indices(300, 1)
        a, b = s[:300], c[own][:300]
        assert (np.sign(a[i] - a[j]) == np.sign(b[i] - b[j])).all()
        # the isotonic fit keeps the class's share confirmed (its mean)
        rate = (c[own] - QUANTILE_SHARE * q[own]) / (1 - QUANTILE_SHARE)
        assert abs(rate.mean() - hit[own].mean()) < 1e-9
        assert np.all(np.diff(rate[np.argsort(q[own], kind="stable")]) >= -1e-12)
    want = kitti_evaluate(det, kitti_val.ground_truth)
    got = kitti_evaluate(det.assign(score=c), kitti_val.ground_truth)
    np.testing.assert_allclose(got["ap_r40"], want["ap_r40"], atol=1e-12)


def test_confirmed_scores_barely_move_when_weak_candidates_are_dropped(kitti_val):
    """The detector re-written with a higher score floor (its top 40% of Car boxes): every
    kept box's quantile moves by about 0.3, its confirmed score by QUANTILE_SHARE of that."""
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["type"] == "Car"].reset_index(drop=True)
    cam = kitti_val.cameras["fpointnet"]
    q = score_quantiles(det)
    top = q >= 0.6
    moved_q = np.abs(score_quantiles(det[top]) - q[top])
    full = with_confirmed(det, cam)["score"].to_numpy()[top]
    moved_c = np.abs(with_confirmed(det[top], cam)["score"].to_numpy() - full)
    assert np.median(moved_q) > 0.25
    assert np.median(moved_c) < 0.01 * np.median(moved_q) and moved_c.max() < 0.02


FRAMES = slice(None, None, 8)  # a training set of 450 frames
LIDARS, CAMERAS = ("pointgnn", "ted_s"), ("fpointnet",)


@pytest.fixture(scope="module")
def confirmed(kitti_val):
    """A label-free model of confirmed scores trained on Point-GNN and TED-S (Car only)."""
    frames = sorted(kitti_val.frames)[FRAMES][:450]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidSklearnWarning)
        return fit_label_free({k: kitti_val.lidar[k] for k in LIDARS},
                              {k: kitti_val.cameras[k] for k in CAMERAS},
                              kitti_val.ground_truth, kitti_val.image_sizes, frames,
                              lidar_3d=False, scores="confirmed", max_iter=20)  # fmt: skip


def test_a_model_of_confirmed_scores_fits_saves_and_rescores(kitti_val, confirmed, tmp_path):
    model = confirmed
    frames = sorted(kitti_val.frames)[FRAMES][:450]
    lidars = {k: kitti_val.lidar[k] for k in LIDARS}
    cameras = {k: kitti_val.cameras[k] for k in CAMERAS}
    assert model.features["scores"] == "confirmed" and model.label_free
    # the quantile's share: each of the grid raced on the held-out detectors, per class the
    # share its chosen rule gains most with
    race = model.features["reading_race"]
    share = model.features["quantile_share"]
    assert [(r["lidar_3d"], r["quantile_share"]) for r in race] == [
        (False, k) for k in QUANTILE_SHARES
    ]
    assert list(share) == ["Car"] and model.features["lidar_3d"] is False  # as asked
    gains = [r["gains"]["Car"] for r in race]
    best = [r for r in race if r["quantile_share"] == share["Car"]][0]["gains"]["Car"]
    assert len(set(gains)) > 1 and best == max(gains)
    model.save(tmp_path / "m.skops")
    loaded = SavedModel.load(tmp_path / "m.skops")
    assert loaded.features["scores"] == "confirmed"
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["frame"].isin(frames) & (det["type"] == "Car")].reset_index(drop=True)
    cam = cameras["fpointnet"]
    cam = cam[cam["frame"].isin(frames)]
    out = loaded.rescore(det, {"front": cam}, kitti_val.image_sizes, drop_rejected=False)
    again = model.rescore(det, {"front": cam}, kitti_val.image_sizes, drop_rejected=False)
    pd.testing.assert_frame_equal(out, again)
    np.testing.assert_array_equal(out["score_lidar"].to_numpy(), det["score"].to_numpy())
    # the final score is the Car rule's blend of the confirmed score, not of the quantile
    c = with_confirmed(det, cam, share=share)["score"].to_numpy()
    b = model.verifier.fusion_b_["Car"]
    ok = out["accepted"].to_numpy()
    kept = c[ok] ** (1 - b) * out["p_valid"].to_numpy()[ok] ** b
    np.testing.assert_allclose(out["score"].to_numpy()[ok], kept, rtol=1e-12)
    assert ok.sum() > 100 and ok.mean() < 1
    with pytest.raises(ValueError, match="scores='own'; expected 'quantile' or 'confirmed'"):
        pool_pairs(lidars, cameras, kitti_val.ground_truth, kitti_val.image_sizes, frames,
                   scores="own")  # fmt: skip
    with pytest.raises(ValueError, match=r"quantile_share=0; expected 'auto' or a number in"):
        fit_label_free(lidars, cameras, kitti_val.ground_truth, kitti_val.image_sizes, frames,
                       scores="confirmed", quantile_share=0)  # fmt: skip
    trees = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]
    for bad in (None, 0.1, {"Car": 0.0}, {"Car": 1.5}, {"Car": "0.1"}):  # checked on load
        payload = loads((tmp_path / "m.skops").read_bytes(), trusted=trees)
        if bad is None:
            del payload["features"]["quantile_share"]
        else:
            payload["features"]["quantile_share"] = bad
        (tmp_path / "bad.skops").write_bytes(dumps(payload))
        with pytest.raises(ValueError, match=r"bad.skops: field 'features.quantile_share'"):
            SavedModel.load(tmp_path / "bad.skops")


def test_every_frame_against_the_whole_set_is_the_sets_answer(kitti_val, confirmed, tmp_path):
    """The reference stores each class's confirmation curve: one frame at a time, every
    val frame of PointRCNN (its Pedestrian and Cyclist pass through) is what ``rescore``
    gives the whole set, bit for bit, and the curves travel in the file."""
    det, cam = kitti_val.lidar["pointrcnn"], kitti_val.cameras["fpointnet"]
    with pytest.raises(ValueError, match="ranks a detector's scores within its outputs"):
        FrameVerifier.from_saved(confirmed, image_sizes=kitti_val.image_sizes)
    car = det[det["type"] == "Car"]
    model = confirmed.with_reference(car, {"rgb": cam})
    curves = model.features["reference"]["confirmation"]
    assert list(curves) == ["Car"] and len(curves["Car"][0]) > 10
    model.save(tmp_path / "m.skops")
    verifier = FrameVerifier.load(tmp_path / "m.skops", image_sizes=kitti_val.image_sizes)
    whole = confirmed.rescore(car, {"rgb": cam}, kitti_val.image_sizes, drop_rejected=False)
    got = {c: [] for c in ("score", "p_valid", "accepted", "camera_iou")}
    with pytest.warns(ValidSklearnWarning, match="boxes of Cyclist, Pedestrian pass through"):
        for frame, boxes, cams in iter_frames(det, {"rgb": cam}):
            out = verifier.verify(boxes, cams, frame=frame)
            is_car = np.asarray(boxes["type"]) == "Car"
            assert np.isnan(out["p_valid"][~is_car]).all()
            for c in got:
                got[c].append(np.asarray(out[c])[is_car])
    for c, parts in got.items():
        np.testing.assert_array_equal(np.concatenate(parts), whole[c].to_numpy(), err_msg=c)
    assert whole["accepted"].mean() < 1
    # a file whose curves are not a curve, or missing, is refused by field
    trees = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]
    for change in ("drop", "decreasing"):
        payload = loads((tmp_path / "m.skops").read_bytes(), trusted=trees)
        reference = payload["features"]["reference"]
        if change == "drop":
            del reference["confirmation"]
        else:
            reference["confirmation"]["Car"][1] = reference["confirmation"]["Car"][1][::-1]
        (tmp_path / "bad.skops").write_bytes(dumps(payload))
        with pytest.raises(ValueError, match=r"bad.skops: field 'features.reference', field "
                                             r"'confirmation"):  # fmt: skip
            SavedModel.load(tmp_path / "bad.skops")
