"""The label-free model's guard: a class whose boxes a frame lie outside what the training
detectors wrote keeps the detector's scores, said with the numbers; the teachers never
trip it."""

import warnings

import numpy as np
import pandas as pd
import pytest
from skops.io import dumps, loads

from valid_sklearn import load_pretrained
from valid_sklearn.cli import main
from valid_sklearn.io import read_frame_list, read_kitti_detections, write_kitti_detections
from valid_sklearn.label_free import GUARD_PERCENTILES, boxes_per_frame
from valid_sklearn.persistence import SavedModel
from valid_sklearn.tables import ValidSklearnWarning

TREES = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]


@pytest.fixture(scope="module")
def half_b(shared):
    return read_frame_list(shared / "kitti" / "splits" / "val_half_b.txt")


def _on(table, frames):
    return table[table["frame"].astype(str).isin(frames)].reset_index(drop=True)


def _padded(det: pd.DataFrame, copies: int) -> pd.DataFrame:
    """A detector that writes weak candidates around each Car box (no NMS): each Car box
    again ``copies`` times, shifted by a third of its width, scored below every real box."""
    car = det[det["type"].astype(str) == "Car"]
    shifts = []
    for k in range(1, copies + 1):
        dx = (car["x2"] - car["x1"]) * (k / 3 if k % 2 else -k / 3)
        shifts.append(car.assign(x1=car["x1"] + dx, x2=car["x2"] + dx,
                                 x=car["x"] + k * 0.5, score=car["score"] * 0.1 / k))  # fmt: skip
    return pd.concat([det, *shifts], ignore_index=True)


def test_the_shipped_limits_are_the_teachers_frames(kitti_val, shared):
    half_a = read_frame_list(shared / "kitti" / "splits" / "val_half_a.txt")
    per_class: dict = {}
    for table in kitti_val.lidar.values():
        own = _on(table, half_a).assign(frame=lambda t: t["frame"].astype(str),
                                        type=lambda t: t["type"].astype(str))  # fmt: skip
        counts = pd.crosstab(own["frame"], own["type"])  # frames holding a box, zeros kept
        for cls in counts:
            per_class.setdefault(cls, []).append(counts[cls].to_numpy())
    limits = load_pretrained().features["density_limits"]
    assert sorted(limits) == sorted(per_class) == ["Car", "Cyclist", "Pedestrian"]
    for cls, parts in per_class.items():
        expected = np.percentile(np.concatenate(parts), GUARD_PERCENTILES)
        assert limits[cls] == expected.tolist()
    assert limits["Car"] == [1.0, 15.0]  # every teacher writes 4.3-6.1 Car boxes a frame


def test_the_teachers_on_unseen_frames_do_not_trip_it(kitti_val, half_b):
    model = load_pretrained()
    cam = _on(kitti_val.cameras["fpointnet"], half_b)
    for name in ("pointrcnn", "ted_s"):
        det = _on(kitti_val.lidar[name], half_b)
        with warnings.catch_warnings():
            warnings.simplefilter("error", ValidSklearnWarning)
            guarded = model.rescore(det, {"rgb": cam}, kitti_val.image_sizes)
        free = model.rescore(det, {"rgb": cam}, kitti_val.image_sizes, guard=False)
        pd.testing.assert_frame_equal(guarded, free)


