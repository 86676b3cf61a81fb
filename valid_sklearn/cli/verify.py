"""``valid-sklearn verify``: rescore detections with a saved model and write KITTI files."""

from __future__ import annotations

from pathlib import Path

from ._dask import as_partitions, dask_client, n_partitions
from ._inputs import (
    Fail,
    check_camera_classes,
    check_out,
    input_paths,
    parse_cameras,
    parse_class_map,
    read_lidar,
    read_sizes,
)
from ._parser import add_detection_options, add_scheduler, sub_parser

__all__ = ["add_parser", "run"]


def run(args) -> None:
    from ..io import (
        read_frame_list,
        write_kitti_detections,
        write_openpcdet_results,
    )
    from ..persistence import SavedModel
    from ..tables import known_frames

    out = Path(args.out)
    check_out(out, input_paths(args))
    if args.out_format == "openpcdet" and out.is_dir():  # refused before the work
        raise Fail(f"--out {out}: is a folder; expected the path of one result pickle with "
                   "--out-format openpcdet (e.g. result.pkl)")  # fmt: skip
    frames = read_frame_list(args.frames) if args.frames else None
    if args.model.startswith("pretrained:"):
        from ..pretrained import PRETRAINED, load_pretrained

        name = args.model.removeprefix("pretrained:")
        if name not in PRETRAINED:
            raise Fail(f"--model {args.model}: unknown; expected one of "
                       f"{', '.join('pretrained:' + n for n in PRETRAINED)}")  # fmt: skip
        model = load_pretrained(name)
        if args.scheduler:
            raise Fail("--model pretrained: ranks the scores of the whole result set, in one "
                       "process; leave out --scheduler")  # fmt: skip
    else:
        model = SavedModel.load(args.model)
    if args.no_guard and not model.label_free:
        raise Fail("--no-guard: only for a label-free model (--model pretrained:kitti); "
                   f"{args.model} reads the detector's own scores")  # fmt: skip
    lidar = read_lidar(args, frames)
    cameras = parse_cameras(args.camera, frames, parse_class_map(args.class_map), args.image_sizes)
    check_camera_classes(lidar, cameras)
    sizes = read_sizes(args.image_sizes, known_frames(lidar))
    if args.scheduler:
        from ..scale import rescore_detections_dask

        pipe = model.pipeline(lidar, cameras, sizes)
        with dask_client(args.scheduler) as client:
            n = n_partitions(client)
            parts = as_partitions(lidar, n)
            rescored = rescore_detections_dask(pipe, parts, drop_rejected=False).compute()
        rescored = rescored.sort_index().astype({"frame": lidar["frame"].dtype})
    elif model.label_free:
        rescored = model.rescore(
            lidar, cameras, sizes, drop_rejected=False, guard=not args.no_guard
        )
    else:
        rescored = model.rescore(lidar, cameras, sizes, drop_rejected=False)
    accepted = rescored["accepted"].to_numpy()
    demoted = getattr(model.verifier, "rejected", "drop") != "drop"  # kept, below the rest
    written = rescored if args.keep_rejected or demoted else rescored[accepted]
    boxes = written.drop(columns=["score_lidar", "p_valid", "accepted"])
    if args.out_format == "openpcdet":  # one result pickle, as OpenPCDet and mmdet3d read it
        if out.exists() and not args.overwrite:
            raise Fail(f"--out {out}: exists; pass --overwrite to replace it")
        write_openpcdet_results(boxes, out, frames=known_frames(lidar))
        paths = [out]
    else:
        paths = write_kitti_detections(
            boxes, out, frames=known_frames(lidar), overwrite=args.overwrite
        )
    per_class = ", ".join(f"{c} {t:.4f}" for c, t in sorted(model.class_thresholds.items()))
    print(
        f"wrote {len(paths)} file{'s' * (len(paths) != 1)} to {out}: {len(written)} boxes; "
        f"the verifier accepted {int(accepted.sum())} of {len(lidar)} "
        f"(threshold {model.threshold:.4f}"
        + (f"; per class: {per_class}" if per_class else "")
        + ")"
        + ("; rejected boxes written too (--keep-rejected)" if args.keep_rejected else "")
        + (
            "; rejected boxes kept, scored below every accepted one"
            if demoted and not args.keep_rejected
            else ""
        )
        + f"; final score per class: {model.fusion}"
    )


def add_parser(sub, common) -> None:
    """The ``verify`` subcommand and its options."""
    p = sub_parser(
        sub,
        "verify",
        [common],
        "rescore LiDAR detections with a saved model and write KITTI result files",
        "Apply a saved model: rescore every box by its final-score rule (per class, as "
        "'fit' chose it), "
        "keep the boxes it rejects below every accepted one (scores in [-1, 0)) or drop them "
        "(a model fitted with --rejected drop), and write one KITTI result file per frame into "
        "a new folder (written aside and renamed when complete).",
        (
            "valid-sklearn verify --model model.skops --lidar lidar/data --camera "
            "rgb=rgb_detection_val.txt --image-sizes image_sizes.txt --out verified/data",
            "valid-sklearn verify --model ted_s.skops --lidar openpcdet:ted_s/result.pkl "
            "--camera rgb=rgb_detection_val.txt --image-sizes image_sizes.txt --out ted_s/data",
        ),
    )
    from ..pretrained import PRETRAINED

    p.add_argument(
        "--model",
        required=True,
        help="model file from 'valid-sklearn fit', or pretrained:kitti, the verifier shipped "
        "for a detector without labels (one --camera of any name; a LiDAR score read as the "
        "share of the detector's boxes about that high the camera confirms, within the result "
        f"files given): trained on {PRETRAINED['kitti'][1]}. Its guard: a class whose "
        "boxes a frame lie outside what those detectors write in 98 of 100 frames (their 1st "
        "to 99th percentile frame, e.g. Car 0 to 15) keeps the detector's scores, said in one "
        "warning with the numbers",
    )
    p.add_argument(
        "--no-guard",
        action="store_true",
        help="with pretrained:kitti: verify every class the model knows, even where the "
        "detector writes more or fewer boxes a frame than the model was trained on",
    )
    add_detection_options(p)
    p.add_argument(
        "--image-sizes",
        help="the frames' image sizes: a 'frame width height' file, a folder of the frames' "
        "images (PNG / JPEG headers are read), or one WIDTHxHEIGHT for every frame "
        "(default: KITTI's own sizes, all 7481 frames of its object training set, shipped)",
    )
    p.add_argument("--frames", help="split file: the frames to verify (default: all found)")
    p.add_argument(
        "--out",
        required=True,
        help="output folder (new or empty) of KITTI files, or with --out-format openpcdet "
        "the result pickle to write",
    )
    p.add_argument(
        "--out-format",
        choices=["kitti", "openpcdet"],
        default="kitti",
        help="kitti: one NNNNNN.txt per frame; openpcdet: one result.pkl that OpenPCDet's and "
        "mmdetection3d's KITTI evaluation read (and 'evaluate --det openpcdet:')",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out as a whole")
    p.add_argument(
        "--keep-rejected",
        action="store_true",
        help="write the boxes a model fitted with --rejected drop rejects too (rescored). By "
        "default a model keeps every box and scores the rejected ones below every accepted "
        "one, in [-1, 0): they are written either way",
    )
    add_scheduler(p)
    p.set_defaults(func=run)
