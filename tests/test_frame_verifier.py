"""The per-frame path: FrameVerifier's results equal rescore_detections' to the last bit on
every val frame of every shipped LiDAR, for the trees, the MLP, the CLOCs-style peer and the
no-camera control; bad frames are named; the flattened trees are scikit-learn's."""

import numpy as np
import pandas as pd
import pytest
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.preprocessing import StandardScaler

from conftest import graph_agrees_on_every_frame
from valid_sklearn import (
    FrameVerifier,
    label_detections,
    make_valid_pipeline,
    rescore_detections,
)
from valid_sklearn.frame_columns import iter_frames
from valid_sklearn.peers import PairFusion
from valid_sklearn.pipeline import VaLIDPipeline
from valid_sklearn.tables import KittiFormatError
from valid_sklearn.training import fit_model
from valid_sklearn.verifiers import _operating_point
from valid_sklearn.verifiers._trees import FlatTrees

CAMERA_COLUMNS = ("type", "x1", "y1", "x2", "y2", "score")
#: the columns whose values must agree bit for bit
COMPARED = ("score_lidar", "p_valid", "accepted", "score", "distance", "camera_iou")
COMPARED += ("camera_score", "camera")


def one_frame(data, name: str, frame: str, cameras=None):
    """A frame's LiDAR boxes and camera boxes as a perception stack hands them over."""
    cameras = data.cameras if cameras is None else cameras
    _, boxes, cams = next(iter_frames(data.lidar[name], cameras, frames=[frame]))
    return boxes, cams


def empty_camera():
    return {c: np.zeros(0) if c != "type" else np.zeros(0, dtype=object) for c in CAMERA_COLUMNS}


def fitted(kind: str, data, lidar: pd.DataFrame):
    """A small model of each kind, fitted on the first 300 val frames."""
    train = lidar[lidar["frame"].isin(data.frames[:300])]
    y = label_detections(train, data.ground_truth)
    cameras = {} if kind == "no_camera" else data.cameras
    if kind == "pair_fusion":
        return PairFusion(dict(cameras), max_epochs=2, random_state=0).fit(train, y)
    params = {"max_epochs": 3} if kind == "mlp" else {"max_iter": 20}
    pipe = make_valid_pipeline(
        cameras,
        data.image_sizes,
        verifier="mlp" if kind == "mlp" else "hgb",
        ground_truth=data.ground_truth,
        random_state=0,
        **params,
    )
    with pytest.MonkeyPatch.context() as mp:
        if kind == "hgb" and cameras:  # the image model in every p: both models walked
            mp.setattr(_operating_point, "WEIGHTS_2D", (0.5,))
            mp.setattr(_operating_point, "FLOORS_2D", ())
        if kind == "hgb_floor":  # the image model's floor in every p
            mp.setattr(_operating_point, "WEIGHTS_2D", ())
            mp.setattr(_operating_point, "FLOORS_2D", (0.5,))
        return pipe.fit(train, y)


@pytest.mark.parametrize("kind", ["hgb", "mlp", "pair_fusion", "no_camera"])
@pytest.mark.parametrize("name", ["pointgnn", "pointrcnn", "ted_s"])
def test_every_val_frame_equals_the_batch_bit_for_bit(kitti_val, name, kind, tmp_path):
    every_frame_equals_the_batch(kitti_val, name, kind, tmp_path)


def test_the_image_models_floor_frame_by_frame_and_in_the_graph(kitti_val, tmp_path):
    every_frame_equals_the_batch(kitti_val, "pointrcnn", "hgb_floor", tmp_path)


def every_frame_equals_the_batch(kitti_val, name: str, kind: str, tmp_path) -> None:
    data = kitti_val
    lidar = data.lidar[name]
    model = fitted(kind, data, lidar)
    batch = rescore_detections(model, lidar, drop_rejected=False, max_boxes=None)
    verifier = FrameVerifier(model, drop_rejected=False)
    cameras = {n: data.cameras[n] for n in verifier.camera_names}
    parts = [  # every val frame, the ones without a LiDAR box too
        verifier.verify(boxes, cams, frame=frame)
        for frame, boxes, cams in iter_frames(lidar, cameras, frames=data.frames)
    ]
    assert sum(len(p["score"]) for p in parts) == len(lidar)
    # frames in sorted order, rows in table order within each: the batch's own order
    order = np.lexsort((np.arange(len(lidar)), lidar["frame"].astype(str).to_numpy()))
    for column in COMPARED:
        if column not in batch.columns:
            continue
        got = np.concatenate([np.asarray(p[column]) for p in parts])
        want = batch[column].to_numpy()[order]
        assert np.array_equal(got, want), (name, kind, column)
    if kind == "hgb_floor":
        assert model.named_steps["verifier"].floor_2d_ == 0.5
        from valid_sklearn.deploy import read_metadata, to_onnx

        meta = read_metadata(to_onnx(model))
        assert meta["image_model"] == {"weight": 0.0, "floor": 0.5}
    if kind != "no_camera":  # the exported graph, on the same frames
        graph_agrees_on_every_frame(verifier, lidar, cameras, data, parts, tmp_path)


