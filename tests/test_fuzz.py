"""Property-based fuzzing of every reader: a malformed file gives KittiFormatError or a parse."""

import gzip
import io
import tarfile
import zipfile

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from valid_sklearn.io import (
    read_frame_list,
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
)
from valid_sklearn.tables import KittiFormatError

GOOD = {
    "det": "Car -1 -1 -10 599 156 629 189 1.5 1.6 3.9 1.0 1.7 20.0 0.3 0.949",
    "label": "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57",
    "list": "image_2/000001.png 2 0.998 389 181 424 202",
    "sizes": "000001 1242 375",
    "frames": "000001",
}
TOKENS = [
    "Car",
    "car",
    "Van",
    "DontCare",
    "True",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "-1",
    "0",
    "3",
    "0.5",
    "-10",
    "-1000",
    '"',
    "'",
    "#",
    "\x00",
    "\x0b",
    "\x0c",
    "\t",
    "\r",
    "é",
    "\ufeff",
    "000001",
    "12345",
    "image_2/000001.png",
    "image_2/abc.png",
    ",",
    ";",
    "1,5",
    "--",
]
settings_ = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@st.composite
def mutated(draw, kind):
    """A good line of ``kind`` with fields replaced, dropped, added or bytes garbled."""
    lines = []
    for _ in range(draw(st.integers(1, 4))):
        fields = GOOD[kind].split(" ")
        for _ in range(draw(st.integers(0, 3))):
            op = draw(st.sampled_from(["replace", "drop", "add"]))
            i = draw(st.integers(0, len(fields) - 1))
            if op == "replace":
                fields[i] = draw(st.sampled_from(TOKENS))
            elif op == "drop" and len(fields) > 1:
                del fields[i]
            else:
                fields.insert(i, draw(st.sampled_from(TOKENS)))
        sep = draw(st.sampled_from([" ", "  ", "\t"]))
        lines.append(sep.join(fields))
    text = draw(st.sampled_from(["\n", "\r\n"])).join(lines)
    data = text.encode("utf-8")
    if draw(st.booleans()):  # raw byte damage: truncation or a foreign byte
        cut = draw(st.integers(0, len(data)))
        data = data[:cut] + draw(st.sampled_from([b"", b"\xff", b"\xe9", b"\x00", b"\n\n"]))
    return data


def _outcome(read, *args, **kwargs):
    try:
        out = read(*args, **kwargs)
    except KittiFormatError:
        return None
    return out


@settings_
@given(data=mutated("det"))
def test_result_files(tmp_path, data):
    (tmp_path / "000001.txt").write_bytes(data)
    out = _outcome(read_kitti_detections, tmp_path)
    if out is not None:  # a parse: every row has a finite score and a sane box
        assert np.isfinite(out["score"]).all() and (out["x2"] >= out["x1"]).all()


@settings_
@given(data=mutated("label"))
def test_label_files_in_archives(tmp_path, data):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("label_2/000001.txt", data)
    path = tmp_path / "labels.zip"
    path.write_bytes(buf.getvalue())
    out = _outcome(read_kitti_labels, path)
    if out is not None:
        assert out["frame"].astype(str).eq("000001").all()
    tgz = tmp_path / "labels.tar.gz"
    with tarfile.open(tgz, "w:gz") as tf:
        info = tarfile.TarInfo("label_2/000001.txt")
        info.size = len(data)
        tf.addfile(info, io.BytesIO(data))
    raw = tgz.read_bytes()
    tgz.write_bytes(raw[: len(raw) - (len(raw) % 7)])  # often a truncated archive
    cut = _outcome(read_kitti_labels, tgz)
    if cut is not None:  # read in full or refused: never a part of the file
        assert out is not None
        pd.testing.assert_frame_equal(cut, out)


@settings_
@given(data=mutated("list"))
def test_one_list_files(tmp_path, data):
    path = tmp_path / "list.txt.gz"
    path.write_bytes(gzip.compress(data))
    out = _outcome(read_frame_list_detections, path)
    if out is not None:
        assert set(out["type"]) <= {"Pedestrian", "Car", "Cyclist"}


@settings_
@given(data=mutated("sizes"))
def test_image_size_files(tmp_path, data):
    path = tmp_path / "sizes.txt"
    path.write_bytes(data)
    out = _outcome(read_image_sizes, path)
    if out is not None:
        assert (out["width"] > 0).all() and (out["height"] > 0).all()


@settings_
@given(data=mutated("frames"))
def test_split_files(tmp_path, data):
    path = tmp_path / "val.txt"
    path.write_bytes(data)
    out = _outcome(read_frame_list, path)
    if out is not None:  # every token of the file, each a frame id; an empty file refused
        assert out and out == data.decode().split()
        assert all(len(f) == 6 and f.isdigit() for f in out)