def test_a_detector_with_many_weak_candidates_keeps_its_scores(kitti_val, half_b):
    det = _on(kitti_val.lidar["pointrcnn"], half_b[:300])
    dense = _padded(det, copies=4)
    density = boxes_per_frame(dense)
    assert density["Car"] > 15 >= boxes_per_frame(det)["Car"]
    cam = _on(kitti_val.cameras["fpointnet"], half_b[:300])
    model = load_pretrained()
    said = rf"Car {density['Car']:.1f} boxes a frame \(the teachers' frames: 1 to 15"
    with pytest.warns(ValidSklearnWarning, match=said) as record:
        out = model.rescore(dense, {"rgb": cam}, kitti_val.image_sizes, drop_rejected=False)
    assert sum("not trained on a detector like this" in str(w.message) for w in record) == 1
    assert "camera 'rgb'" in str(record[-1].message)
    assert len(out) == len(dense)
    car = (dense["type"].astype(str) == "Car").to_numpy()
    np.testing.assert_array_equal(out["score"].to_numpy()[car], dense["score"].to_numpy()[car])
    assert out["accepted"].to_numpy()[car].all() and out["p_valid"][car].notna().all()
    # Pedestrian and Cyclist, within their limits, are verified as ever
    free = model.rescore(dense, {"rgb": cam}, kitti_val.image_sizes, drop_rejected=False,
                         guard=False)  # fmt: skip
    np.testing.assert_array_equal(out["score"].to_numpy()[~car], free["score"].to_numpy()[~car])
    assert (out["score"].to_numpy()[~car] != dense["score"].to_numpy()[~car]).any()
    assert (free["score"].to_numpy()[car] != dense["score"].to_numpy()[car]).any()
    np.testing.assert_array_equal(out["p_valid"].to_numpy(), free["p_valid"].to_numpy())


def test_the_command_line_says_it_and_no_guard_lifts_it(tmp_path, capsys, kitti_val, half_b):
    frames = half_b[:100]
    dense = _padded(_on(kitti_val.lidar["pointrcnn"], frames), copies=4)
    write_kitti_detections(dense, tmp_path / "dense", frames=frames)
    cam = tmp_path / "cam"
    write_kitti_detections(_on(kitti_val.cameras["yolo"], frames), cam, frames=frames)
    args = ["verify", "--model", "pretrained:kitti", "--lidar", str(tmp_path / "dense"),
            "--camera", f"front={cam}"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "guarded")]) == 0
    err = capsys.readouterr().err
    assert "valid-sklearn verify: warning: the label-free model was not trained" in err
    assert "--no-guard" in err
    assert main([*args, "--out", str(tmp_path / "free"), "--no-guard"]) == 0
    assert "not trained on a detector like this" not in capsys.readouterr().err
    guarded = read_kitti_detections(tmp_path / "guarded")
    free = read_kitti_detections(tmp_path / "free")
    car = (guarded["type"] == "Car").to_numpy()
    given = read_kitti_detections(tmp_path / "dense")
    np.testing.assert_allclose(guarded["score"].to_numpy()[car], given["score"].to_numpy()[car])
    assert not np.allclose(free["score"].to_numpy()[car], given["score"].to_numpy()[car])


@pytest.mark.parametrize("limits", [{"Car": [15.0, 1.0]}, {"Car": [-1.0, 3.0]}, {"Car": 3.0}])
def test_a_model_file_with_bad_limits_is_refused_by_field(tmp_path, limits):
    path = tmp_path / "m.skops"
    load_pretrained().save(path)
    payload = loads(path.read_bytes(), trusted=TREES)
    payload["features"]["density_limits"] = limits
    path.write_bytes(dumps(payload))
    with pytest.raises(ValueError, match=r"m.skops: field 'features.density_limits'"):
        SavedModel.load(path)


def test_no_guard_is_refused_for_a_model_of_the_detectors_own_labels(tmp_path, capsys, kitti_val):
    from valid_sklearn import label_detections, make_valid_pipeline

    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:100])]
    pipe = make_valid_pipeline(
        {"rgb": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        max_iter=5,
        metrics=("3d",),
        ground_truth=kitti_val.ground_truth,
    )
    pipe.fit(part, label_detections(part, kitti_val.ground_truth))
    SavedModel.from_pipeline(pipe).save(tmp_path / "own.skops")
    args = ["verify", "--model", str(tmp_path / "own.skops"), "--no-guard",
            "--lidar", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--no-guard: only for a label-free model" in err and "own.skops" in err
    assert not (tmp_path / "out").exists()