@pytest.fixture(scope="module")
def pointgnn_model(kitti_val):
    return fitted("hgb", kitti_val, kitti_val.lidar["pointgnn"])


def test_a_table_of_a_few_frames_takes_the_fast_path_with_the_same_results(
    kitti_val, pointgnn_model
):
    lidar = kitti_val.lidar["pointgnn"]
    whole = rescore_detections(pointgnn_model, lidar, max_boxes=None)  # the batch path
    few = lidar[lidar["frame"].isin(kitti_val.frames[2000:2060])]
    assert len(few) < 4096  # FAST_PATH_ROWS: the per-call set-up is skipped
    part = rescore_detections(pointgnn_model, few)
    assert np.array_equal(part["score"].to_numpy(), whole.loc[part.index, "score"].to_numpy())
    assert np.array_equal(part["camera"].to_numpy(), whole.loc[part.index, "camera"].to_numpy())
    one = lidar[lidar["frame"] == kitti_val.frames[2001]]
    alone = rescore_detections(pointgnn_model, one)
    assert np.array_equal(alone["p_valid"].to_numpy(), whole.loc[one.index, "p_valid"].to_numpy())


def test_dataframes_in_and_out_keep_the_rows_and_their_index(kitti_val, pointgnn_model):
    lidar, cams = kitti_val.lidar["pointgnn"], kitti_val.cameras
    frame = kitti_val.frames[1234]
    boxes = lidar[lidar["frame"] == frame]
    out = FrameVerifier(pointgnn_model).verify(
        boxes, {n: c[c["frame"] == frame] for n, c in cams.items()}
    )
    assert list(out.index) == list(boxes.index)
    assert isinstance(out["frame"].dtype, pd.CategoricalDtype)  # the input's columns as given
    want = rescore_detections(pointgnn_model, boxes)
    assert np.array_equal(out["score"].to_numpy(), want["score"].to_numpy())


def test_a_model_file_verifies_frames_as_the_saved_model_rescores(kitti_val, tmp_path):
    data = kitti_val
    lidar = data.lidar["pointrcnn"]
    train = lidar[lidar["frame"].isin(data.frames[:300])]
    cams = {"rgb": data.cameras["fpointnet"]}
    model = fit_model(train, cams, data.ground_truth, data.image_sizes, max_iter=20)
    model.save(tmp_path / "m.skops")
    test = lidar[lidar["frame"].isin(data.frames[300:400])]
    want = model.rescore(test, cams, data.image_sizes, drop_rejected=False)
    verifier = FrameVerifier.load(tmp_path / "m.skops", drop_rejected=False)
    sizes = data.image_sizes.set_index("frame")
    got = []
    for frame, boxes, rgb in iter_frames(test, cams, frames=sorted(set(test["frame"]))):
        size = tuple(sizes.loc[frame, ["width", "height"]])  # the stack knows its image
        got.append(verifier.verify(boxes, rgb, image_size=size)["score"])
    order = np.lexsort((np.arange(len(test)), test["frame"].astype(str).to_numpy()))
    assert np.array_equal(np.concatenate(got), want["score"].to_numpy()[order])
    with pytest.raises(KittiFormatError, match=r"frame 000001: no image size known"):
        verifier.verify({c: np.zeros(0) for c in CAMERA_COLUMNS}, {"rgb": empty_camera()},
                        frame=1)  # fmt: skip


def test_rejected_boxes_are_dropped_when_asked(kitti_val, pointgnn_model):
    boxes, cams = one_frame(kitti_val, "pointgnn", "000008")
    every = FrameVerifier(pointgnn_model).verify(boxes, cams, frame=8)  # the default demotes
    kept = FrameVerifier(pointgnn_model, drop_rejected=True).verify(boxes, cams, frame=8)
    assert len(every["score"]) == len(boxes["score"]) > len(kept["score"])
    assert np.array_equal(kept["score"], every["score"][every["accepted"]])
    assert np.array_equal(kept["x1"], boxes["x1"][every["accepted"]])


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda b: b.pop("x2"), r"frame 000008, lidar: missing column\(s\) 'x2'"),
        (
            lambda b: b.update(x2=b["x1"] - 1),
            r"frame 000008, lidar row 0, field 'x2': got .*; expected x2 >= x1",
        ),
        (
            lambda b: b.update(score=np.r_[b["score"][:-1], np.nan]),
            r"frame 000008, lidar row \d+, field 'score': got nan; expected a finite",
        ),
        (
            lambda b: b.update(h=b["h"][:-1]),
            r"frame 000008, lidar, field 'h': got \d+ values; expected \d+",
        ),
        (
            lambda b: b.update(y1=np.r_[["a"], b["y1"][1:]].astype(object)),
            r"frame 000008, lidar row 0, field 'y1': got 'a'; expected a number",
        ),
        (
            lambda b: b.update(type=np.r_[["Van"], b["type"][1:]]),
            r"frame 000008, lidar row 0, field 'type': got 'Van'; expected a class seen in fit",
        ),
        (  # the box columns agree among themselves, the class names do not
            lambda b: b.update(type=np.r_[b["type"], ["Car"]]),
            r"frame 000008, lidar, field 'type': got \d+ class names; expected \d+, one per box",
        ),
        (
            lambda b: b.update(frame=np.r_[["000011"], b["frame"][1:]]),
            r"lidar row 1, field 'frame': got '000008'; expected one frame per call",
        ),
    ],
)
def test_a_bad_frame_is_one_line_naming_frame_row_and_field(
    kitti_val, pointgnn_model, change, message
):
    boxes, cams = one_frame(kitti_val, "pointgnn", "000008")
    boxes = {**boxes, "frame": np.full(len(boxes["score"]), "000008")}
    change(boxes)
    with pytest.raises(KittiFormatError, match=message):
        FrameVerifier(pointgnn_model).verify(boxes, cams)


