import gzip
import shutil
import tarfile
import zipfile

import numpy as np
import pandas as pd
import pytest

from conftest import KITTI
from valid_sklearn.io import (
    KittiFormatError,
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
    write_kitti_detections,
)
from valid_sklearn.io._kitti import frame_lines, kitti_lines
from valid_sklearn.tables import COLUMNS, known_frames

LABEL = "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n"
RESULT = "Car -1 -1 0 389.5 183.0 420.3 202.6 1.47 1.53 4.19 -16.58 2.33 58.62 1.51 4.1\n"


def test_real_counts(gt_val, pointgnn, fpointnet, yolo, image_sizes):
    counts = gt_val["type"].value_counts()
    assert (counts["Car"], counts["Pedestrian"], counts["Cyclist"]) == (14385, 2280, 893)
    assert counts["DontCare"] > 0 and counts["Van"] > 0  # kept, as the evaluation needs
    assert len(pointgnn) == 16057 and len(known_frames(pointgnn)) == 3769
    # 266 Point-GNN files are empty: their frames are known all the same
    assert len(known_frames(pointgnn)) - pointgnn["frame"].nunique() == 266
    assert len(fpointnet) == 29789 and fpointnet["frame"].nunique() == 3764
    missing = sorted(set(known_frames(fpointnet)) - set(fpointnet["frame"].astype(str)))
    assert missing == ["000499", "001019", "005474", "005699", "007115"]
    assert len(yolo) == 111896 and len(image_sizes) == 7481
    assert set(map(tuple, image_sizes[["width", "height"]].drop_duplicates().to_numpy())) == {
        (1242, 375),
        (1224, 370),
        (1238, 374),
        (1241, 376),
    }


def test_placeholders_become_nan(pointgnn, yolo, gt_val):
    assert yolo[["h", "w", "l", "x", "y", "z", "ry", "alpha"]].isna().all().all()
    assert (pointgnn["alpha"] == 0).all() and pointgnn["truncated"].isna().all()
    dc = gt_val[gt_val["type"] == "DontCare"]
    assert dc[["x", "y", "z", "h", "ry"]].isna().all().all()
    assert (
        dc["alpha"] == -10
    ).all()  # ground-truth alpha stays as written, as the devkit reads it
    assert gt_val["score"].isna().all()


def test_first_rows_match_the_files(pointgnn, fpointnet):
    row = pointgnn.iloc[0]
    assert row["frame"] == "000001" and row["x1"] == 389.46364899032653
    assert (row["h"], row["w"], row["l"]) == (1.4711537, 1.5288503, 4.192209)  # h, w, l kept
    assert row["score"] == 4.10767303327915
    first = fpointnet.iloc[0]
    assert (first["frame"], first["type"], first["score"]) == ("000001", "Car", 0.998467)
    assert fpointnet["x1"].min() < 0  # not clipped, kept as given


def test_folder_zip_and_tar_agree(tmp_path, gt_val):
    frames = ["000001", "000002", "000004"]
    with tarfile.open(KITTI / "label_2.tar.gz") as tf:
        tf.extractall(
            tmp_path, members=[tf.getmember(f"label_2/{f}.txt") for f in frames], filter="data"
        )
    folder = tmp_path / "label_2"
    with zipfile.ZipFile(tmp_path / "labels.zip", "w") as zf:
        for f in frames:
            zf.write(folder / f"{f}.txt", f"training/label_2/{f}.txt")
    a = read_kitti_labels(folder)
    b = read_kitti_labels(tmp_path / "labels.zip")
    c = read_kitti_labels(KITTI / "label_2.tar.gz", frames=frames)
    pd.testing.assert_frame_equal(a, b)
    pd.testing.assert_frame_equal(a, c)
    expected = gt_val[gt_val["frame"].isin(frames)].reset_index(drop=True)
    np.testing.assert_array_equal(a["x1"], expected["x1"])


