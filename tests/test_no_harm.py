"""The final score's race guarding every metric ``evaluate`` prints (``metrics``), the image
model it may weigh in, and both through model files, the frame path and ``fit --metrics``."""

import numpy as np
import pandas as pd
import pytest

from conftest import tampered_model_file
from valid_sklearn import FrameVerifier, label_detections, rescore_detections
from valid_sklearn.cli import main
from valid_sklearn.fusion import race_choice
from valid_sklearn.persistence import SavedModel
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.verifiers import HGBVerifier, mix_2d

D = ("easy", "moderate", "hard")


def _race(gains: dict) -> pd.DataFrame:
    """A race table: ``gains[(b, metric)]`` = the gains at Easy / Moderate / Hard."""
    rows = [
        {"class": "Car", "b": b, "metric": m, "difficulty": d, "gain": g, "gain_se": 0.0}
        for (b, m), per in gains.items()
        for d, g in zip(D, per)
    ]
    return pd.DataFrame(rows)


def test_a_candidate_that_lowers_any_guarded_metric_is_not_admitted():
    race = _race(
        {
            (0.5, "3d"): [0.2, 1.0, 0.8],
            (0.5, "2d"): [0.0, 0.3, 0.2],
            (1.0, "3d"): [0.4, 1.6, 1.2],
            (1.0, "2d"): [-0.5, 0.6, 0.5],  # p alone: best in 3D, a 2D Easy loss
        }
    )
    guarded = race_choice(race).set_index("class")
    assert guarded.loc["Car", "b"] == 0.5 and guarded.loc["Car", "value"] == pytest.approx(2 / 3)
    assert race_choice(race[race["metric"] == "3d"]).loc[0, "b"] == 1.0  # 3D alone
    assert race_choice(race, objective="2d").loc[0, "b"] == 0.5
    # every candidate lowers 2D: the LiDAR ranking (NaN), nothing demoted
    harm = race.assign(gain=np.where(race["metric"] == "2d", -0.4, race["gain"]))
    assert np.isnan(race_choice(harm).loc[0, "b"])
    with pytest.raises(ValueError, match="objective 'bev' was not raced"):
        race_choice(race, objective="bev")


