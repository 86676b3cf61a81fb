"""Real data for the tests: ``../shared`` beside the checkout (CI always has it)."""

from pathlib import Path

import pandas as pd
import pytest

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.io import (
    read_frame_list,
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
    read_openpcdet_results,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITTI = SHARED / "kitti"
REFERENCE = SHARED / "reference" / "official_devkit"


@pytest.fixture(scope="session")
def shared() -> Path:
    if not KITTI.is_dir() or not REFERENCE.is_dir():
        pytest.fail(
            f"the real KITTI data is missing: expected {KITTI} and {REFERENCE} "
            "(../shared beside the checkout)"
        )
    return SHARED


@pytest.fixture(scope="session")
def val_frames(shared):
    return read_frame_list(KITTI / "splits" / "val.txt")


@pytest.fixture(scope="session")
def gt_val(shared, val_frames):
    return read_kitti_labels(KITTI / "label_2.tar.gz", frames=val_frames)


@pytest.fixture(scope="session")
def pointgnn(shared):
    return read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz")


@pytest.fixture(scope="session")
def pointrcnn(shared):
    return read_kitti_detections(KITTI / "lidar" / "pointrcnn_val.tar.gz")


@pytest.fixture(scope="session")
def ted_s(shared):
    return read_openpcdet_results(KITTI / "lidar" / "ted_s_val.pkl")


@pytest.fixture(scope="session")
def fpointnet(shared, val_frames):
    return read_frame_list_detections(
        KITTI / "camera" / "fpointnet_rgb_val.txt.gz", frames=val_frames
    )


@pytest.fixture(scope="session")
def yolo(shared, val_frames):
    return read_kitti_detections(KITTI / "camera" / "yolo_2d.tar.gz", frames=val_frames)


@pytest.fixture(scope="session")
def image_sizes(shared):
    return read_image_sizes(KITTI / "image_sizes.txt")


@pytest.fixture(scope="session")
def kitti_val():
    return load_kitti_val()


def frames_subset(data, frames):
    """The embedded data restricted to ``frames`` (every table, and the frames it knows)."""
    from sklearn.utils import Bunch

    frames = sorted(frames)

    def cut(table):
        table = table[table["frame"].astype(str).isin(frames)].copy()
        table["frame"] = table["frame"].astype(str).astype(pd.CategoricalDtype(frames))
        return table

    return Bunch(
        ground_truth=cut(data.ground_truth),
        lidar={k: cut(v) for k, v in data.lidar.items()},
        cameras={k: cut(v) for k, v in data.cameras.items()},
        image_sizes=data.image_sizes[data.image_sizes["frame"].isin(frames)],
        frames=frames,
        DESCR=data.DESCR,
    )


def tampered_model_file(tmp_path, model, change):
    """``model`` saved, its verifier's payload changed by ``change``, written back."""
    from skops.io import dumps, loads

    path = tmp_path / "m.skops"
    model.save(path)
    # the trees' node arrays: checked by the package's own loader, not by this helper
    trees = ["sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor"]
    payload = loads(path.read_bytes(), trusted=trees)
    change(payload["verifier"])
    path.write_bytes(dumps(payload))
    return path


def graph_agrees_on_every_frame(verifier, lidar, cameras, data, parts, tmp_path):
    """The exported graph against ``verifier``'s per-frame ``parts`` (every val frame):
    onnxruntime's answers equal the Python path's on every frame: ``accepted``, the
    camera evidence and every passed-through column exactly, ``p_valid`` and ``score`` to
    1e-12 (its exp, sin and pow are not the C library's); onnx's reference evaluator, a
    second runtime, agrees on a frame, the frame without its LiDAR boxes, without its camera
    boxes, and without either."""
    import numpy as np
    from onnx.reference import ReferenceEvaluator

    from valid_sklearn import FrameVerifier
    from valid_sklearn.frame_columns import iter_frames

    path = tmp_path / "m.onnx"
    graph = verifier.to_onnx(path)
    onnx_verifier = FrameVerifier.load(path, image_sizes=data.image_sizes, drop_rejected=False)
    replay = iter_frames(lidar, cameras, frames=data.frames)
    answers = [onnx_verifier.verify(boxes, cams, frame=f) for f, boxes, cams in replay]
    assert [set(a) for a in answers] == [set(p) for p in parts]
    for column in parts[0]:
        got = np.concatenate([a[column] for a in answers])
        want = np.concatenate([p[column] for p in parts])
        if column in ("p_valid", "score"):
            assert np.allclose(got, want, rtol=0, atol=1e-12, equal_nan=True), column
        else:  # NaN passed through is NaN
            assert np.array_equal(got, want, equal_nan=want.dtype.kind == "f"), column
    reference = ReferenceEvaluator(graph)
    frame, boxes, cams = next(iter_frames(lidar, cameras, frames=data.frames[3000:]))
    none = {c: v[:0] for c, v in boxes.items()}
    blind = {name: {c: v[:0] for c, v in cam.items()} for name, cam in cams.items()}
    for lidar_boxes, camera_boxes in ((boxes, cams), (none, cams), (boxes, blind), (none, blind)):
        want = verifier.verify(lidar_boxes, camera_boxes, frame=frame)
        feeds = onnx_verifier.inputs(lidar_boxes, camera_boxes, frame=frame)
        p, accepted, score = reference.run(["p_valid", "accepted", "score"], feeds)
        assert len(p) == len(want["p_valid"]) and np.array_equal(accepted, want["accepted"])
        assert np.allclose(p, want["p_valid"], rtol=0, atol=1e-12, equal_nan=True), frame
        assert np.allclose(score, want["score"], rtol=0, atol=1e-12), frame
