"""Choose the method's defaults by measurement: every shared LiDAR x camera pair and class,
several frame splits (never the demo's seed 0).

    python benchmarks/measure_defaults.py [--seeds 1 2 3] [--config NAME ...] [--n-jobs 2]

Each configuration is a set of :func:`~valid_sklearn.pipeline.make_valid_pipeline`
parameters; one fit per (LiDAR, camera setting, split) also gives, from its out-of-fold
probabilities, the operating points at several true-positive-loss targets. Rows go to
``benchmarks/results/defaults_<config>.csv``; the summary (mean and spread over the splits)
is printed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
from _common import machine

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import run_experiment
from valid_sklearn.verifiers import PAPER_RECIPE

CONFIGS: dict[str, dict] = {
    # the paper's fixed recipe at p >= 0.5 (round 1's default)
    "paper": {**PAPER_RECIPE, "class_feature": False},
    # converging training: Adam 1e-3, batch 256, early stopping on held-out frames
    "converged": {"max_tp_loss": 0.01},
    "converged_no_class": {"max_tp_loss": 0.01, "class_feature": False},
    "converged_lr3e-3": {"max_tp_loss": 0.01, "lr": 3e-3},
    # ablation: LiDAR-side features the paper does not use
    "converged_3d": {"max_tp_loss": 0.01, "lidar_3d": True},
}
OPERATING_POINTS = (0.0025, 0.005, 0.01, 0.02)
OUT = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--config", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--lidars", nargs="+", default=None)
    parser.add_argument("--controls", action="store_true", help="also the controls/ablations")
    parser.add_argument(
        "--per-class",
        action="store_true",
        help="one verifier per class: PointRCNN split into one table per class",
    )
    parser.add_argument("--n-jobs", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    data = load_kitti_val()
    suffix = ""
    if args.per_class:  # same frames, same splits: each class's table is verified alone
        table = data.lidar["pointrcnn"]
        data.lidar = {
            f"pointrcnn_{c}": table[table["type"] == c] for c in pd.unique(table["type"])
        }
        suffix = "_per_class"
    OUT.mkdir(exist_ok=True)
    pd.set_option("display.width", 250, "display.max_rows", 500)
    for name in args.config:
        params = CONFIGS[name]
        ops = OPERATING_POINTS if params.get("max_tp_loss") is not None else ()
        t = time.perf_counter()
        res = run_experiment(
            data,
            lidars=args.lidars,
            seeds=args.seeds,
            controls=args.controls,
            n_jobs=args.n_jobs,
            operating_points=ops,
            **params,
        )
        elapsed = time.perf_counter() - t
        res.rows.assign(config=name).to_csv(OUT / f"defaults_{name}{suffix}.csv", index=False)
        cols = ["tp_loss", "fp_reduction", "gain_easy", "gain_moderate", "gain_hard"]
        summary = res.summary[cols]
        print(f"\n== {name}: {params}  ({elapsed:.0f} s, seeds {args.seeds})")
        print((summary * [100, 100, 100, 100, 1, 1, 1, 1, 1, 1]).round(2).to_string())


if __name__ == "__main__":
    main()
