"""The label-free model one frame at a time: given a reference of the detector's outputs,
a frame's answer is the result set's, bit for bit, and the reference travels in the file."""

import numpy as np
import pandas as pd
import pytest
from skops.io import dumps, loads

from conftest import graph_agrees_on_every_frame
from valid_sklearn import FrameVerifier, load_pretrained
from valid_sklearn.deploy import read_metadata, to_onnx
from valid_sklearn.frame_columns import iter_frames
from valid_sklearn.io import read_frame_list
from valid_sklearn.label_free import boxes_per_frame, quantiles_against, score_quantiles
from valid_sklearn.persistence import SavedModel
from valid_sklearn.tables import KittiFormatError, ValidSklearnWarning

COLUMNS = ["score", "score_lidar", "p_valid", "accepted", "camera", "camera_iou", "camera_score"]
TREES = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]


def _on(table, frames):
    return table[table["frame"].astype(str).isin(frames)]


def _per_frame(verifier, lidar, camera, name="rgb") -> dict:
    outs = [verifier.verify(boxes, cams, frame=frame)
            for frame, boxes, cams in iter_frames(lidar, {name: camera})]  # fmt: skip
    return {c: np.concatenate([o[c] for o in outs]) for c in COLUMNS}


@pytest.mark.parametrize(("lidar", "camera"), [("pointrcnn", "fpointnet"), ("ted_s", "yolo")])
def test_every_frame_against_the_whole_set_is_the_sets_answer(kitti_val, lidar, camera):
    det, cam = kitti_val.lidar[lidar], kitti_val.cameras[camera]
    model = load_pretrained().with_reference(det, {"rgb": cam})
    verifier = FrameVerifier.from_saved(model, image_sizes=kitti_val.image_sizes)
    whole = load_pretrained().rescore(det, {"rgb": cam}, kitti_val.image_sizes,
                                      drop_rejected=False)  # fmt: skip
    got = _per_frame(verifier, det, cam)
    for c in COLUMNS:
        np.testing.assert_array_equal(got[c], whole[c].to_numpy(), err_msg=c)
    assert set(got["camera"]) == {"rgb", "none"}  # the caller's camera, not the model's
    assert (got["score"] != got["score_lidar"]).mean() > 0.9  # verified, not passed through


def test_a_few_hundred_frames_of_reference_rank_every_other_frame(kitti_val, shared, tmp_path):
    kitti = shared / "kitti" / "splits"
    half_a = read_frame_list(kitti / "val_half_a.txt")[:300]
    half_b = read_frame_list(kitti / "val_half_b.txt")
    det, cam = kitti_val.lidar["pointrcnn"], kitti_val.cameras["yolo"]
    model = load_pretrained().with_reference(_on(det, half_a), {"front": _on(cam, half_a)})
    ref = model.features["reference"]
    cars = _on(det, half_a).query("type == 'Car'")["score"].to_numpy()
    np.testing.assert_array_equal(ref["lidar"]["Car"], np.sort(cars))
    # the reference's quantile of one of its own boxes is the set's
    types = _on(det, half_a)["type"].astype(str).to_numpy()
    np.testing.assert_array_equal(
        quantiles_against(types, _on(det, half_a)["score"].to_numpy(), ref["lidar"]),
        score_quantiles(_on(det, half_a)),
    )
    path = tmp_path / "with_reference.skops"
    model.save(path)
    verifier = FrameVerifier.load(path, image_sizes=kitti_val.image_sizes)
    assert verifier.camera_names == ["front"]
    test = _on(det, half_b)
    got = _per_frame(verifier, test, _on(cam, half_b), "front")
    batch = SavedModel.load(path).rescore(test, {"front": _on(cam, half_b)},
                                          kitti_val.image_sizes, drop_rejected=False)  # fmt: skip
    for c in COLUMNS:
        np.testing.assert_array_equal(got[c], batch[c].to_numpy(), err_msg=c)
    within = load_pretrained().rescore(test, {"front": _on(cam, half_b)}, kitti_val.image_sizes,
                                       drop_rejected=False)  # fmt: skip
    assert (within["score"].to_numpy() != got["score"]).any()  # ranked among the reference


