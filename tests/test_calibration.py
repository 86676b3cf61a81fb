"""A LiDAR detector that writes 3D boxes only: KITTI calibration read as data, 3D boxes
projected into the image, OpenPCDet's ``boxes_lidar`` placed in the camera frame, and VaLID
through them (Python, per frame and on the command line), on the real val data."""

import pickle

import numpy as np
import pandas as pd
import pytest

from conftest import KITTI
from valid_sklearn import FrameVerifier, rescore_detections
from valid_sklearn.cli import main
from valid_sklearn.frame_columns import iter_frames
from valid_sklearn.io import read_kitti_calibration, read_kitti_detections, read_openpcdet_results
from valid_sklearn.io._projection import _corners
from valid_sklearn.projection import NEAR_PLANE, image_boxes, with_image_boxes
from valid_sklearn.tables import KittiFormatError
from valid_sklearn.training import fit_model

BOX = ["x1", "y1", "x2", "y2"]


@pytest.fixture(scope="module")
def calib():
    return read_kitti_calibration(KITTI / "calib.tar.gz")


def _in_front(table: pd.DataFrame) -> np.ndarray:
    """Rows whose 8 corners all lie in front of the near plane (no box crossing the camera)."""
    c = _corners(*(table[k].to_numpy(float) for k in ("h", "w", "l", "x", "y", "z", "ry")))
    return (c[..., 2] >= NEAR_PLANE).all(axis=1)


def test_every_training_frame_is_read_with_its_numbers(calib):
    import tarfile

    assert len(calib) == 7481 and calib.index.is_unique
    with tarfile.open(KITTI / "calib.tar.gz") as tf:
        text = tf.extractfile("calib/004688.txt").read().decode()
    rows = dict(line.split(":", 1) for line in text.splitlines() if line.strip())
    for key in ("P2", "R0_rect", "Tr_velo_to_cam"):
        want = [float(v) for v in rows[key].split()]
        got = calib.loc["004688", [f"{key}_{i}" for i in range(len(want))]].tolist()
        assert got == want, key


@pytest.mark.parametrize(
    "text, message",
    [
        ("P2: 1 2 x 4 5 6 7 8 9 10 11 12\n", r"line 1, field 'P2\[2\]': got 'x'; expected a"),
        ("P2: 1 2 3\n", r"line 1, field 'P2': got 3 numbers; expected 12 \(a 3x4 matrix"),
        ("P2: " + "1 " * 12 + "\nR0_rect: " + "1 " * 9 + "\n", "field 'Tr_velo_to_cam': missing"),
        ("P2: " + "1 " * 11 + "inf\n", r"field 'P2\[11\]': got 'inf'; expected a number"),
    ],
)
def test_a_bad_calibration_file_names_file_line_and_field(tmp_path, text, message):
    (tmp_path / "000007.txt").write_text(text)
    with pytest.raises(KittiFormatError, match=message) as info:
        read_kitti_calibration(tmp_path)
    assert str(tmp_path / "000007.txt") in str(info.value)


def test_the_projection_is_pointrcnns_own_2d_box(kitti_val, calib):
    det = kitti_val.lidar["pointrcnn"]
    proj = with_image_boxes(det, calib, kitti_val.image_sizes, replace=True)
    diff = np.abs(proj[BOX].to_numpy() - det[BOX].to_numpy())
    front = _in_front(det)
    assert front.sum() == len(det) - 124  # boxes that cross the camera plane
    # mmdetection3d clips to [0, width] x [0, height], KITTI's tools (and this projection)
    # to width - 1 and height - 1: exactly one pixel at a clipped edge, else float32 digits
    assert diff[front].max() <= 1.0 + 1e-3
    assert np.median(diff[front]) < 0.001 and np.quantile(diff[front][:, :2], 0.99) < 0.01
    # a box that crosses the camera plane is cut at the near plane here; mmdetection3d
    # projects the corners behind the camera through the pinhole (mirrored): its boxes then
    # cover most of the image
    crossing = det[~front]
    assert (crossing["x2"] - crossing["x1"]).median() > 1000
    assert ((proj["x2"] - proj["x1"])[~front]).median() < 200


def test_the_projection_is_ted_s_own_2d_box_but_for_its_small_box_tweak(kitti_val, calib):
    det = kitti_val.lidar["ted_s"]
    proj = with_image_boxes(det, calib, kitti_val.image_sizes, replace=True)
    front = _in_front(det)
    diff = proj[BOX].to_numpy()[front] - det[BOX].to_numpy()[front]
    # OpenPCDet divides by the rectified depth, not by P2's third row (depth + 0.0027 m):
    # its boxes sit a tenth of a pixel further from the principal point at most
    assert np.quantile(np.abs(diff[:, :3]), 0.99) < 0.5 and np.median(np.abs(diff)) < 0.05
    # TED-S writes the boxes of small cars (under 25 px as projected) 2 px taller at the
    # bottom (y2), so that they count at Moderate (25 px): its result, not the geometry
    taller = np.abs(diff[:, 3] + 2.01) < 0.05
    height = (proj["y2"] - proj["y1"]).to_numpy()[front]  # as projected
    assert 1400 < taller.sum() < 1500 and height[taller].max() < 25.01
    assert np.quantile(np.abs(diff[~taller, 3]), 0.99) < 0.5


