"""``valid-sklearn`` command line: parse, call the public functions, write files.

Bad input ends with a one-line message and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

# The commands do no linear algebra with numpy: a pool of BLAS threads, started when numpy
# loads, would only burn CPU (0.1 s of it at start-up on 2 cores). A user's setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pandas as pd  # noqa: E402 - after the BLAS setting

from . import __version__
from ._progress import ENV as PROGRESS_ENV

EXIT_BAD_INPUT = 2


class _Fail(Exception):
    """A user error the command reports in one line."""


def _parse_class_map(spec: str | None) -> dict[int, str] | None:
    """``1=Pedestrian,2=Car,3=Cyclist`` -> ``{1: 'Pedestrian', ...}``."""
    if spec is None:
        return None
    out = {}
    for item in spec.split(","):
        key, sep, name = item.partition("=")
        if not sep or not key.strip().lstrip("-").isdigit() or not name.strip():
            raise _Fail(f"--class-map {spec!r}: expected ID=NAME pairs, e.g. 1=Pedestrian,2=Car")
        if int(key) in out:
            raise _Fail(f"--class-map {spec!r}: id {int(key)} given twice")
        out[int(key)] = name.strip()
    return out


def _read_detections(path: str, fmt: str, frames, class_map=None, image_sizes=None):
    from .io import (
        read_coco_detections,
        read_frame_list_detections,
        read_kitti_detections,
        read_yolo_detections,
    )

    if fmt == "auto":
        fmt = _detection_format(path)
    if fmt == "list":
        return read_frame_list_detections(path, class_map=class_map, frames=frames)
    if fmt == "coco":  # category ids through --class-map, image ids are frame numbers
        return read_coco_detections(path, categories=class_map, frames=frames)
    if fmt == "yolo":
        if class_map is None or image_sizes is None:
            raise _Fail(f"{path}: YOLO results need --class-map ID=NAME,... and --image-sizes")
        from .io import read_image_sizes

        return read_yolo_detections(path, read_image_sizes(image_sizes), class_map, frames)
    return read_kitti_detections(path, frames=frames)


def _read_lidar(spec: str, frames):
    """``PATH`` (KITTI result files) or ``openpcdet:PATH`` (a result pickle)."""
    from .io import read_kitti_detections, read_openpcdet_results

    fmt, colon, rest = spec.partition(":")
    if not (colon and fmt == "openpcdet"):
        return read_kitti_detections(spec, frames=frames)
    table = read_openpcdet_results(rest)
    if frames is not None:
        known = set(table["frame"].cat.categories)
        missing = sorted(set(frames) - known)
        if len(missing) > table.attrs.get("unnamed_empty_frames", 0):
            # as for KITTI folders: a frame the pickle does not hold is an error, not empty
            raise _Fail(
                f"{rest}: {len(missing)} of the requested frames are not in the pickle "
                f"({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}); expected "
                "an entry for every frame of --frames"
            )
        table = table[table["frame"].astype(str).isin(set(frames)).to_numpy()]
        table["frame"] = table["frame"].cat.set_categories(sorted(frames))
    return table


def _detection_format(path: str) -> str:
    """A one-list file is a single .txt / .txt.gz; anything else is per-frame KITTI files."""
    p = Path(path)
    return "list" if p.is_file() and p.name.endswith((".txt", ".txt.gz")) else "kitti"


_FORMATS = ("list", "kitti", "coco", "yolo")


def _parse_cameras(
    specs: Sequence[str], frames, class_map=None, image_sizes=None
) -> dict[str, pd.DataFrame]:
    cameras = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise _Fail(f"--camera {spec!r}: expected NAME=PATH or NAME=list:PATH")
        if name in cameras:
            raise _Fail(f"--camera {name!r} given twice")
        fmt, colon, rest = path.partition(":")
        fmt, path = (fmt, rest) if colon and fmt in _FORMATS else ("auto", path)
        cameras[name] = _read_detections(path, fmt, frames, class_map, image_sizes)
    return cameras


def _check_camera_classes(lidar: pd.DataFrame, cameras: dict[str, pd.DataFrame]) -> None:
    """A camera that shares no class with the LiDAR boxes would silently never match."""
    lidar_types = set(map(str, pd.unique(lidar["type"])))
    for name, cam in cameras.items():
        cam_types = set(map(str, pd.unique(cam["type"])))
        if lidar_types and cam_types and not lidar_types & cam_types:
            raise _Fail(
                f"--camera {name}: its classes ({', '.join(sorted(cam_types)[:5])}) match none "
                f"of the LiDAR classes ({', '.join(sorted(lidar_types))}); give --class-map "
                "ID=NAME,... for numbered classes"
            )


def _print_table(table: pd.DataFrame) -> None:
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))


def _inputs(args, names: Sequence[str]) -> list[Path]:
    paths = [getattr(args, n) for n in names if getattr(args, n, None)]
    paths += [
        spec.partition("=")[2].partition(":")[2] or spec.partition("=")[2]
        for spec in getattr(args, "camera", [])
    ]
    return [Path(p) for p in paths if p]


def _check_out(out: Path, inputs: Sequence[Path]) -> None:
    """Refuse an output folder that is, holds or lies inside one of the inputs."""
    target = out.resolve()
    for src in inputs:
        src = src.resolve()
        if target == src or src.is_relative_to(target) or target.is_relative_to(src):
            raise _Fail(
                f"--out {out}: overlaps the input {src}; expected a folder apart from every input"
            )


def _client(spec: str):
    """A Dask client: ``local:N`` starts N local worker processes, anything else is an address."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise _Fail("--scheduler needs Dask: pip install 'valid_sklearn[dask]'") from exc
    if spec.startswith("local:"):
        n = spec.partition(":")[2]
        if not n.isdigit() or int(n) < 1:
            raise _Fail(f"--scheduler {spec!r}: expected local:N with N >= 1, or an address")
        cluster = LocalCluster(
            n_workers=int(n), threads_per_worker=1, dashboard_address=None, processes=True
        )
        return _OwnedClient(Client(cluster), cluster)
    return _OwnedClient(Client(spec), None)