def test_a_class_without_reference_passes_through_said_once(kitti_val):
    frames = kitti_val.frames[:200]
    det = _on(kitti_val.lidar["pointrcnn"], frames)
    cam = _on(kitti_val.cameras["fpointnet"], frames)
    cars = det[det["type"] == "Car"]
    model = load_pretrained().with_reference(cars, {"rgb": cam})  # no Pedestrian, Cyclist
    verifier = FrameVerifier.from_saved(model, image_sizes=kitti_val.image_sizes)
    with pytest.warns(ValidSklearnWarning, match="pass through unchanged") as said:
        got = _per_frame(verifier, det, cam)
    assert len([w for w in said if "pass through" in str(w.message)]) == 1
    car = np.concatenate(
        [b["type"] == "Car" for _, b, _ in iter_frames(det, {"rgb": cam})]
    )  # fmt: skip
    assert np.isnan(got["p_valid"][~car]).all() and got["accepted"][~car].all()
    np.testing.assert_array_equal(got["score"][~car], got["score_lidar"][~car])
    assert not np.isnan(got["p_valid"][car]).any()
    frame, boxes, cams = next(iter_frames(det, {"rgb": cam}))
    with pytest.raises(KittiFormatError, match=r"expected exactly \['rgb'\]"):
        verifier.verify(boxes, {"camera": cams["rgb"]}, frame=frame)


def test_the_reference_is_refused_where_it_cannot_serve(kitti_val, tmp_path):
    det, cam = kitti_val.lidar["pointgnn"], kitti_val.cameras["fpointnet"]
    with pytest.raises(ValueError, match="ranks a detector's scores within its outputs"):
        FrameVerifier.from_saved(load_pretrained(), image_sizes=kitti_val.image_sizes)
    with pytest.raises(ValueError, match="takes 1 camera"):
        load_pretrained().with_reference(det, {"a": cam, "b": cam})
    model = load_pretrained().with_reference(det, {"rgb": cam})
    path = tmp_path / "m.skops"
    model.save(path)
    for field, bad in [("lidar", {"Car": np.array([2.0, 1.0])}),
                       ("camera", {"Car": np.array([np.nan])}),
                       ("boxes_per_frame", {"Car": -1.0})]:  # fmt: skip
        payload = loads(path.read_bytes(), trusted=TREES)
        payload["features"]["reference"][field] = bad
        damaged = tmp_path / f"{field}.skops"
        damaged.write_bytes(dumps(payload))
        with pytest.raises(ValueError, match=rf"field 'features.reference', field '{field}"):
            SavedModel.load(damaged)


def test_a_dense_reference_trips_the_guard_once(kitti_val):
    frames = kitti_val.frames[:150]
    det = _on(kitti_val.lidar["pointrcnn"], frames)
    car = det[det["type"] == "Car"]
    weak = [car.assign(x1=car["x1"] + k, x2=car["x2"] + k, score=car["score"] / (10 * k))
            for k in range(1, 5)]  # weak copies around every Car: 29 a frame  # fmt: skip
    dense = pd.concat([det, *weak]).sort_values("frame", kind="stable").reset_index(drop=True)
    cam = _on(kitti_val.cameras["fpointnet"], frames)
    model = load_pretrained().with_reference(dense, {"rgb": cam})
    said = (
        rf"Car {boxes_per_frame(dense)['Car']:.1f} boxes a frame \(the teachers' frames: 1 to 15"
    )
    with pytest.warns(ValidSklearnWarning, match=said):
        verifier = FrameVerifier.from_saved(model, image_sizes=kitti_val.image_sizes)
    got = _per_frame(verifier, dense, cam)
    types = np.concatenate([b["type"] for _, b, _ in iter_frames(dense, {"rgb": cam})])
    cars = types == "Car"
    np.testing.assert_array_equal(got["score"][cars], got["score_lidar"][cars])
    assert got["accepted"][cars].all() and (got["score"][~cars] != got["score_lidar"][~cars]).any()
    with pytest.warns(ValidSklearnWarning, match=said):
        batch = model.rescore(dense, {"rgb": cam}, kitti_val.image_sizes, drop_rejected=False)
    np.testing.assert_array_equal(got["score"], batch["score"].to_numpy())


