"""``valid-sklearn evaluate``: KITTI AP of any detections, as the devkit computes it."""

from __future__ import annotations

import sys
from pathlib import Path

from ._dask import dask_client, n_partitions
from ._inputs import (
    FORMATS,
    Fail,
    check_out,
    detection_format,
    input_paths,
    parse_class_map,
    print_table,
    read_ground_truth,
    read_lidar,
    split_format,
)
from ._parser import add_calibration_options, add_scheduler, sub_parser

__all__ = ["add_parser", "run"]


def run(args) -> None:
    from ..io import read_frame_list
    from ..metrics import CLASSES, kitti_evaluate
    from ..tables import known_frames

    if args.output:  # before the evaluation: never write over what it reads
        check_out(Path(args.output), input_paths(args), "--output")
    frames = read_frame_list(args.frames) if args.frames else None
    class_map = parse_class_map(args.class_map)
    det = read_lidar(args, frames, args.det, "--det", args.det_format)
    if frames is None:
        frames = known_frames(det)
        fmt, path = split_format(args.det)
        if fmt == "auto":
            fmt = detection_format(path) if args.det_format == "auto" else args.det_format
        if fmt in ("list", "coco"):
            print(
                "note: without --frames, frames with no detection in the file are not evaluated",
                file=sys.stderr,
            )
    gt = read_ground_truth(args.gt, frames)
    classes = args.classes.split(",") if args.classes else None
    bands = _bands(args.bands) if args.bands is not None else None
    if bands is not None and args.by is None:
        raise Fail("--bands applies to --by distance, truncation or height")
    if args.scheduler:
        if args.by is not None:
            raise Fail("--by is evaluated in memory; drop --scheduler")
        from ..scale import kitti_evaluate_dask

        with dask_client(args.scheduler) as client:
            n = n_partitions(client)
            res = kitti_evaluate_dask(det, gt, frames=frames, classes=classes, npartitions=n)
    else:
        res = kitti_evaluate(
            det,
            gt,
            frames=frames,
            classes=classes,
            progress=args.progress,
            by=args.by,
            bands=bands,
        )
    table = res.drop(columns="precision")
    if table.empty:  # the devkit evaluates only the classes detected
        labels = gt["type"].value_counts()
        asked = list(classes or CLASSES)
        counts = ", ".join(f"{c} {int(labels[c])}" for c in asked if c in labels)
        print(
            f"{args.det}: no detection of {', '.join(asked)} on the {len(frames)} frames: AP 0 "
            f"for every class and difficulty; labels: {counts or 'none of those classes'}"
        )
    elif args.by is not None and "stratum" in table:
        table.loc[table["n_gt"] == 0, ["ap_r11", "ap_r40"]] = float("nan")  # no labels, no AP
        if args.by in ("occlusion", "truncation"):
            print(
                f"by {args.by}: only labels have it, so every unmatched detection counts as a "
                f"false positive in every {args.by} stratum (the strata do not add up); AP is "
                "blank where a stratum has no labels"
            )
    if args.baseline and table.empty:  # every AP 0 against the baseline's, not nothing
        base = read_lidar(args, frames, args.baseline, "--baseline", args.det_format)
        zero = kitti_evaluate(base, gt, frames=frames, classes=classes, progress=False)
        table = zero.drop(columns="precision").assign(ap_r11=0.0, ap_r40=0.0, tp=0, fp=0)
        table = _against_baseline(args, table, det, gt, frames, classes, class_map, base)
    elif args.baseline:
        table = _against_baseline(args, table, det, gt, frames, classes, class_map)
    if not table.empty:
        print_table(table.rename(columns={"ap_r11": "AP_R11", "ap_r40": "AP_R40"}))
    if args.output:
        from .._atomic import atomic_file

        with atomic_file(args.output, "w") as f:
            table.to_csv(f, index=False)


#: the columns one evaluation row is known by
_KEYS = ["class", "metric", "difficulty"]