class _OwnedClient:
    """A client (and the local cluster it started) closed on leaving the block."""

    def __init__(self, client, cluster):
        self.client, self.cluster = client, cluster

    def __enter__(self):
        return self.client

    def __exit__(self, *exc):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _partitions(client) -> int:
    """Four partitions per worker: enough to balance, few enough to stay cheap."""
    return 4 * max(len(client.scheduler_info()["workers"]), 1)


def _as_partitions(table: pd.DataFrame, n: int):
    import dask.dataframe as dd

    return dd.from_pandas(table, npartitions=max(1, min(n, len(table) or 1)))


# --------------------------------------------------------------------------- commands
def cmd_evaluate(args) -> None:
    from .io import read_frame_list, read_kitti_labels
    from .metrics import kitti_evaluate
    from .tables import known_frames

    frames = read_frame_list(args.frames) if args.frames else None
    fmt = args.det_format
    det = _read_detections(args.det, fmt, frames, _parse_class_map(args.class_map))
    if frames is None:
        frames = known_frames(det)
        if (_detection_format(args.det) if fmt == "auto" else fmt) == "list":
            print(
                "note: without --frames, frames with no detection in the list are not evaluated",
                file=sys.stderr,
            )
    gt = read_kitti_labels(args.gt, frames=frames)
    classes = args.classes.split(",") if args.classes else None
    if args.scheduler:
        from .scale import kitti_evaluate_dask

        with _client(args.scheduler) as client:
            n = _partitions(client)
            res = kitti_evaluate_dask(det, gt, frames=frames, classes=classes, npartitions=n)
    else:
        res = kitti_evaluate(det, gt, frames=frames, classes=classes, progress=args.progress)
    table = res.drop(columns="precision")
    _print_table(table.rename(columns={"ap_r11": "AP_R11", "ap_r40": "AP_R40"}))
    if args.output:
        from ._atomic import atomic_file

        with atomic_file(args.output, "w") as f:
            table.to_csv(f, index=False)


def cmd_demo(args) -> None:
    from .experiment import run_demo

    run_demo(
        out=Path(args.out),
        seeds=args.seeds,
        progress=args.progress,
        overwrite=args.overwrite,
        n_jobs=args.n_jobs,
    )


