"""Image sizes from a folder of images: the width and height in each PNG or JPEG header, no
pixel decoded."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pandas as pd

from ..image_sizes import bad_sides, side_rule
from ..tables import KittiFormatError, frame_id

__all__ = ["image_header_size", "read_image_folder_sizes"]

_PNG = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (baseline, progressive, ...): not DHT (C4), JPG (C8), DAC (CC)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
#: JPEG headers are read this far at most (EXIF thumbnails come before the frame header)
_MAX_JPEG_HEADER = 1 << 20
_SUFFIXES = (".png", ".jpg", ".jpeg")


def image_header_size(path) -> tuple[int, int]:
    """``(width, height)`` of a PNG or JPEG image, read from its header.

    Raises
    ------
    KittiFormatError
        Naming the file, for anything that is not a PNG or JPEG with a size.

    Examples
    --------
    >>> import struct, tempfile, pathlib, zlib
    >>> from valid_sklearn.io._images import image_header_size
    >>> ihdr = struct.pack(">IIBBBBB", 1242, 375, 8, 2, 0, 0, 0)
    >>> png = (b"\\x89PNG\\r\\n\\x1a\\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
    ...        + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)))
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "000001.png"
    >>> _ = f.write_bytes(png)
    >>> image_header_size(f)
    (1242, 375)
    """
    if not Path(path).is_file():  # a FIFO or a device would block the read, or never end
        raise KittiFormatError(f"{path}: not a regular file; expected an image file")
    with open(path, "rb") as f:
        head = f.read(24)
        if head[:8] == _PNG and head[12:16] == b"IHDR":
            if len(head) < 24:
                raise KittiFormatError(
                    f"{path}: a PNG cut inside its IHDR header; expected its image size"
                )
            width, height = struct.unpack(">II", head[16:24])
            return _checked(path, width, height)
        if head[:2] == b"\xff\xd8":
            f.seek(2)
            return _jpeg_size(path, f)
    raise KittiFormatError(f"{path}: not a PNG or JPEG image; expected one per frame")


def _jpeg_size(path, f) -> tuple[int, int]:
    while f.tell() < _MAX_JPEG_HEADER:
        marker = f.read(2)
        if len(marker) < 2 or marker[0] != 0xFF:
            break
        if marker[1] in (0xD8, 0x01) or 0xD0 <= marker[1] <= 0xD7:
            continue  # markers without a length
        length = f.read(2)
        if len(length) < 2:
            break
        (size,) = struct.unpack(">H", length)
        if marker[1] in _SOF:
            frame = f.read(5)
            if len(frame) < 5:
                break
            height, width = struct.unpack(">HH", frame[1:5])
            return _checked(path, width, height)
        f.seek(size - 2, os.SEEK_CUR)
    raise KittiFormatError(f"{path}: a JPEG without a frame header; expected its image size")


def _checked(path, width: int, height: int) -> tuple[int, int]:
    if bad_sides([width, height]).any():
        raise KittiFormatError(
            f"{path}: image size {width}x{height}; expected each side {side_rule()}"
        )
    return int(width), int(height)


def read_image_folder_sizes(folder) -> pd.DataFrame:
    """The image size of every frame with an image ``NNNNNN.png`` / ``.jpg`` in ``folder``
    (KITTI's ``image_2``), from the file headers.

    Returns
    -------
    sizes : DataFrame
        ``frame, width, height``, as :func:`~valid_sklearn.io.read_image_sizes` returns.

    Raises
    ------
    KittiFormatError
        For a folder without images, or an image that is not a PNG or JPEG (naming it).
    """
    folder = Path(folder)
    images = sorted(
        p for p in folder.iterdir() if p.suffix.lower() in _SUFFIXES and p.stem.isdigit()
    )
    if not images:
        raise KittiFormatError(
            f"{folder}: no NNNNNN.png or .jpg image; expected a folder of the frames' images"
        )
    sizes = np.array([image_header_size(p) for p in images], dtype=np.int64).reshape(-1, 2)
    return pd.DataFrame(
        {"frame": [frame_id(p.stem) for p in images], "width": sizes[:, 0], "height": sizes[:, 1]}
    )