def ted_fitted(kitti_val, det, y, weights, floors):
    """The default pipeline with Frustum-PointNets fitted on ``det``, the race's image
    variants set to ``weights`` (of ``p_2d``) and ``floors``."""
    from valid_sklearn.verifiers import _operating_point

    pipe = make_valid_pipeline(
        {"fpointnet": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        ground_truth=kitti_val.ground_truth,
        max_iter=30,
        random_state=1,
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_operating_point, "WEIGHTS_2D", weights)
        mp.setattr(_operating_point, "FLOORS_2D", floors)
        return pipe.fit(det, y)


@pytest.fixture(scope="module")
def ted(kitti_val):
    """TED-S with Frustum-PointNets on 900 val frames, the default race (every metric), its
    only weight of the image model 0.5: the image model in every ``p``."""
    frames = sorted(kitti_val.frames)[::4][:900]
    det = kitti_val.lidar["ted_s"]
    det = det[det["frame"].isin(frames)].reset_index(drop=True)
    y = label_detections(det, kitti_val.ground_truth)
    return det, y, ted_fitted(kitti_val, det, y, (0.5,), ())


def test_the_image_model_is_trained_on_the_2d_label_and_weighed_as_raced(kitti_val, ted):
    det, y, pipe = ted
    v = pipe.named_steps["verifier"]
    race = v.fusion_race_
    assert set(race["metric"]) == {"2d", "bev", "3d", "aos"}
    assert v.weight_2d_ == 0.5 and v.model_2d_ is not None
    assert (race["weight_2d"] == 0.5).all()
    X = pipe.named_steps["features"].transform(det)
    p_3d = v.model_.predict_proba(X)[:, 1]
    p_2d = v.model_2d_.predict_proba(X)[:, 1]
    np.testing.assert_array_equal(pipe.predict_proba(det)[:, 1], mix_2d(p_3d, p_2d, 0.5))
    # the image model learned the 2D label, which differs from the 3D one
    y_2d = label_detections(det, kitti_val.ground_truth, metric="2d")
    assert (y_2d != y).sum() > 100
    assert np.corrcoef(p_2d, y_2d)[0, 1] > np.corrcoef(p_2d, y)[0, 1]
    # 3D alone: no image model, a race of one metric
    three = make_valid_pipeline(
        {"fpointnet": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        ground_truth=kitti_val.ground_truth,
        max_iter=30,
        random_state=1,
        metrics=("3d",),
    ).fit(det, y)
    v3 = three.named_steps["verifier"]
    assert v3.weight_2d_ == 0.0 and v3.model_2d_ is None
    assert set(v3.fusion_race_["metric"]) == {"3d"}
    np.testing.assert_array_equal(three.predict_proba(det)[:, 1], v3.model_.predict_proba(
        three.named_steps["features"].transform(det))[:, 1])  # fmt: skip


def test_the_image_model_round_trips_through_files_and_frames(kitti_val, ted, tmp_path):
    det, y, pipe = ted
    path = tmp_path / "m.skops"
    SavedModel.from_pipeline(pipe).save(path)
    loaded = SavedModel.load(path)
    v = loaded.verifier
    assert v.weight_2d_ == 0.5 and tuple(v.metrics) == ("2d", "bev", "3d", "aos")
    assert loaded.fusion.endswith("; rejected demoted; p = p_3d**0.5 * p_2d**0.5")
    want = rescore_detections(pipe, det)
    cameras = {"fpointnet": kitti_val.cameras["fpointnet"]}
    got = loaded.rescore(det, cameras, kitti_val.image_sizes)
    pd.testing.assert_frame_equal(got, want)
    # one frame at a time: the same bits
    frame = det["frame"].iloc[0]
    cam = cameras["fpointnet"]
    one = FrameVerifier.load(path, image_sizes=kitti_val.image_sizes).verify(
        det[det["frame"] == frame], {"fpointnet": cam[cam["frame"] == frame]}
    )
    np.testing.assert_array_equal(
        one["score"].to_numpy(), want.loc[want["frame"] == frame, "score"].to_numpy()
    )

    # a weight without its image model is refused by field
    def drop_image(payload):
        payload.pop("model_2d")

    bad = tampered_model_file(tmp_path, SavedModel.from_pipeline(pipe), drop_image)
    with pytest.raises(ValueError, match="field 'model_2d': missing"):
        SavedModel.load(bad)

    # an image model without its weight would be silently ignored: refused by field
    def drop_weight(payload):
        payload["fitted"].pop("weight_2d_")

    bad = tampered_model_file(tmp_path, SavedModel.from_pipeline(pipe), drop_weight)
    with pytest.raises(ValueError, match="field 'weight_2d_': missing; expected the weight"):
        SavedModel.load(bad)

    # a damaged tree of the image model is named as that model's, not as the 3D model's
    def damage_image(payload):
        nodes = payload["model_2d"]._predictors[0][0].nodes
        nodes["feature_idx"][np.flatnonzero(nodes["is_leaf"] == 0)[-1]] = 10**6

    bad = tampered_model_file(tmp_path, SavedModel.from_pipeline(pipe), damage_image)
    with pytest.raises(
        ValueError, match=r"field 'model_2d'\._predictors\[0\]\[0\]\.nodes: expected split"
    ):
        SavedModel.load(bad)


def test_the_image_models_floor_keeps_a_box_right_in_the_image_above_the_wrong(
    kitti_val, ted, tmp_path
):
    """The race's other image variant: ``p = max(p_3d, k * p_2d)``, saved and refused by field."""
    det, y, _ = ted
    pipe = ted_fitted(kitti_val, det, y, (), (0.85,))
    v = pipe.named_steps["verifier"]
    assert (v.weight_2d_, v.floor_2d_) == (0.0, 0.85) and v.model_2d_ is not None
    assert (v.fusion_race_["floor_2d"] == 0.85).all()
    X = pipe.named_steps["features"].transform(det)
    p_3d = v.model_.predict_proba(X)[:, 1]
    p_2d = v.model_2d_.predict_proba(X)[:, 1]
    p = pipe.predict_proba(det)[:, 1]
    np.testing.assert_array_equal(p, np.maximum(p_3d, 0.85 * p_2d))
    # boxes the image model finds right and the 3D model wrong: lifted to 0.85 * p_2d
    lifted = 0.85 * p_2d > p_3d
    assert lifted.sum() > 100 and (p[lifted] > p_3d[lifted]).all()
    SavedModel.from_pipeline(pipe).save(tmp_path / "m.skops")
    loaded = SavedModel.load(tmp_path / "m.skops")
    assert loaded.verifier.floor_2d_ == 0.85
    assert loaded.fusion.endswith("; rejected demoted; p = max(p_3d, 0.85 * p_2d)")
    cameras = {"fpointnet": kitti_val.cameras["fpointnet"]}
    again = loaded.pipeline(det, cameras, kitti_val.image_sizes).predict_proba(det)[:, 1]
    np.testing.assert_array_equal(again, p)

    def drop_image(payload):
        payload.pop("model_2d")

    bad = tampered_model_file(tmp_path, SavedModel.from_pipeline(pipe), drop_image)
    with pytest.raises(ValueError, match="expected the image model that floor_2d_=0.85"):
        SavedModel.load(bad)

    def bad_floor(payload):
        payload["fitted"]["floor_2d_"] = 1.5

    bad = tampered_model_file(tmp_path, SavedModel.from_pipeline(pipe), bad_floor)
    with pytest.raises(ValueError, match="field 'floor_2d_'"):
        SavedModel.load(bad)


def test_a_model_without_a_floor_writes_no_floor_field(kitti_val, ted, tmp_path):
    """Files of models without the floor keep their bytes (the shipped model's among them)."""
    from skops.io import loads

    _, _, pipe = ted
    path = tmp_path / "m.skops"
    SavedModel.from_pipeline(pipe).save(path)
    trees = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]
    payload = loads(path.read_bytes(), trusted=trees)
    assert "floor_2d_" not in payload["verifier"]["fitted"]
    assert SavedModel.load(path).verifier.floor_2d_ == 0.0


def test_metrics_are_checked(kitti_val, ted):
    det, y, _ = ted
    v = HGBVerifier(max_iter=5, metrics=("3D",), ground_truth=kitti_val.ground_truth)
    pipe = make_valid_pipeline({}, kitti_val.image_sizes, verifier=v)
    with pytest.raises(ValueError, match=r"'metrics' parameter of HGBVerifier .* got \('3D',\)"):
        pipe.fit(det, y)


def test_fit_metrics_on_the_command_line(tmp_path, capsys, shared, val_frames):
    kitti = shared / "kitti"
    frames = tmp_path / "part.txt"
    frames.write_text("\n".join(val_frames[:300]))
    common = [
        "--lidar", str(kitti / "lidar" / "pointgnn_val.tar.gz"),
        "--camera", f"rgb={kitti / 'camera' / 'fpointnet_rgb_val.txt.gz'}",
        "--frames", str(frames), "--gt", str(kitti / "label_2.tar.gz"),
    ]  # fmt: skip
    model = tmp_path / "m.skops"
    assert main(["fit", *common, "--model", str(model), "--metrics", "3d", "bev"]) == 0
    v = SavedModel.load(model).verifier
    assert tuple(v.metrics) == ("3d", "bev") and v.weight_2d_ == 0 and v.model_2d_ is None
    capsys.readouterr()
    assert main(["fit", *common, "--model", str(model), "--overwrite", "--blend", "0.5",
                 "--metrics", "3d"]) == 2  # fmt: skip
    assert "--metrics guards the race" in capsys.readouterr().err


def test_a_class_nothing_helps_keeps_the_lidar_ranking_untouched(kitti_val):
    """Point-GNN with Frustum-PointNets on 300 frames, the MLP rejecting 2% of the real
    boxes and dropping them: every candidate lowers a guarded metric for Car, so nothing of
    Car is dropped and its ranking is the LiDAR's."""
    frames = sorted(kitti_val.frames)[:300]
    det = kitti_val.lidar["pointgnn"]
    det = det[det["frame"].isin(frames)].reset_index(drop=True)
    pipe = make_valid_pipeline(
        {"rgb": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        verifier="mlp",
        ground_truth=kitti_val.ground_truth,
        max_epochs=20,
        max_tp_loss=0.02,
        rejected="drop",
        random_state=0,
    ).fit(det, label_detections(det, kitti_val.ground_truth))
    v = pipe.named_steps["verifier"]
    choice = race_choice(v.fusion_race_).set_index("class")["b"]
    assert np.isnan(choice["Car"])  # what the race found on these frames
    assert v.fusion_b_["Car"] == 0.0 and v.class_thresholds_["Car"] == 0.0
    raced = v.fusion_race_.groupby("class")["threshold"].first()
    assert raced["Car"] > 0  # it raced with a real threshold
    out = rescore_detections(pipe, det)
    assert out["accepted"].all()
    np.testing.assert_array_equal(out["score"].to_numpy(), det["score"].to_numpy())