def cmd_fit(args) -> None:
    from .io import read_frame_list, read_image_sizes, read_kitti_labels
    from .tables import known_frames
    from .training import fit_model

    frames = read_frame_list(args.frames) if args.frames else None
    lidar = _read_lidar(args.lidar, frames)
    cameras = _parse_cameras(
        args.camera, frames, _parse_class_map(args.class_map), args.image_sizes
    )
    _check_camera_classes(lidar, cameras)
    if Path(args.model).exists() and not args.overwrite:
        raise _Fail(f"{args.model}: exists; pass --overwrite to replace it")
    gt = read_kitti_labels(args.gt, frames=frames)
    uncovered = sorted(set(known_frames(lidar, with_rows=True)) - set(known_frames(gt)))
    if uncovered:  # their boxes would all be labelled false
        raise _Fail(
            f"{args.gt}: no ground truth for {len(uncovered)} frames the LiDAR boxes are on "
            f"({', '.join(uncovered[:5])}{', ...' if len(uncovered) > 5 else ''}); expected "
            "labels for every training frame (or --frames to pick them)"
        )
    sizes = read_image_sizes(args.image_sizes)
    if args.method == "clocs":
        model = fit_model(lidar, cameras, gt, sizes, method="clocs", random_state=args.seed)
        model.save(args.model)
        v = model.verifier
        print(
            f"saved {args.model}: CLOCs-style pair fusion, cameras {', '.join(cameras)}, "
            f"{len(lidar)} LiDAR boxes on {lidar['frame'].nunique()} frames, {v.n_epochs_} "
            f"epochs (best {v.best_epoch_}); its score replaces the LiDAR score"
        )
        return
    params = {
        "pos_weight": args.pos_weight,
        "random_state": args.seed,
        "max_tp_loss": None if args.max_tp_loss <= 0 else args.max_tp_loss,
    }
    mlp = {
        "hidden_sizes": None if args.hidden_sizes is None else tuple(args.hidden_sizes),
        "lr": args.lr,
        "max_epochs": args.epochs,
        "batch_size": args.batch_size,
        "early_stopping": {None: None, "auto": "auto", "on": True, "off": False}[
            args.early_stopping
        ],
    }
    given = {k: v for k, v in mlp.items() if v is not None}
    if given and args.verifier != "mlp":
        flag = {
            "hidden_sizes": "--hidden-sizes",
            "max_epochs": "--epochs",
            "lr": "--lr",
            "batch_size": "--batch-size",
            "early_stopping": "--early-stopping",
        }
        raise _Fail(f"{flag[next(iter(given))]} applies to --verifier mlp only")
    params.update(given)
    for name in ("fusion", "rejected"):
        if getattr(args, name) is not None:
            params[name] = getattr(args, name)
    if args.gamma is not None and args.blend is not None:
        raise _Fail("--gamma (--fusion power) and --blend (--fusion blend) exclude each other")
    if args.gamma is not None:
        if params.get("fusion", "power") != "power":
            raise _Fail(f"--gamma applies to --fusion power, not --fusion {params['fusion']}")
        params["fusion"], params["gamma"] = "power", args.gamma
    if args.blend is not None:
        if params.get("fusion", "blend") != "blend":
            raise _Fail(f"--blend applies to --fusion blend, not --fusion {params['fusion']}")
        params["fusion"], params["b"] = "blend", args.blend
    if args.threshold is not None:
        params["threshold"], params["max_tp_loss"] = args.threshold, None
    model = fit_model(
        lidar,
        cameras,
        gt,
        sizes,
        iou_threshold=args.iou_threshold,
        verifier=args.verifier,
        **params,
    )
    model.save(args.model)
    v = model.verifier
    per_class = ", ".join(f"{c} {t:.4f}" for c, t in sorted(model.class_thresholds.items()))
    trained = (
        f"{v.n_epochs_} epochs (best {v.best_epoch_})"
        if hasattr(v, "n_epochs_")
        else f"{v.max_iter} boosting iterations"
    )
    print(
        f"saved {args.model}: {args.verifier} verifier, cameras {', '.join(cameras) or '(none)'}, "
        f"{len(lidar)} LiDAR boxes on {lidar['frame'].nunique()} frames, {trained}, threshold "
        f"{model.threshold:.4f}"
        + (f" (per class: {per_class})" if per_class else "")
        + f"; final score per class: {model.fusion}"
    )


