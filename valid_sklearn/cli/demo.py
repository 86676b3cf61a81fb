"""``valid-sklearn demo``: the experiment on the embedded data."""

from __future__ import annotations

from pathlib import Path

from ._parser import sub_parser

__all__ = ["add_parser", "run"]


def run(args) -> None:
    from ..experiment import run_demo

    run_demo(
        out=Path(args.out),
        seeds=args.seeds,
        progress=args.progress,
        overwrite=args.overwrite,
        n_jobs=args.n_jobs,
    )


def add_parser(sub, common) -> None:
    """The ``demo`` subcommand and its options."""
    p = sub_parser(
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
    p.set_defaults(func=run)