def test_round_trip_real_detections(tmp_path, pointgnn):
    paths = write_kitti_detections(pointgnn, tmp_path / "data")
    assert len(paths) == 3769
    assert sum(p.stat().st_size == 0 for p in paths) == 266
    back = read_kitti_detections(tmp_path / "data")
    pd.testing.assert_frame_equal(back, pointgnn)


def test_round_trip_camera_placeholders(tmp_path, yolo):
    part = yolo[yolo["frame"].isin(["000001", "000002"])]
    write_kitti_detections(part, tmp_path, frames=["000001", "000002"])
    line = (tmp_path / "000001.txt").read_text().splitlines()[0]
    assert line.split()[8:15] == ["-1.0", "-1.0", "-1.0", "-1000.0", "-1000.0", "-1000.0", "-10.0"]
    back = read_kitti_detections(tmp_path)
    np.testing.assert_array_equal(
        back[list(COLUMNS[2:])].to_numpy(), part[list(COLUMNS[2:])].to_numpy()
    )


@pytest.mark.parametrize("name", ["pointgnn", "pointrcnn", "yolo"])
def test_frame_text_is_the_tables_text(request, name):
    # the stream's per-frame writer spells every real box as the table writer does
    table = request.getfixturevalue(name)
    columns = {c: table[c].to_numpy() for c in COLUMNS[2:]}
    columns["score"] = columns["score"].copy()
    columns["score"][::97] = np.nan  # a blank, as pandas leaves it
    text = frame_lines(table["type"].to_numpy(dtype=str), columns)
    blanked = table.assign(score=columns["score"])
    assert text == "".join(kitti_lines(blanked))
    assert text.count("\n") == len(table) and text.count(" \n") == len(range(0, len(table), 97))


def test_write_refuses_boxes_outside_frames(tmp_path, pointgnn):
    with pytest.raises(KittiFormatError, match="frame 000001 has boxes but is not among"):
        write_kitti_detections(pointgnn.head(3), tmp_path, frames=["000002"])


def _folder(tmp_path, files):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def test_blank_lines_are_fine(tmp_path):
    d = _folder(tmp_path, {"000001.txt": "\n" + RESULT + "  \n" + RESULT + "\n\n"})
    assert len(read_kitti_detections(d)) == 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (RESULT.replace(" 4.1\n", "\n"), r"000001.txt line 2: got 15 fields; expected 16"),
        (
            RESULT.replace("389.5", "abc"),
            r"000001.txt line 2, field 'x1': got 'abc'; expected a number",
        ),
        (
            RESULT.replace("389.5", "nan"),
            r"000001.txt line 2, field 'x1': got 'nan'; expected a number",
        ),
        (RESULT.replace("420.3", "300.0"), r"000001.txt line 2, field 'x2'.*expected x2 >= x1"),
        (RESULT.replace(" 4.1\n", " inf\n"), r"line 2, field 'score'.*finite detection score"),
    ],
)
def test_bad_result_lines_name_file_line_field(tmp_path, text, match):
    d = _folder(tmp_path, {"000001.txt": RESULT + text})
    with pytest.raises(KittiFormatError, match=match):
        read_kitti_detections(d)


def test_label_column_count(tmp_path):
    d = _folder(tmp_path, {"000003.txt": LABEL + LABEL.replace("\n", " 0.5\n")})
    with pytest.raises(KittiFormatError, match=r"000003.txt line 2: got 16 fields; expected 15"):
        read_kitti_labels(d)


def test_missing_frame_and_path(tmp_path):
    d = _folder(tmp_path, {"000001.txt": LABEL})
    with pytest.raises(KittiFormatError, match=r"no file for frame 000002.*expected 000002.txt"):
        read_kitti_labels(d, frames=["000001", "000002"])
    with pytest.raises(KittiFormatError, match="no such file or folder"):
        read_kitti_labels(tmp_path / "nope")
    with pytest.raises(KittiFormatError, match="no NNNNNN.txt file found"):
        read_kitti_labels(
            _folder(tmp_path / "empty" if (tmp_path / "empty").mkdir() is None else tmp_path, {})
        )


