"""``valid-sklearn demo``: the experiment on the embedded data."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._parser import sub_parser

__all__ = ["add_parser", "run"]

#: ``--settings`` names -> the experiment's camera settings
_SETTINGS = {"fpointnet": "Frustum-PointNets", "yolo": "YOLO (saw val)", "both": "both cameras"}


#: numpy's RandomState takes seeds in [0, 2**32)
_MAX_SEED = 2**32 - 1


def _check(args) -> None:
    """Refuse, naming the option, what the experiment could not run."""
    from ._inputs import Fail

    if args.jobs == 0 or args.jobs < -1:
        raise Fail(f"--jobs {args.jobs}: expected -1 (every core) or a positive number of fits")
    seeds = args.seeds or []
    bad = [s for s in seeds if not 0 <= s <= _MAX_SEED]
    if bad:
        raise Fail(f"--seeds {bad[0]}: expected seeds in [0, {_MAX_SEED}]")
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise Fail(f"--seeds: seed {twice[0]} given twice; expected each frame split once")


def run(args) -> None:
    from ..experiment import run_demo
    from ._inputs import check_out

    _check(args)
    check_out(Path(args.out), [])

    run_demo(
        out=Path(args.out),
        seeds=args.seeds,
        full=args.full,
        lidars=args.lidars,
        settings=None if args.settings is None else [_SETTINGS[s] for s in args.settings],
        controls=args.controls,
        frame_views=args.frame_views,
        progress=args.progress,
        overwrite=args.overwrite,
        n_jobs=args.jobs,
    )


def add_parser(sub, common) -> None:
    """The ``demo`` subcommand and its options."""
    p = sub_parser(
        sub,
        "demo",
        [common],
        "does VaLID help, and against what? The experiment on the embedded KITTI val data",
        "Train on one half of the 3769 embedded KITTI val frames and test on the other: for "
        "each LiDAR detector (Point-GNN; PointRCNN, Car + Pedestrian + Cyclist; TED-S, the "
        "paper's), LiDAR only, VaLID, the paper's VaLID recipe and the CLOCs-style peer side "
        "by side with both cameras, the paper's Tables I and III and its TED-S rows beside "
        "ours; prints the tables and writes CSV tables and PNG figures. About 2 minutes on 2 "
        "cores. --full is the whole study (every camera setting, the controls, three frame "
        "splits, frame views): about 9 minutes there (README).",
        (
            "valid-sklearn demo --out demo_out",
            "valid-sklearn demo --full --out study   # the README's tables",
            "valid-sklearn demo --lidars ted_s --settings fpointnet yolo --seeds 1 2",
        ),
        reads_files=False,
    )
    p.add_argument("--out", default="demo_out", help="folder for CSV tables and figures")
    p.add_argument(
        "--full",
        action="store_true",
        help="the whole study: --settings fpointnet yolo both --controls --frame-views "
        "--seeds 0 1 2 (about 4-5x the default's time)",
    )
    p.add_argument(
        "--lidars",
        nargs="+",
        choices=["pointgnn", "pointrcnn", "ted_s"],
        default=None,
        help="LiDAR detectors (default: all three; PointRCNN's three classes cost most)",
    )
    p.add_argument(
        "--settings",
        nargs="+",
        choices=list(_SETTINGS),
        default=None,
        help="camera settings, each a third of the fits (default: both; --full: all three)",
    )
    p.add_argument(
        "--controls",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the controls: no camera, a LiDAR score cut, MatchVerifier, the MLP, the paper's "
        "features (about 2x the fits; default: with --full)",
    )
    p.add_argument(
        "--frame-views",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="draw a few test frames (one more fit; default: with --full)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="one frame split per seed, each the whole cost again (default: 0; --full: 0 1 2)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    p.add_argument(
        "--jobs",
        "--n-jobs",
        dest="jobs",
        type=int,
        default=-1,
        help="fits in parallel (-1: every core)",
    )
    p.set_defaults(func=run)