def test_the_graph_ranks_among_its_reference_as_python_does(kitti_val, shared, tmp_path):
    """The shipped model's graph ranks among the reference and reads each class's
    confirmation curve as numpy.interp does: every val frame agrees in both runtimes."""
    half_a = read_frame_list(shared / "kitti" / "splits" / "val_half_a.txt")[:300]
    det, cam = kitti_val.lidar["pointrcnn"], kitti_val.cameras["yolo"]
    ref = _on(det, half_a)
    ref = ref[ref["type"] != "Cyclist"]  # Cyclist passes through, in both runtimes
    model = load_pretrained().with_reference(ref, {"front": _on(cam, half_a)})
    python = FrameVerifier.from_saved(model, image_sizes=kitti_val.image_sizes)
    with pytest.warns(ValidSklearnWarning, match="boxes of Cyclist pass through"):
        parts = [python.verify(boxes, cams, frame=frame)
                 for frame, boxes, cams in iter_frames(det, {"front": cam})]  # fmt: skip
    graph = to_onnx(model, tmp_path / "as_saved.onnx")
    meta = read_metadata(graph)
    assert meta["cameras"] == ["front"] and meta["scores"] == "confirmed among the reference"
    assert meta["training"]["label_free"]["quantile_share"] == model.features["quantile_share"]
    assert meta["training"]["label_free"]["verified"] == ["Car", "Pedestrian"]
    cyclist = np.concatenate([p["type"] == "Cyclist" for p in parts])
    assert cyclist.sum() > 1000 and np.isnan(np.concatenate([p["p_valid"] for p in parts])[
        cyclist]).all()  # fmt: skip
    with pytest.warns(ValidSklearnWarning, match="boxes of Cyclist pass through"):
        graph_agrees_on_every_frame(python, det, {"front": cam}, kitti_val, parts, tmp_path)


def test_the_graph_keeps_what_the_guard_keeps(kitti_val, tmp_path):
    frames = kitti_val.frames[:150]
    det = _on(kitti_val.lidar["pointrcnn"], frames)
    car = det[det["type"] == "Car"]
    weak = [car.assign(x1=car["x1"] + k, x2=car["x2"] + k, score=car["score"] / (10 * k))
            for k in range(1, 5)]  # fmt: skip
    dense = pd.concat([det, *weak]).sort_values("frame", kind="stable").reset_index(drop=True)
    cam = _on(kitti_val.cameras["fpointnet"], frames)
    model = load_pretrained().with_reference(dense, {"rgb": cam})
    with pytest.warns(ValidSklearnWarning, match="Car .* boxes a frame"):
        python = FrameVerifier.from_saved(model, image_sizes=kitti_val.image_sizes)
    path = tmp_path / "guarded.onnx"
    python.to_onnx(path)
    with pytest.warns(ValidSklearnWarning, match=r"guard keeps the detector's scores of Car"):
        graph = FrameVerifier.load(path, image_sizes=kitti_val.image_sizes)
    for frame, boxes, cams in iter_frames(dense, {"rgb": cam}):
        want, got = python.verify(boxes, cams, frame=frame), graph.verify(boxes, cams, frame=frame)
        np.testing.assert_array_equal(got["accepted"], want["accepted"])
        np.testing.assert_allclose(got["score"], want["score"], rtol=0, atol=1e-12)
        car = boxes["type"] == "Car"
        np.testing.assert_array_equal(got["score"][car], boxes["score"][car])
