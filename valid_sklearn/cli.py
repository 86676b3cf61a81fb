"""``valid-sklearn`` command line: parse, call the public functions, write files.

Bad input ends with a one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from . import __version__
from ._progress import ENV as PROGRESS_ENV

EXIT_BAD_INPUT = 2


class _Fail(Exception):
    """A user error the command reports in one line."""


def _read_detections(path: str, fmt: str, frames):
    from .io import read_frame_list_detections, read_kitti_detections

    if fmt == "list":
        return read_frame_list_detections(path, frames=frames)
    return read_kitti_detections(path, frames=frames)


def _camera_format(path: str) -> str:
    p = Path(path)
    return "list" if p.is_file() and p.name.endswith((".txt", ".txt.gz")) else "kitti"


def _parse_cameras(specs: Sequence[str], frames) -> dict[str, pd.DataFrame]:
    cameras = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise _Fail(f"--camera {spec!r}: expected NAME=PATH")
        if name in cameras:
            raise _Fail(f"--camera {name!r} given twice")
        cameras[name] = _read_detections(path, _camera_format(path), frames)
    if not cameras:
        raise _Fail("at least one --camera NAME=PATH is needed")
    return cameras


def _print_table(table: pd.DataFrame) -> None:
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))


# --------------------------------------------------------------------------- commands
def cmd_evaluate(args) -> None:
    from .io import read_frame_list, read_kitti_labels
    from .metrics import kitti_evaluate
    from .tables import known_frames

    frames = read_frame_list(args.frames) if args.frames else None
    det = _read_detections(args.det, args.det_format, frames)
    if frames is None:
        frames = known_frames(det)
        if args.det_format == "list":
            print(
                "note: without --frames, frames with no detection in the list are not evaluated",
                file=sys.stderr,
            )
    gt = read_kitti_labels(args.gt, frames=frames)
    classes = args.classes.split(",") if args.classes else None
    res = kitti_evaluate(det, gt, frames=frames, classes=classes, progress=args.progress)
    table = res.drop(columns="precision")
    _print_table(table.rename(columns={"ap_r11": "AP_R11", "ap_r40": "AP_R40"}))
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(args.output, index=False)


def cmd_demo(args) -> None:
    from .experiment import run_demo

    run_demo(out=Path(args.out), seed=args.seed, progress=args.progress)


def cmd_fit(args) -> None:
    from .experiment import fit_model
    from .io import read_frame_list, read_image_sizes, read_kitti_detections, read_kitti_labels

    frames = read_frame_list(args.frames) if args.frames else None
    lidar = read_kitti_detections(args.lidar, frames=frames)
    cameras = _parse_cameras(args.camera, frames)
    gt = read_kitti_labels(args.gt, frames=frames)
    sizes = read_image_sizes(args.image_sizes)
    params = {
        "hidden_sizes": tuple(args.hidden_sizes),
        "lr": args.lr,
        "max_epochs": args.epochs,
        "batch_size": args.batch_size,
        "pos_weight": args.pos_weight,
        "threshold": args.threshold,
        "random_state": args.seed,
    }
    model = fit_model(lidar, cameras, gt, sizes, iou_threshold=args.iou_threshold, **params)
    model.save(args.model)
    print(
        f"saved {args.model}: cameras {', '.join(cameras)}, "
        f"{len(lidar)} LiDAR boxes on {lidar['frame'].nunique()} frames"
    )


def cmd_verify(args) -> None:
    from .experiment import SavedModel
    from .io import (
        read_frame_list,
        read_image_sizes,
        read_kitti_detections,
        write_kitti_detections,
    )
    from .tables import known_frames

    frames = read_frame_list(args.frames) if args.frames else None
    model = SavedModel.load(args.model)
    lidar = read_kitti_detections(args.lidar, frames=frames)
    cameras = _parse_cameras(args.camera, frames)
    sizes = read_image_sizes(args.image_sizes) if args.image_sizes else None
    rescored = model.rescore(lidar, cameras, sizes, drop_rejected=not args.keep_rejected)
    paths = write_kitti_detections(
        rescored.drop(columns=["score_lidar", "p_valid", "accepted"]),
        args.out,
        frames=known_frames(lidar),
    )
    print(
        f"wrote {len(paths)} files to {args.out}: kept {int(rescored['accepted'].sum())} of "
        f"{len(lidar)} boxes"
    )


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="valid-sklearn",
        description="VaLID late fusion: verify LiDAR 3D detections with camera 2D detections, "
        "and evaluate them exactly as the KITTI devkit does.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    bar = argparse.ArgumentParser(add_help=False)  # --progress / --no-progress
    bar.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bars (default: on a terminal only)",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "demo",
        parents=[bar],
        help="the VaLID experiment on the embedded KITTI val data: tables and figures",
    )
    p.add_argument("--out", default="demo_out", help="folder for CSV tables and figures")
    p.add_argument("--seed", type=int, default=0, help="seed of the frame split and training")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("evaluate", parents=[bar], help="KITTI AP of detections (devkit-exact)")
    p.add_argument("--gt", required=True, help="label_2 folder, .zip or .tar.gz")
    p.add_argument("--det", required=True, help="results folder/archive, or a one-list file")
    p.add_argument("--det-format", choices=["kitti", "list"], default="kitti")
    p.add_argument(
        "--frames",
        help="split file: the evaluated frames (default: the frames the detections cover)",
    )
    p.add_argument("--classes", help="comma-separated, e.g. Car,Pedestrian")
    p.add_argument("--output", help="CSV with class, metric, difficulty, ap_r11, ap_r40, n_gt")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "fit", parents=[bar], help="train a FeatureBuilder + VaLIDVerifier pipeline and save it"
    )
    p.add_argument("--lidar", required=True)
    p.add_argument("--camera", action="append", default=[], metavar="NAME=PATH")
    p.add_argument("--gt", required=True)
    p.add_argument("--image-sizes", required=True)
    p.add_argument("--frames")
    p.add_argument("--model", required=True, help="output .pkl")
    p.add_argument("--iou-threshold", type=float, default=0.5)
    p.add_argument("--hidden-sizes", type=int, nargs="+", default=[64, 32])
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--pos-weight", type=float, default=10.0)
    p.add_argument("--threshold", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser(
        "verify",
        parents=[bar],
        help="rescore LiDAR detections with a saved model and write KITTI result files",
    )
    p.add_argument("--model", required=True)
    p.add_argument("--lidar", required=True)
    p.add_argument("--camera", action="append", default=[], metavar="NAME=PATH")
    p.add_argument("--image-sizes")
    p.add_argument("--frames")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--keep-rejected",
        action="store_true",
        help="write rejected boxes too (rescored), instead of dropping them",
    )
    p.set_defaults(func=cmd_verify)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``valid-sklearn`` and ``python -m valid_sklearn``."""
    args = build_parser().parse_args(argv)
    if args.progress is not None:  # every bar, the verifier's training bars included
        os.environ[PROGRESS_ENV] = "1" if args.progress else "0"
    try:
        args.func(args)
    except (_Fail, ValueError, OSError, KeyError) as exc:
        print(f"valid-sklearn {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0
