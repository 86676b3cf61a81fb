"""The parser's helpers, shared by every command module (pip's ``cmdoptions``): the
subcommand with its examples, the detection inputs, the scheduler option, the help
formatter. A leaf: the command modules import it, it imports none of them."""

from __future__ import annotations

import argparse
import textwrap

__all__ = ["add_calibration_options", "add_detection_options", "add_scheduler", "sub_parser"]

_PATHS = (
    "Every detection input (--det, --lidar, --camera) reads the same way: PATH is a folder "
    "of KITTI NNNNNN.txt files, a .zip or a .tar.gz holding them, or one list file "
    "(image_path class score x1 y1 x2 y2 a line, plain or .gz, as Frustum-PointNets writes "
    "them); a prefix names the format: kitti:PATH, list:PATH, coco:PATH (results JSON; "
    "image ids are frame numbers, category ids go through --class-map), yolo:PATH "
    "(per-frame text; needs --class-map and --image-sizes), openpcdet:PATH (an OpenPCDet or "
    "mmdetection3d result pickle, plain or .gz). --gt is KITTI labels."
)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Examples kept as written; a default shown where there is one to show."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if "default" in text or default in (None, False, [], argparse.SUPPRESS):
            return text
        shown = " ".join(map(str, default)) if isinstance(default, list) else default
        return f"{text} (default: {shown})".strip()


def sub_parser(
    sub,
    name: str,
    parents,
    help: str,
    description: str,
    example: str | tuple,
    reads_files: bool = True,
):
    """A subcommand whose help ends with its examples (and, if it reads files, the input
    grammar every command shares)."""
    return sub.add_parser(
        name,
        parents=parents,
        help=help,
        description="\n\n".join(
            textwrap.fill(text, 88) for text in (description, _PATHS)[: 2 if reads_files else 1]
        ),
        epilog="example"
        + ("s" if isinstance(example, tuple) else "")
        + ":\n  "
        + "\n  ".join(example if isinstance(example, tuple) else (example,)),
        formatter_class=_Formatter,
    )


def add_detection_options(p) -> None:
    """--lidar, --camera and --class-map, as fit and verify read them."""
    p.add_argument(
        "--lidar",
        required=True,
        help="LiDAR detections: result PATH, or openpcdet:PATH for an OpenPCDet / "
        "mmdetection3d result pickle (any prefix below)",
    )
    p.add_argument(
        "--camera",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="a camera 2D detector, repeatable; the order is the feature-block order. "
        "NAME=list:PATH, NAME=kitti:PATH, NAME=coco:PATH (results JSON; image ids are frame "
        "numbers, category ids go through --class-map) or NAME=yolo:PATH (per-frame text; "
        "needs --class-map and --image-sizes) sets the format (default: a single "
        ".txt/.txt.gz file is a one-list file)" + ". None at all: the no-camera control",
    )
    add_calibration_options(p)
    p.add_argument(
        "--class-map",
        metavar="ID=NAME,...",
        help="class ids of one-list, COCO or YOLO files (default for one-list files: "
        "Frustum-PointNets', 1=Pedestrian,2=Car,3=Cyclist)",
    )


def add_calibration_options(p) -> None:
    """--calib and --lidar-origin: LiDAR boxes without 2D boxes, placed in the image."""
    p.add_argument(
        "--calib",
        metavar="PATH",
        help="KITTI calibration (a folder or archive of calib/NNNNNN.txt, or one file for "
        "every frame), for LiDAR boxes given in 3D only (OpenPCDet's boxes_lidar): their "
        "2D boxes are projected through P2, R0_rect and Tr_velo_to_cam; e.g. --lidar "
        "openpcdet:result.pkl --calib calib.tar.gz",
    )
    p.add_argument(
        "--lidar-origin",
        choices=["centre", "bottom"],
        default="centre",
        help="where boxes_lidar's z is, with --calib: the box centre (OpenPCDet) or its "
        "bottom (mmdetection3d)",
    )


def add_scheduler(p) -> None:
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS|local:N",
        help="run on Dask: a scheduler address (tcp://host:8786) or local:N for N local "
        "worker processes (needs the [dask] extra; default: in memory, one process)",
    )