def test_the_cameras_must_be_the_models(kitti_val, pointgnn_model):
    boxes, _ = one_frame(kitti_val, "pointgnn", "000008")
    verifier = FrameVerifier(pointgnn_model)
    with pytest.raises(KittiFormatError, match=r"cameras \['fpointnet'\]; expected exactly"):
        verifier.verify(boxes, {"fpointnet": empty_camera()})
    bad_camera = {**empty_camera(), "score": np.zeros(1)}
    with pytest.raises(KittiFormatError, match=r"camera 'yolo', field 'score': got 1 values"):
        verifier.verify(boxes, {"fpointnet": empty_camera(), "yolo": bad_camera})
    with pytest.raises(KittiFormatError, match=r"image_size \(0, 375\); expected"):
        verifier.verify(boxes, {n: empty_camera() for n in verifier.camera_names},
                        image_size=(0, 375))  # fmt: skip
    with pytest.raises(TypeError, match="expected a fitted pipeline that starts with"):
        FrameVerifier(StandardScaler())


def test_steps_between_features_and_verifier_keep_the_features_evidence(kitti_val):
    data = kitti_val
    lidar = data.lidar["pointgnn"]
    train = lidar[lidar["frame"].isin(data.frames[:300])]
    y = label_detections(train, data.ground_truth)
    base = make_valid_pipeline(
        data.cameras, data.image_sizes, max_iter=20, ground_truth=data.ground_truth, random_state=0
    )
    pipe = VaLIDPipeline(
        [("features", base[0]), ("scale", StandardScaler()), ("verifier", base[-1])]
    ).fit(train, y)
    whole = rescore_detections(pipe, lidar, max_boxes=None)
    features = pd.DataFrame(pipe[0].transform(lidar), columns=pipe[0].get_feature_names_out())
    best = np.maximum(features["fpointnet_iou"], features["yolo_iou"]).to_numpy()
    assert np.array_equal(whole["camera_iou"].to_numpy(), best)  # not the scaled features
    assert whole["camera_iou"].max() <= 1.0
    frame = data.frames[500]
    boxes, cams = one_frame(data, "pointgnn", frame)
    got = FrameVerifier(pipe).verify(boxes, cams, frame=frame)
    rows = np.flatnonzero(lidar["frame"].to_numpy() == frame)
    assert np.array_equal(got["p_valid"], whole["p_valid"].to_numpy()[rows])
    assert np.array_equal(got["camera_iou"], whole["camera_iou"].to_numpy()[rows])


def test_flat_trees_walk_missing_values_as_scikit_learn_does():
    rng = np.random.RandomState(0)
    X = rng.normal(size=(2000, 5))
    y = (X[:, 0] + X[:, 1] > 0).astype(int)
    X[rng.rand(*X.shape) < 0.2] = np.nan  # some splits send missing values left, some right
    model = HistGradientBoostingClassifier(max_iter=30, random_state=0).fit(X, y)
    flat = FlatTrees(model)
    assert flat.missing_left.any() and not flat.missing_left.all()
    want = model.predict_proba(X)[:, 1]
    got = np.concatenate([flat.predict_p(X[i : i + 7]) for i in range(0, len(X), 7)])
    assert np.array_equal(got, want)
    # a second, shallower ensemble in the same walk (its leaves hold for the first's extra
    # steps): each answer is its own, bit for bit
    other = HistGradientBoostingClassifier(max_iter=10, max_depth=3, random_state=1)
    other = other.fit(X, X[:, 2] > 0)
    both = FlatTrees(model, other)
    assert both.depth == flat.depth > FlatTrees(other).depth
    joint = np.concatenate([both.predict_p(X[i : i + 7]) for i in range(0, len(X), 7)])
    assert np.array_equal(joint[:, 0], want)
    assert np.array_equal(joint[:, 1], other.predict_proba(X)[:, 1])
