"""``valid-sklearn fit``: label, train and save a model."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._defaults import DEFAULT_MAX_TP_LOSS, DEFAULT_METRICS, PAPER_RECIPE
from ..fusion import ADMISSIONS
from ._inputs import (
    Fail,
    check_camera_classes,
    check_out,
    input_paths,
    parse_cameras,
    parse_class_map,
    read_ground_truth,
    read_lidar,
    read_sizes,
)
from ._parser import add_detection_options, sub_parser

__all__ = ["add_parser", "run"]


def run(args) -> None:
    from ..io import read_frame_list
    from ..tables import known_frames
    from ..training import fit_model

    check_out(Path(args.model), input_paths(args, output="model"), "--model")
    frames = read_frame_list(args.frames) if args.frames else None
    lidar = read_lidar(args, frames)
    cameras = parse_cameras(args.camera, frames, parse_class_map(args.class_map), args.image_sizes)
    check_camera_classes(lidar, cameras)
    if Path(args.model).exists() and not args.overwrite:
        raise Fail(f"{args.model}: exists; pass --overwrite to replace it")
    gt = read_ground_truth(args.gt, frames)
    uncovered = sorted(set(known_frames(lidar, with_rows=True)) - set(known_frames(gt)))
    if uncovered:  # their boxes would all be labelled false
        raise Fail(
            f"{args.gt}: no ground truth for {len(uncovered)} frames the LiDAR boxes are on "
            f"({', '.join(uncovered[:5])}{', ...' if len(uncovered) > 5 else ''}); expected "
            "labels for every training frame (or --frames to pick them)"
        )
    sizes = read_sizes(args.image_sizes, known_frames(lidar))
    if args.method == "clocs":
        valid_only = {
            "--verifier": args.verifier != "hgb",
            "--epochs": args.epochs is not None,
            "--lr": args.lr is not None,
            "--batch-size": args.batch_size is not None,
            "--hidden-sizes": args.hidden_sizes is not None,
            "--early-stopping": args.early_stopping is not None,
            "--threshold": args.threshold is not None,
            "--max-tp-loss": args.max_tp_loss != DEFAULT_MAX_TP_LOSS,
            "--pos-weight": args.pos_weight != 10.0,
            "--fusion": args.fusion is not None,
            "--blend": args.blend is not None,
            "--gamma": args.gamma is not None,
            "--rejected": args.rejected is not None,
            "--metrics": args.metrics is not None,
            "--admission": args.admission is not None,
            "--lidar-3d": args.lidar_3d is not None,
            "--iou-threshold": args.iou_threshold != 0.5,
        }
        given = [flag for flag, on in valid_only.items() if on]
        if given:  # the peer trains its own recipe: an option it would ignore is refused
            raise Fail(f"{given[0]} applies to --method valid, not the CLOCs-style peer")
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
        raise Fail(f"{flag[next(iter(given))]} applies to --verifier mlp only")
    params.update(given)
    for name in ("fusion", "rejected", "lidar_3d"):
        if getattr(args, name) is not None:
            params[name] = getattr(args, name)
    if args.gamma is not None and args.blend is not None:
        raise Fail("--gamma (--fusion power) and --blend (--fusion blend) exclude each other")
    if args.gamma is not None:
        if params.get("fusion", "power") != "power":
            raise Fail(f"--gamma applies to --fusion power, not --fusion {params['fusion']}")
        params["fusion"], params["gamma"] = "power", args.gamma
    if args.blend is not None:
        if params.get("fusion", "blend") != "blend":
            raise Fail(f"--blend applies to --fusion blend, not --fusion {params['fusion']}")
        params["fusion"], params["b"] = "blend", args.blend
    if args.threshold is not None:
        params["threshold"], params["max_tp_loss"] = args.threshold, None
    if args.metrics is not None:
        if params.get("fusion", "blend") != "blend" or "b" in params:
            raise Fail("--metrics guards the race of --fusion blend; a fixed rule is not raced")
        params["metrics"] = tuple(dict.fromkeys(args.metrics))
    if args.admission is not None:
        if params.get("fusion", "blend") != "blend" or "b" in params:
            raise Fail("--admission judges the race of --fusion blend; a fixed rule is not raced")
        params["admission"] = args.admission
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


def add_parser(sub, common) -> None:
    """The ``fit`` subcommand and its options."""
    p = sub_parser(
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
        "--rejected drop --no-lidar-3d.",
        (
            "valid-sklearn fit --lidar lidar/data --camera rgb=rgb_detection_train.txt "
            "--gt label_2 --image-sizes image_sizes.txt --frames train.txt --model model.skops",
            "valid-sklearn fit --lidar openpcdet:ted_s/result.pkl --camera "
            "rgb=rgb_detection_val.txt --gt label_2 --image-sizes image_sizes.txt --frames "
            "half.txt --model ted_s.skops   # TED-S, as OpenPCDet writes it",
            "valid-sklearn fit ... --method clocs --model clocs.skops   # the CLOCs-style peer",
        ),
    )
    add_detection_options(p)
    p.add_argument("--gt", required=True, help="ground truth: label_2 PATH")
    p.add_argument(
        "--image-sizes",
        help="the frames' image sizes: a 'frame width height' file, a folder of the frames' "
        "images (PNG / JPEG headers are read), or one WIDTHxHEIGHT for every frame "
        "(default: KITTI's own sizes, all 7481 frames of its object training set, shipped)",
    )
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
        "--lidar-3d",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the LiDAR-side features (range, 3D size, yaw, crowding) beside the paper's "
        "vector (default: on; --no-lidar-3d is the paper's features)",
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
        help="final score: blend = score**(1-b) * p**b with b chosen per class by KITTI AP "
        "of the --gt frames held out in turn, best in 3D and lowering none of --metrics (the "
        "default), "
        "product = score * p (the paper), power = score * p**gamma, lidar = the LiDAR score",
    )
    p.add_argument(
        "--metrics",
        nargs="+",
        choices=list(DEFAULT_METRICS),  # every KITTI metric
        default=None,
        metavar="METRIC",
        help="the KITTI APs the final score's race may not harm at any difficulty, 3D AP "
        f"being its objective (default: {' '.join(DEFAULT_METRICS)}, every metric evaluate "
        "prints; with 2d or aos the trees also race an image model, weighed into p or as its "
        "floor; 3d alone gains most in 3D, and costs 2D and AOS AP at Easy)",
    )
    p.add_argument(
        "--admission",
        choices=list(ADMISSIONS),
        default=None,
        help="what harms a guarded metric: harm (the default) = a loss over 0.1 AP or over "
        "a tenth of the rule's 3D gain, or one the frames show beyond that tenth; strict "
        "(0.5.0) = any metric and difficulty whose gain less two standard errors is below 0",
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
    p.set_defaults(func=run)
