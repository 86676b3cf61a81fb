"""The inputs every command shares: detections by :func:`valid_sklearn.io.read_detections`'s
grammar (``PATH``, ``kitti:``, ``list:``, ``coco:``, ``yolo:``, ``openpcdet:``; ``--det``,
``--lidar``, ``--camera``), KITTI labels (``--gt``), ``--class-map``, ``--image-sizes``, and
the checks of inputs and outputs (one-line errors through :class:`Fail`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ..io import FORMATS, detection_format, split_format

__all__ = [
    "FORMATS",
    "Fail",
    "check_camera_classes",
    "check_out",
    "one_size",
    "read_sizes",
    "detection_format",
    "input_paths",
    "parse_cameras",
    "parse_class_map",
    "print_table",
    "read_detections",
    "read_ground_truth",
    "split_format",
]


class Fail(Exception):
    """A user error the command reports in one line."""


def parse_class_map(spec: str | None) -> dict[int, str] | None:
    """``1=Pedestrian,2=Car,3=Cyclist`` -> ``{1: 'Pedestrian', ...}``."""
    if spec is None:
        return None
    out = {}
    for item in spec.split(","):
        key, sep, name = item.partition("=")
        if not sep or not key.strip().lstrip("-").isdigit() or not name.strip():
            raise Fail(f"--class-map {spec!r}: expected ID=NAME pairs, e.g. 1=Pedestrian,2=Car")
        if len(key.strip().lstrip("-")) > 18:  # beyond int64: no file can use it
            raise Fail(f"--class-map: id {key.strip()[:20]}...: expected an id below 10**18")
        if int(key) in out:
            raise Fail(f"--class-map {spec!r}: id {int(key)} given twice")
        out[int(key)] = name.strip()
    return out


def read_detections(spec: str, frames, class_map=None, image_sizes=None, default="auto"):
    """Any detection input, as every command reads it: ``PATH`` or ``FORMAT:PATH``
    (:func:`valid_sklearn.io.read_detections`), ``image_sizes`` the ``--image-sizes`` spec.

    ``default`` is the format of a ``PATH`` without prefix (``'auto'``: by its name).
    """
    from ..io import read_detections as read

    fmt, path = split_format(spec)
    if fmt == "auto":
        fmt = detection_format(path) if default == "auto" else default
    sizes = None
    if fmt == "yolo":
        if class_map is None:
            raise Fail(f"{path}: YOLO results need --class-map ID=NAME,...")
        sizes = read_sizes(image_sizes, frames)
    return read(f"{fmt}:{path}", frames, class_map=class_map, image_sizes=sizes)


def one_size(spec: str | None) -> tuple[int, int] | None:
    """``'1242x375'`` -> ``(1242, 375)``: one image size for every frame; else ``None``."""
    import re

    from ..image_sizes import bad_sides, side_rule

    one = re.fullmatch(r"(\d+)x(\d+)", (spec or "").strip())
    if one is None:
        return None
    size = (int(one.group(1)), int(one.group(2)))
    if bad_sides(size).any():
        raise Fail(f"--image-sizes {spec}: expected WIDTHxHEIGHT, each side {side_rule()}")
    return size


def read_sizes(spec: str | None, frames=None):
    """``--image-sizes``: a ``frame width height`` file, a folder of the frames' images (their
    PNG / JPEG headers), one ``WIDTHxHEIGHT`` for every frame of ``frames``, or (``None``)
    KITTI's own sizes of its 7481 frames."""
    from ..datasets import load_kitti_image_sizes
    from ..io import read_image_folder_sizes, read_image_sizes

    if spec is None:
        return load_kitti_image_sizes()
    one = one_size(spec)
    if one:
        width, height = one
        if frames is None:
            raise Fail(
                f"--image-sizes {spec}: expected WIDTHxHEIGHT and the frames it applies to "
                "(--frames)"
            )
        return pd.DataFrame({"frame": list(frames), "width": width, "height": height})
    if Path(spec).is_dir():
        return read_image_folder_sizes(spec)
    if not Path(spec).exists():
        raise Fail(
            f"--image-sizes {spec}: no such file or folder; expected a 'frame width height' "
            "file, a folder of the frames' images, or one WIDTHxHEIGHT such as 1242x375"
        )
    return read_image_sizes(spec)


