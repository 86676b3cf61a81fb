"""One name for any detection input (``valid_sklearn.io.read_detections``): the grammar the
command line reads, reached from Python, giving what each format's own reader gives on the
real shared files."""

import pandas as pd
import pytest

from conftest import KITTI
from valid_sklearn.io import (
    KittiFormatError,
    read_coco_detections,
    read_detections,
    read_yolo_detections,
    write_coco_detections,
)


def test_each_format_by_prefix_or_name_reads_as_its_own_reader(
    pointgnn, ted_s, fpointnet, val_frames
):
    lidar = KITTI / "lidar"
    pd.testing.assert_frame_equal(read_detections(str(lidar / "pointgnn_val.tar.gz")), pointgnn)
    pd.testing.assert_frame_equal(read_detections(f"kitti:{lidar / 'pointgnn_val.tar.gz'}"),
                                  pointgnn)  # fmt: skip
    pd.testing.assert_frame_equal(read_detections(f"openpcdet:{lidar / 'ted_s_val.pkl'}"), ted_s)
    by_name = read_detections(str(KITTI / "camera" / "fpointnet_rgb_val.txt.gz"), val_frames)
    pd.testing.assert_frame_equal(by_name, fpointnet)


def test_coco_and_yolo_take_their_class_map(fpointnet, val_frames, image_sizes, tmp_path):
    first = val_frames[:40]
    cam = fpointnet[fpointnet["frame"].isin(first)]
    path = tmp_path / "cam.json"
    write_coco_detections(cam, path)
    want = read_coco_detections(path, frames=first)
    pd.testing.assert_frame_equal(read_detections(f"coco:{path}", first), want)
    assert set(want["type"]) == set(cam["type"].astype(str))
    with pytest.raises(KittiFormatError, match="YOLO results need class_map"):
        read_detections(f"yolo:{tmp_path}", first)
    folder = tmp_path / "yolo"
    folder.mkdir()
    (folder / f"{first[0]}.txt").write_text("0 0.5 0.5 0.2 0.1 0.9\n")
    got = read_detections(f"yolo:{folder}", first[:1], class_map={0: "Car"},
                          image_sizes=image_sizes)  # fmt: skip
    pd.testing.assert_frame_equal(
        got, read_yolo_detections(folder, image_sizes, {0: "Car"}, first[:1])
    )
    assert got["type"].tolist() == ["Car"] and len(got) == 1


def test_a_pickle_lacking_asked_frames_is_refused_by_count(val_frames):
    asked = [*val_frames[:3], "999990", "999991"]
    with pytest.raises(
        KittiFormatError,
        match=r"2 of the requested frames are not in the pickle \(999990, 999991\)",
    ):
        read_detections(str(KITTI / "lidar" / "ted_s_val.pkl"), asked)
    kept = read_detections(str(KITTI / "lidar" / "ted_s_val.pkl"), val_frames[:3])
    assert sorted(set(kept["frame"].astype(str))) <= list(val_frames[:3]) and len(kept) > 0
