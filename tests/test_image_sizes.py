"""Image sizes without a file to hunt for: KITTI's own shipped, a folder of images read from
their headers, one WIDTHxHEIGHT for every frame."""

import struct
import zlib

import numpy as np
import pytest

from conftest import KITTI
from valid_sklearn.cli import main
from valid_sklearn.datasets import load_kitti_image_sizes
from valid_sklearn.io import read_image_folder_sizes, read_image_sizes
from valid_sklearn.io._images import image_header_size
from valid_sklearn.tables import KittiFormatError


def png(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


def jpeg(width: int, height: int) -> bytes:
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


def test_the_shipped_sizes_are_kittis(shared):
    shipped = load_kitti_image_sizes()
    assert shipped.equals(read_image_sizes(KITTI / "image_sizes.txt"))
    assert len(shipped) == 7481 and shipped["width"].nunique() > 1  # not one size for all


def test_a_folder_of_images_gives_the_sizes_in_their_headers(tmp_path, shared):
    real = read_image_sizes(KITTI / "image_sizes.txt").iloc[:40]
    for k, (frame, w, h) in enumerate(real.itertuples(index=False)):
        data = png(w, h) if k % 2 else jpeg(w, h)
        (tmp_path / f"{frame}.{'png' if k % 2 else 'jpg'}").write_bytes(data)
    (tmp_path / "README.txt").write_text("not an image")
    got = read_image_folder_sizes(tmp_path)
    assert got.reset_index(drop=True).equals(real.reset_index(drop=True))
    (tmp_path / "000099.png").write_bytes(b"GIF89a....")
    with pytest.raises(KittiFormatError, match=r"000099.png: not a PNG or JPEG image"):
        read_image_folder_sizes(tmp_path)
    assert image_header_size(tmp_path / "000001.png") == (1242, 375)


def test_fit_and_verify_without_image_sizes_use_kittis(tmp_path, shared, val_frames):
    lidar = str(KITTI / "lidar" / "pointgnn_val.tar.gz")
    camera = f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
    half = tmp_path / "half.txt"
    half.write_text("\n".join(val_frames[:300]) + "\n")
    base = ["--lidar", lidar, "--camera", camera, "--frames", str(half)]
    fit = ["fit", *base, "--gt", str(KITTI / "label_2.tar.gz")]
    assert main([*fit, "--model", str(tmp_path / "a.skops")]) == 0
    sizes = str(KITTI / "image_sizes.txt")
    assert main([*fit, "--image-sizes", sizes, "--model", str(tmp_path / "b.skops")]) == 0
    for name in ("a", "b"):
        model = ["verify", "--model", str(tmp_path / f"{name}.skops"), *base]
        assert main([*model, "--out", str(tmp_path / f"out_{name}")]) == 0
    for frame in val_frames[:300]:
        a = (tmp_path / "out_a" / f"{frame}.txt").read_bytes()
        assert a == (tmp_path / "out_b" / f"{frame}.txt").read_bytes()
    one = ["verify", "--model", str(tmp_path / "a.skops"), *base, "--image-sizes", "1242x375"]
    assert main([*one, "--out", str(tmp_path / "one")]) == 0
    files = sorted((tmp_path / "one").iterdir())
    assert len(files) == 300 and sum(len(f.read_text().splitlines()) for f in files) > 0


def test_a_frame_without_a_known_size_is_named(tmp_path, shared, val_frames, capsys):
    sizes = tmp_path / "sizes.txt"
    sizes.write_text("000001 1242 375\n")
    half = tmp_path / "half.txt"
    half.write_text("\n".join(val_frames[:50]) + "\n")
    argv = ["fit", "--lidar", str(KITTI / "lidar" / "pointgnn_val.tar.gz"), "--frames", str(half)]
    argv += ["--gt", str(KITTI / "label_2.tar.gz"), "--image-sizes", str(sizes)]
    argv += ["--model", str(tmp_path / "m.skops")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "expected a frame listed in image_sizes" in err and "field 'frame'" in err
    assert np.isin(err.split("got '")[1][:6], val_frames[:50])