def test_frame_list_format(tmp_path):
    f = tmp_path / "rgb.txt.gz"
    f.write_bytes(
        gzip.compress(b"img/000004.png 1 0.5 1 2 30 40\nimg/000004.png 3 0.25 5 6 7 8\n")
    )
    t = read_frame_list_detections(f, frames=["000004", "000005"])
    assert t["type"].tolist() == ["Pedestrian", "Cyclist"]
    assert known_frames(t) == ["000004", "000005"] and t["h"].isna().all()
    f.write_bytes(b"img/000004.png 7 0.5 1 2 30 40\n")
    with pytest.raises(
        KittiFormatError,
        match=r"rgb.txt.gz line 1, field 'cls': got 7\.0; "
        r"expected a class id in \[1, 2, 3\]",
    ):
        read_frame_list_detections(f)
    f.write_bytes(b"img/cat.png 2 0.5 1 2 30 40\n")
    with pytest.raises(KittiFormatError, match="field 'image_path': got 'img/cat.png'"):
        read_frame_list_detections(f)


def test_image_sizes_errors(tmp_path):
    f = tmp_path / "sizes.txt"
    f.write_text("000001 1242 375\n000002 1242.5 375\n")
    with pytest.raises(
        KittiFormatError,
        match=r"line 2, field 'width': got 1242.5; expected a "
        "whole number of pixels",
    ):
        read_image_sizes(f)
    f.write_text("000001 1242 375\n000001 1242 375\n")
    with pytest.raises(KittiFormatError, match=r"line 2, field 'frame'.*each frame listed once"):
        read_image_sizes(f)


def test_readers_accept_split_file(tmp_path):
    split = tmp_path / "two.txt"
    split.write_text("000001\n000002")
    t = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=split)
    assert known_frames(t) == ["000001", "000002"] and len(t) == 2 + (t["frame"] == "000002").sum()
    shutil.rmtree(tmp_path)


def test_pointrcnn_reads_with_its_quirks(pointrcnn):
    # 37,740 boxes on all 3769 val frames; alpha and rotation not wrapped to [-pi, pi]
    assert len(pointrcnn) == 37740 and pointrcnn["frame"].nunique() == 3769
    assert pointrcnn["alpha"].min() < -np.pi and pointrcnn["alpha"].max() > np.pi
    assert pointrcnn["truncated"].isna().all() and pointrcnn["occluded"].isna().all()
    assert 0.09 < pointrcnn["score"].min() and pointrcnn["score"].max() < 1


def test_frame_names_on_no_readable_file_are_errors(tmp_path):
    from valid_sklearn.io import read_kitti_detections

    folder = tmp_path / "data"
    folder.mkdir()
    (folder / "000001.txt").write_text(
        "Car -1 -1 -10 1 2 3 4 -1 -1 -1 -1000 -1000 -1000 -10 0.5\n"
    )
    (folder / "000002.txt").mkdir()  # a folder with a frame's name: not silently skipped
    with pytest.raises(KittiFormatError, match=r"000002.txt: a folder; expected a frame"):
        read_kitti_detections(folder)
    (folder / "000002.txt").rmdir()
    (folder / "000003.txt").symlink_to(tmp_path / "gone.txt")
    with pytest.raises(KittiFormatError, match=r"000003.txt: a dangling link or no file"):
        read_kitti_detections(folder)
    (folder / "000003.txt").unlink()
    with pytest.raises(KittiFormatError, match=r"none of the 2 requested frames \(000007"):
        read_kitti_detections(folder, frames=["000007", "000008"])


def test_image_sizes_beyond_any_image_are_refused(tmp_path):
    from valid_sklearn.io import read_image_sizes

    f = tmp_path / "sizes.txt"
    f.write_text("000001 1242 375\n000002 1e20 375\n")
    with pytest.raises(KittiFormatError, match=r"line 2, field 'width': got 1e\+20; expected a"):
        read_image_sizes(f)