def cmd_verify(args) -> None:
    from .io import (
        read_frame_list,
        read_image_sizes,
        write_kitti_detections,
    )
    from .persistence import SavedModel
    from .tables import known_frames

    out = Path(args.out)
    _check_out(out, _inputs(args, ("model", "lidar", "image_sizes", "frames")))
    frames = read_frame_list(args.frames) if args.frames else None
    model = SavedModel.load(args.model)
    lidar = _read_lidar(args.lidar, frames)
    cameras = _parse_cameras(
        args.camera, frames, _parse_class_map(args.class_map), args.image_sizes
    )
    _check_camera_classes(lidar, cameras)
    sizes = read_image_sizes(args.image_sizes) if args.image_sizes else None
    if args.scheduler:
        from .scale import rescore_detections_dask

        pipe = model.pipeline(lidar, cameras, sizes)
        with _client(args.scheduler) as client:
            n = _partitions(client)
            parts = _as_partitions(lidar, n)
            rescored = rescore_detections_dask(pipe, parts, drop_rejected=False).compute()
        rescored = rescored.sort_index().astype({"frame": lidar["frame"].dtype})
    else:
        rescored = model.rescore(lidar, cameras, sizes, drop_rejected=False)
    accepted = rescored["accepted"].to_numpy()
    demoted = getattr(model.verifier, "rejected", "drop") != "drop"  # kept, below the rest
    written = rescored if args.keep_rejected or demoted else rescored[accepted]
    paths = write_kitti_detections(
        written.drop(columns=["score_lidar", "p_valid", "accepted"]),
        out,
        frames=known_frames(lidar),
        overwrite=args.overwrite,
    )
    per_class = ", ".join(f"{c} {t:.4f}" for c, t in sorted(model.class_thresholds.items()))
    print(
        f"wrote {len(paths)} files to {out}: {len(written)} boxes; the verifier accepted "
        f"{int(accepted.sum())} of {len(lidar)} (threshold {model.threshold:.4f}"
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


# --------------------------------------------------------------------------- parser
_PATHS = (
    "PATH is a folder of NNNNNN.txt files, a .zip or a .tar.gz holding them; camera "
    "detections may also be one list file (image_path class score x1 y1 x2 y2 a line, "
    "plain or .gz), as Frustum-PointNets writes them."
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


def _sub(sub, name: str, parents, help: str, description: str, example: str | tuple):
    return sub.add_parser(
        name,
        parents=parents,
        help=help,
        description=f"{description}\n\n{_PATHS}",
        epilog="example"
        + ("s" if isinstance(example, tuple) else "")
        + ":\n  "
        + "\n  ".join(example if isinstance(example, tuple) else (example,)),
        formatter_class=_Formatter,
    )


def _add_detection_options(p) -> None:
    """--lidar, --camera and --class-map, as fit and verify read them."""
    p.add_argument(
        "--lidar",
        required=True,
        help="LiDAR detections: result PATH, or openpcdet:PATH for an OpenPCDet / "
        "mmdetection3d result pickle",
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
    p.add_argument(
        "--class-map",
        metavar="ID=NAME,...",
        help="class ids of one-list, COCO or YOLO files (default for one-list files: "
        "Frustum-PointNets', 1=Pedestrian,2=Car,3=Cyclist)",
    )


def _add_scheduler(p) -> None:
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS|local:N",
        help="run on Dask: a scheduler address (tcp://host:8786) or local:N for N local "
        "worker processes (needs the [dask] extra; default: in memory, one process)",
    )


def build_parser() -> argparse.ArgumentParser:
    from ._defaults import DEFAULT_MAX_TP_LOSS, PAPER_RECIPE

    parser = argparse.ArgumentParser(
        prog="valid-sklearn",
        description="VaLID late fusion: verify LiDAR 3D detections with camera 2D detections, "
        "and evaluate them exactly as the KITTI devkit does. Run 'valid-sklearn COMMAND "
        "--help' for each command.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bars (default: on a terminal only)",
    )
    common.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _sub(
        sub,
        "demo",
        [common],
        "the VaLID experiment on the embedded KITTI val data: tables and figures",
        "Train on one half of the 3769 embedded KITTI val frames and test on the other, for "
        "each LiDAR detector (Point-GNN, PointRCNN), camera setting and class, over several "
        "frame splits; print the tables and write tidy CSV tables and PNG figures.",
        "valid-sklearn demo --out demo_out --seeds 0 1 2",
    )
    p.add_argument("--out", default="demo_out", help="folder for CSV tables and figures")
    p.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2], help="one frame split per seed"
    )
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument(
        "--n-jobs", type=int, default=-1, help="frame splits in parallel (-1: every core)"
    )
    p.set_defaults(func=cmd_demo)

    p = _sub(
        sub,
        "evaluate",
        [common],
        "KITTI AP of detections (devkit-exact)",
        "KITTI average precision (R40 and R11; 2D, BEV, 3D, AOS; easy, moderate, hard) of a "
        "detection result, computed as the official devkit's evaluate_object.cpp does.",
        "valid-sklearn evaluate --gt label_2.tar.gz --det results/data --frames val.txt",
    )
    p.add_argument("--gt", required=True, help="ground truth: label_2 PATH")
    p.add_argument("--det", required=True, help="detections: result PATH or a one-list file")
    p.add_argument(
        "--det-format",
        choices=["auto", "kitti", "list"],
        default="auto",
        help="auto: a single .txt/.txt.gz file is a one-list file, anything else KITTI files",
    )
    p.add_argument("--class-map", metavar="ID=NAME,...", help="class ids of a one-list file")
    p.add_argument(
        "--frames",
        help="split file: the evaluated frames (default: the frames the detections cover)",
    )
    p.add_argument("--classes", help="comma-separated, e.g. Car,Pedestrian (default: all)")
    p.add_argument("--output", help="CSV with class, metric, difficulty, AP and counts")
    _add_scheduler(p)
    p.set_defaults(func=cmd_evaluate)

    p = _sub(
        sub,
        "fit",
        [common],
        "train a FeatureBuilder + verifier pipeline (or the CLOCs-style fusion) and save it",
        "Label the LiDAR boxes against the ground truth (3D IoU >= 0.7 Car, 0.5 Pedestrian "
        "and Cyclist), build VaLID features from the cameras, train the verifier (default: "
        "the tree ensemble; --verifier mlp: the paper's network) and save it as a safe model "
        "file (skops, no code inside). Frames are held out whole for early stopping and for "
        "the operating point. The paper's recipe: --verifier mlp --lr "
        f"{PAPER_RECIPE['lr']} --epochs {PAPER_RECIPE['max_epochs']} --batch-size "
        f"{PAPER_RECIPE['batch_size']} --early-stopping off --threshold 0.5 --fusion product "
        "--rejected drop.",
        (
            "valid-sklearn fit --lidar lidar/data --camera rgb=rgb_detection_train.txt "
            "--gt label_2 --image-sizes image_sizes.txt --frames train.txt --model model.skops",
            "valid-sklearn fit --lidar openpcdet:ted_s/result.pkl --camera "
            "rgb=rgb_detection_val.txt --gt label_2 --image-sizes image_sizes.txt --frames "
            "half.txt --model ted_s.skops   # TED-S, as OpenPCDet writes it",
            "valid-sklearn fit ... --method clocs --model clocs.skops   # the CLOCs-style peer",
        ),
    )
    _add_detection_options(p)
    p.add_argument("--gt", required=True, help="ground truth: label_2 PATH")
    p.add_argument("--image-sizes", required=True, help="text file of 'frame width height' lines")
    p.add_argument("--frames", help="split file: the training frames (default: all found)")
    p.add_argument("--model", required=True, help="model file to write (.skops)")
    p.add_argument(
        "--iou-threshold",
        type=float,
        default=0.5,
        help="camera matching: the minimum 2D IoU between a LiDAR box and a camera box "
        "(not the 3D label rule)",
    )
    p.add_argument(
        "--max-tp-loss",
        type=float,
        default=DEFAULT_MAX_TP_LOSS,
        help="operating point: reject at most this share of the real boxes of each class, "
        "chosen on held-out frames; 0 uses --threshold",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="a fixed probability threshold instead of --max-tp-loss (the paper: 0.5)",
    )
    p.add_argument(
        "--hidden-sizes",
        type=int,
        nargs="+",
        default=None,
        help="MLP: hidden layer widths (default: 64 32)",
    )
    p.add_argument(
        "--lr", type=float, default=None, help="MLP: Adam learning rate (default: 0.001)"
    )
    p.add_argument("--epochs", type=int, default=None, help="MLP: epochs at most (default: 200)")
    p.add_argument(
        "--batch-size", type=int, default=None, help="MLP: rows per training step (default: 256)"
    )
    p.add_argument(
        "--early-stopping",
        choices=["auto", "on", "off"],
        default=None,
        help="MLP: stop when held-out frames stop improving (default auto: from 1000 boxes)",
    )
    p.add_argument(
        "--pos-weight", type=float, default=10.0, help="weight of real boxes in the loss"
    )
    p.add_argument("--seed", type=int, default=0, help="seeds the networks and splits")
    p.add_argument(
        "--verifier",
        choices=["hgb", "mlp"],
        default="hgb",
        help="hgb: a gradient-boosted tree ensemble (HGBVerifier, ahead of the MLP on every "
        "shared pair); mlp: the paper's network (VaLIDVerifier; --hidden-sizes, --lr, "
        "--epochs, --batch-size and --early-stopping apply to it only)",
    )
    p.add_argument(
        "--fusion",
        choices=["blend", "product", "power", "lidar"],
        default=None,
        help="final score: blend = score**(1-b) * p**b with b chosen per class by 3D AP of "
        "the --gt frames held out in turn (the default), product = score * p (the paper), "
        "power = score * p**gamma, lidar = the LiDAR score",
    )
    p.add_argument(
        "--blend",
        type=float,
        default=None,
        metavar="B",
        help="a fixed b in [0, 1] for --fusion blend (0: the LiDAR ranking, 1: p alone)",
    )
    p.add_argument(
        "--gamma",
        type=float,
        default=None,
        help="a fixed exponent for --fusion power (default: 0.25 trees, 0.1 MLP)",
    )
    p.add_argument(
        "--rejected",
        choices=["drop", "demote", "keep"],
        default=None,
        help="rejected boxes: drop them (the paper), demote them below every accepted box, "
        "or keep them with their fused score (default: the verifier's)",
    )
    p.add_argument(
        "--method",
        choices=["valid", "clocs"],
        default="valid",
        help="valid: VaLID's verifier; clocs: the CLOCs-style pair fusion (PairFusion), "
        "whose score replaces the LiDAR score (verifier options do not apply)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --model")
    p.set_defaults(func=cmd_fit)

    p = _sub(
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
    p.add_argument("--model", required=True, help="model file from 'valid-sklearn fit'")
    _add_detection_options(p)
    p.add_argument("--image-sizes", help="'frame width height' file (needed by most models)")
    p.add_argument("--frames", help="split file: the frames to verify (default: all found)")
    p.add_argument("--out", required=True, help="output folder (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out as a whole")
    p.add_argument(
        "--keep-rejected",
        action="store_true",
        help="write rejected boxes too (rescored), instead of dropping them",
    )
    _add_scheduler(p)
    p.set_defaults(func=cmd_verify)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``valid-sklearn`` and ``python -m valid_sklearn``."""
    args = build_parser().parse_args(argv)
    if args.progress is not None:  # every bar, the verifier's training bars included
        os.environ[PROGRESS_ENV] = "1" if args.progress else "0"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            args.func(args)
    except (_Fail, ValueError, OSError, KeyError) as exc:
        if args.debug:
            raise
        print(f"valid-sklearn {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        if args.debug:
            raise
        print(
            f"valid-sklearn {args.command}: error: out of memory; expected inputs that fit "
            "(try fewer frames with --frames)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except Exception as exc:  # the promise: one line, never a traceback without --debug
        if args.debug:
            raise
        print(
            f"valid-sklearn {args.command}: error: unexpected {type(exc).__name__}: "
            f"{_one_line(exc)} (rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    return 0


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, KeyError) and exc.args:
        text = f"missing key {exc.args[0]!r}"
    return " ".join(text.split())