def test_point_gnns_boxes_are_its_own_projection(kitti_val, calib):
    det = kitti_val.lidar["pointgnn"]
    proj = with_image_boxes(det, calib, kitti_val.image_sizes, replace=True)
    diff = proj[BOX].to_numpy() - det[BOX].to_numpy()
    # Point-GNN's 2D boxes sit 1.5 px to the left of P2's projection (median, x1 and x2
    # alike, up to 11 px), its heights agree: a horizontal offset of its own projection
    assert 1.3 < np.median(diff[:, 0]) < 1.6 and 1.3 < np.median(diff[:, 2]) < 1.6
    assert np.quantile(np.abs(diff[:, [1, 3]]), 0.99) < 1.01


def test_a_box_wholly_behind_the_camera_is_refused_and_one_crossing_it_is_cut():
    P2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    args = [np.array([v]) for v in (1.5, 1.6, 3.9, 0.0, 1.7, -5.0, 0.0)]
    with pytest.raises(KittiFormatError, match=r"row 0: the 3D box .* lies wholly behind"):
        image_boxes(*args, P2, 1242, 375)
    args[5] = np.array([1.0])  # its length along z: from 0.95 m behind to 2.95 m ahead
    crossing = image_boxes(*args[:6], np.array([np.pi / 2]), P2, 1242, 375)
    assert np.isfinite(crossing).all() and crossing[0, 3] == 374  # its near end at the bottom
    assert 0 <= crossing[0, 0] < crossing[0, 2] <= 1241 and 0 <= crossing[0, 1] < 374


@pytest.fixture(scope="module")
def lidar_only(tmp_path_factory):
    """TED-S's real result with ``bbox``, ``location``, ``dimensions`` and ``rotation_y``
    removed: ``boxes_lidar`` kept, as OpenPCDet writes for other datasets."""
    entries = pickle.loads((KITTI / "lidar" / "ted_s_val.pkl").read_bytes())
    for entry in entries:
        for key in ("bbox", "location", "dimensions", "rotation_y"):
            del entry[key]
    path = tmp_path_factory.mktemp("lidar_only") / "ted_s_boxes_lidar_only.pkl"
    path.write_bytes(pickle.dumps(entries))
    return path


def test_boxes_lidar_become_the_detectors_own_camera_boxes(kitti_val, calib, lidar_only):
    with pytest.raises(KittiFormatError, match="'boxes_lidar' without 'bbox'; expected the"):
        read_openpcdet_results(lidar_only)
    placed = read_openpcdet_results(
        lidar_only, calib, kitti_val.image_sizes, lidar_origin="bottom"
    )
    given = kitti_val.lidar["ted_s"]
    assert len(placed) == len(given)
    for col in ("h", "w", "l", "x", "y", "z", "ry", "score"):  # float32 in the file
        np.testing.assert_allclose(placed[col], given[col], rtol=0, atol=2e-5, err_msg=col)
    # OpenPCDet's z is the box centre: TED-S's boxes_lidar sit at the bottom instead
    centre = read_openpcdet_results(lidar_only, calib, kitti_val.image_sizes)
    np.testing.assert_allclose(centre["y"] - given["y"], given["h"] / 2, atol=1e-3)  # tilt


def test_valid_through_projected_boxes_verifies_as_on_the_same_boxes_given(
    kitti_val, calib, lidar_only, tmp_path
):
    data = kitti_val
    placed = read_openpcdet_results(lidar_only, calib, data.image_sizes, lidar_origin="bottom")
    given = with_image_boxes(data.lidar["ted_s"], calib, data.image_sizes, replace=True)
    cams = {"rgb": data.cameras["fpointnet"]}
    train = placed["frame"].isin(data.frames[:400]).to_numpy()
    model = fit_model(placed[train], cams, data.ground_truth, data.image_sizes, max_iter=20,
                      metrics=("3d",))  # fmt: skip
    pipe = model.pipeline(placed, cams, data.image_sizes)
    a = rescore_detections(pipe, placed[~train], drop_rejected=False)
    b = rescore_detections(pipe, given[~train], drop_rejected=False)
    np.testing.assert_allclose(a["p_valid"], b["p_valid"], rtol=0, atol=1e-6)
    assert (a["accepted"] == b["accepted"]).mean() > 0.999
    # per frame: a frame's boxes without x1 .. y2 projected through its own P2
    verifier = FrameVerifier(pipe, calibration=calib, drop_rejected=False)
    lidar = placed.drop(columns=BOX)
    frames = data.frames[400:460]
    for frame, boxes, cameras in iter_frames(placed, cams, frames=frames):
        del boxes["x1"], boxes["y1"], boxes["x2"], boxes["y2"]
        got = verifier.verify(boxes, cameras, frame=frame)
        want = a[a["frame"] == frame]
        assert np.array_equal(got["score"], want["score"].to_numpy()), frame
    with pytest.raises(KittiFormatError, match="no 2D box and no column 'ry'"):
        verifier.verify(lidar.drop(columns="ry").iloc[:2], {"rgb": cams["rgb"].iloc[:0]},
                        frame=lidar["frame"].iloc[0])  # fmt: skip
    # the command line: --calib places them, and verify writes what the pipeline scores
    model_file = tmp_path / "m.skops"
    model.save(model_file)
    (tmp_path / "frames.txt").write_text("\n".join(frames) + "\n")
    argv = ["verify", "--model", str(model_file), "--lidar", f"openpcdet:{lidar_only}",
            "--calib", str(KITTI / "calib.tar.gz"), "--lidar-origin", "bottom",
            "--camera", f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}",
            "--frames", str(tmp_path / "frames.txt"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    written = read_kitti_detections(tmp_path / "out")
    want = a[a["frame"].isin(frames)].sort_values(["frame"], kind="stable")
    np.testing.assert_allclose(written["score"], want["score"], rtol=1e-9)
    assert main([*argv[:4], f"openpcdet:{lidar_only}", *argv[9:], "--overwrite"]) == 2
