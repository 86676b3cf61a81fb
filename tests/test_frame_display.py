"""The per-frame view, drawn from a real verified frame."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from valid_sklearn import label_detections, rescore_detections  # noqa: E402
from valid_sklearn.pipeline import make_valid_pipeline  # noqa: E402
from valid_sklearn.report import FrameDisplay  # noqa: E402


@pytest.fixture(scope="module")
def verified(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:400])]
    cams = {"yolo": kitti_val.cameras["yolo"]}
    pipe = make_valid_pipeline(
        cams,
        kitti_val.image_sizes,
        ground_truth=kitti_val.ground_truth,
        max_iter=30,
        random_state=0,
    )
    pipe.fit(part, label_detections(part, kitti_val.ground_truth))
    return rescore_detections(pipe, lidar, drop_rejected=False), cams


def test_draws_every_box_of_the_frame_in_its_style(verified, kitti_val):
    rescored, cams = verified
    counts = rescored.groupby(rescored["frame"].astype(str))["accepted"].agg(["size", "sum"])
    frame = counts[(counts["size"] > counts["sum"]) & (counts["sum"] > 0)].index[0]
    disp = FrameDisplay.from_detections(
        rescored, kitti_val.ground_truth, frame, cams, kitti_val.image_sizes
    )
    img, bev = disp.axes_
    det = rescored[rescored["frame"].astype(str) == frame]
    gt = kitti_val.ground_truth[kitti_val.ground_truth["frame"].astype(str) == frame]
    rects = [p for p in img.patches if isinstance(p, Rectangle)]
    dashed = [p for p in rects if p.get_linestyle() == "--"]
    assert len(dashed) == (~det["accepted"]).sum()  # rejected LiDAR boxes, dashed
    assert len(rects) >= len(det) + len(gt)  # plus the matched camera boxes
    texts = sorted(t.get_text() for t in img.texts)
    assert texts == sorted(f"{p:.2f}" for p in det["p_valid"])
    own = gt["type"].isin(["Car", "Pedestrian", "Cyclist"]).sum()
    polys = [p for p in bev.patches if isinstance(p, Polygon)]
    others = gt[~gt["type"].isin(["Car", "Pedestrian", "Cyclist"])]
    with_3d = np.isfinite(others[["h", "w", "l", "x", "y", "z", "ry"]].to_numpy()).all(axis=1)
    assert len(polys) == own + len(det) + with_3d.sum()
    w, h = kitti_val.image_sizes.set_index("frame").loc[frame]
    assert img.get_xlim() == (0, w) and img.get_ylim() == (h, 0)  # image y points down