def _against_baseline(args, table, det, gt, frames, classes, class_map, base=None):
    """``table`` beside the baseline's AP with the gain and, where the verifier rejected
    boxes (demoted: scores below 0), the paper's Table I: the false positives the rejection
    removed and the true positives it lost, counted with the rejected boxes left out."""
    import pandas as pd

    from ..metrics import kitti_evaluate

    if args.by is not None:
        raise Fail("--baseline compares whole-set AP; drop --by")
    if base is None:
        base = read_lidar(args, frames, args.baseline, "--baseline", args.det_format)
    keys = [k for k in _KEYS if k in table.columns]
    ours = table.set_index(keys)
    theirs = kitti_evaluate(base, gt, frames=frames, classes=classes, progress=args.progress)
    # a class the baseline has no box of: its AP is 0, not unknown
    theirs = theirs.set_index(keys).reindex(ours.index)
    lacking = theirs["ap_r40"].isna()
    theirs.loc[lacking, ["ap_r40", "tp", "fp"]] = 0
    out = pd.DataFrame(index=ours.index)
    out["baseline_AP_R40"] = theirs["ap_r40"]
    out["AP_R40"] = ours["ap_r40"]
    out["gain"] = ours["ap_r40"] - theirs["ap_r40"]
    rejected = det["score"].to_numpy() < 0  # VaLID's demoted boxes score in [-1, 0)
    raw_negative = bool((base["score"].to_numpy() < 0).any())
    if raw_negative:  # the detector's own scores go below 0: no demotion to tell apart
        rejected[:] = False
    if rejected.any():
        kept = kitti_evaluate(det[~rejected], gt, frames=frames, classes=classes, progress=False)
        kept = kept.set_index(keys).reindex(ours.index)
        tp, fp = theirs["tp"], theirs["fp"]
        out["tp"], out["fp"] = tp, fp
        out["tp_kept"], out["fp_kept"] = kept["tp"], kept["fp"]
        out["FP_removed_%"] = 100 * (fp - kept["fp"]) / fp.where(fp > 0)
        out["TP_lost_%"] = 100 * (tp - kept["tp"]) / tp.where(tp > 0)
    print(
        f"{args.det} against the baseline {args.baseline}"
        + (
            f"; {int(rejected.sum())} of {len(det)} boxes rejected by the verifier (demoted "
            "below 0): FP removed and TP lost count them left out"
            if rejected.any()
            else "; the baseline's own scores go below 0, so demoted boxes cannot be told "
            "apart: FP removed and TP lost not counted"
            if raw_negative
            else "; no rejected (demoted) box in the detections"
        )
        + (
            f"; no box of {', '.join(sorted({str(k[0]) for k in lacking[lacking].index}))} in "
            "the baseline: its AP 0"
            if lacking.any()
            else ""
        )  # fmt: skip
    )
    return out.reset_index().round(4)


def _bands(spec: str) -> list[float]:
    """``0,20,40`` -> band edges ``[0, 20, 40, inf]`` (an open last band)."""
    if not spec.strip():
        raise Fail("--bands '': expected increasing numbers, e.g. 0,20,40")
    try:
        edges = [float(v) for v in spec.split(",")]
    except ValueError:
        raise Fail(f"--bands {spec!r}: expected increasing numbers, e.g. 0,20,40") from None
    if edges[-1] != float("inf"):
        edges.append(float("inf"))
    return edges


def add_parser(sub, common) -> None:
    """The ``evaluate`` subcommand and its options."""
    p = sub_parser(
        sub,
        "evaluate",
        [common],
        "KITTI AP of detections (devkit-exact)",
        "KITTI average precision (R40 and R11; 2D, BEV, 3D, AOS; easy, moderate, hard) of a "
        "detection result, computed as the official devkit's evaluate_object.cpp does.",
        (
            "valid-sklearn evaluate --gt label_2.tar.gz --det results/data --frames val.txt",
            "valid-sklearn evaluate --gt label_2.tar.gz --det openpcdet:result.pkl --frames "
            "val.txt   # an OpenPCDet / mmdetection3d result pickle",
            "valid-sklearn evaluate --gt label_2 --det coco:results.json --class-map "
            "1=Car --frames val.txt   # COCO results, 2D",
            "valid-sklearn evaluate --gt label_2 --det verified/data --baseline lidar/data "
            "--frames val.txt   # what verification did",
        ),
    )
    p.add_argument("--gt", required=True, help="ground truth: KITTI labels, PATH or kitti:PATH")
    p.add_argument(
        "--det",
        required=True,
        help="detections: PATH, or kitti:, list:, coco:, yolo: or openpcdet:PATH (as --lidar "
        "and --camera of fit and verify read them)",
    )
    p.add_argument(
        "--det-format",
        choices=["auto", *FORMATS],
        default="auto",
        help="the format of a --det PATH without prefix; auto: a single .txt/.txt.gz file is "
        "a one-list file, anything else KITTI files",
    )
    p.add_argument(
        "--class-map", metavar="ID=NAME,...", help="class ids of one-list, COCO or YOLO files"
    )
    p.add_argument("--image-sizes", help="'frame width height' file (for yolo: detections)")
    add_calibration_options(p)
    p.add_argument(
        "--frames",
        help="split file: the evaluated frames (default: the frames the detections cover)",
    )
    p.add_argument("--classes", help="comma-separated, e.g. Car,Pedestrian (default: all)")
    p.add_argument(
        "--by",
        help="AP per stratum too: distance (0-20 / 20-40 / 40+ m), occlusion, truncation, "
        "height, or a ground-truth column; ground truth outside a stratum is neutral, as for "
        "the devkit's difficulties",
    )
    p.add_argument(
        "--bands",
        metavar="EDGES",
        help="band edges of --by distance / truncation / height, e.g. 0,30,50 (Waymo's "
        "range bands; the last band is open)",
    )
    p.add_argument(
        "--baseline",
        metavar="DET",
        help="the same detections before verification (e.g. the LiDAR files given to "
        "'verify'): AP side by side with the gain, and the boxes the verifier rejected "
        "(demoted below 0) counted as FP removed / TP lost, the paper's Table I",
    )
    p.add_argument("--output", help="CSV with class, metric, difficulty, AP and counts")
    add_scheduler(p)
    p.set_defaults(func=run)