def read_ground_truth(spec: str, frames):
    """KITTI labels, ``PATH`` or ``kitti:PATH`` (the only format that says how truncated and
    occluded every object is, which the difficulties need)."""
    from ..io import read_kitti_labels

    fmt, path = split_format(spec)
    if fmt not in ("auto", "kitti"):
        raise Fail(
            f"--gt {spec!r}: ground truth is read from KITTI label files (PATH or kitti:PATH); "
            f"{fmt} files carry no truncation or occlusion"
        )
    return read_kitti_labels(path, frames=frames)


def read_lidar(args, frames, spec=None, flag="--lidar", default="auto"):
    """A LiDAR input (``--lidar`` unless ``spec``), its 3D-only boxes placed in the image
    through ``--calib``."""
    spec = args.lidar if spec is None else spec
    class_map = parse_class_map(args.class_map)
    calib = getattr(args, "calib", None)
    fmt, path = split_format(spec)
    fmt = (detection_format(path) if default == "auto" else default) if fmt == "auto" else fmt
    if calib is None or fmt != "openpcdet":  # other formats hold their 2D boxes
        return read_detections(spec, frames, class_map, args.image_sizes, default)
    from ..io import read_detections as read_detections_of
    from ..io import read_kitti_calibration

    calibration = read_kitti_calibration(calib)  # every frame: the pickle may hold more
    sizes = read_sizes(args.image_sizes, frames)
    return read_detections_of(f"openpcdet:{path}", frames, calibration=calibration,
                              image_sizes=sizes, lidar_origin=args.lidar_origin)  # fmt: skip


def parse_cameras(
    specs: Sequence[str], frames, class_map=None, image_sizes=None
) -> dict[str, pd.DataFrame]:
    cameras = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise Fail(f"--camera {spec!r}: expected NAME=PATH or NAME=list:PATH")
        if name in cameras:
            raise Fail(f"--camera {name!r} given twice")
        cameras[name] = read_detections(path, frames, class_map, image_sizes)
    return cameras


def check_camera_classes(lidar: pd.DataFrame, cameras: dict[str, pd.DataFrame]) -> None:
    """A camera that shares no class with the LiDAR boxes would silently never match."""
    lidar_types = set(map(str, pd.unique(lidar["type"])))
    for name, cam in cameras.items():
        cam_types = set(map(str, pd.unique(cam["type"])))
        if lidar_types and cam_types and not lidar_types & cam_types:
            raise Fail(
                f"--camera {name}: its classes ({', '.join(sorted(cam_types)[:5])}) match none "
                f"of the LiDAR classes ({', '.join(sorted(lidar_types))}); give --class-map "
                "ID=NAME,... for numbered classes"
            )


def print_table(table: pd.DataFrame) -> None:
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))


#: Every option that names an input file or folder.
_INPUT_OPTIONS = ("model", "lidar", "det", "baseline", "gt", "image_sizes", "frames", "calib")


def input_paths(args, output: str | None = None) -> list[Path]:
    """The files and folders a command reads (all but its ``output`` option), format
    prefixes taken off."""
    names = [n for n in _INPUT_OPTIONS if n != output]
    specs = [getattr(args, n) for n in names if getattr(args, n, None)]
    specs += [spec.partition("=")[2] for spec in getattr(args, "camera", None) or []]
    return [Path(split_format(s)[1]) for s in specs if s]


def check_out(out: Path, inputs: Sequence[Path], flag: str = "--out") -> None:
    """Refuse an output (file or folder) that is one of the inputs, holds one (a folder
    written as a whole would clear it), lies inside an input folder, or lies inside (or
    holds) the installed package."""
    target = Path(out).resolve()
    package = Path(__file__).resolve().parents[1]
    if target == package or target.is_relative_to(package) or package.is_relative_to(target):
        raise Fail(
            f"{flag} {out}: inside the installed valid_sklearn package ({package}); expected "
            "a path outside it (no command writes into the package or its data)"
        )
    for src in inputs:
        src = src.resolve()
        if target == src or src.is_relative_to(target) or target.is_relative_to(src):
            raise Fail(
                f"{flag} {out}: overlaps the input {src}; expected a path apart from every "
                "input (no command writes over what it reads)"
            )
