"""Measure fusion scores, rejection and verifiers on every shared LiDAR x camera pair, class
and difficulty, over several frame splits (never the demo's seed 0).

    python benchmarks/measure_fusion.py [--seeds 1 2 3] [--n-jobs 2]

One fit per (LiDAR, camera setting, split, verifier) gives the test-half probabilities and the
out-of-fold probabilities of the training half; every fusion rule and rejection mode is then
scored by the package's evaluator (3D AP R40, Easy / Moderate / Hard) on the test half.
Rows go to ``benchmarks/results/fusion.csv``; the gains over LiDAR only are printed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _common import machine
from joblib import Parallel, delayed

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import LIDARS, SETTINGS
from valid_sklearn.experiment._protocol import _Split  # one split at a time
from valid_sklearn.fusion import fuse_scores
from valid_sklearn.metrics import kitti_evaluate

OUT = Path(__file__).resolve().parent / "results"
#: (name, fusion rule, rejected boxes)
RULES = [
    ("product, drop (paper)", {"fusion": "product"}, "drop"),
    ("product, keep", {"fusion": "product"}, "keep"),
    ("product, demote", {"fusion": "product"}, "demote"),
    ("lidar, drop", {"fusion": "lidar"}, "drop"),
    ("lidar, demote", {"fusion": "lidar"}, "demote"),
    *[(f"power {g}, demote", {"fusion": "power", "gamma": g}, "demote") for g in (0.1, 0.25, 0.5)],
    ("power oof, demote", {"fusion": "power", "gamma": "oof"}, "demote"),
]
#: verifier name -> make_valid_pipeline parameters
VERIFIERS = {
    "mlp": {"verifier": "mlp"},
    "hgb": {"verifier": "hgb"},
    "mlp_quantile": {"verifier": "mlp", "quantiles": 100},
    "mlp_quantile_wide": {"verifier": "mlp", "quantiles": 100, "hidden_sizes": (128, 64)},
}


def _one(data, lidar: str, setting: str, seed: int, verifier: str) -> pd.DataFrame:
    from valid_sklearn.rescoring import rescore_detections

    split = _Split(data, lidar, seed)
    t = time.perf_counter()
    params = VERIFIERS[verifier]
    pipe = split.pipeline(SETTINGS[setting], fusion="power", gamma="auto", **params)
    fit_s = time.perf_counter() - t
    r = rescore_detections(pipe, split.X_te, drop_rejected=False)
    fitted = pipe.named_steps["verifier"]
    p, accepted = r["p_valid"].to_numpy(), r["accepted"].to_numpy()
    score = split.X_te["score"].to_numpy()
    rows = []
    frames = split.test_frames
    for cls in split.classes:
        base = None
        for name, rule, rejected in [("LiDAR only", {"fusion": "lidar"}, "keep"), *RULES]:
            gamma = rule.get("gamma", 1.0)
            if gamma == "oof":
                gamma = fitted.fusion_gamma_.get(cls, 1.0)
            fused = fuse_scores(score, p, accepted, rule["fusion"], gamma, rejected)
            keep = np.ones(len(p), bool) if rejected != "drop" else accepted
            if name == "LiDAR only":
                fused, keep = score, np.ones(len(p), bool)
            det = split.X_te[keep].assign(score=fused[keep])
            ev = kitti_evaluate(
                det,
                data.ground_truth,
                frames=frames,
                classes=[cls],
                metrics=["3d"],
                progress=False,
            ).set_index("difficulty")["ap_r40"]
            row = {
                "lidar": LIDARS[lidar],
                "setting": setting,
                "seed": seed,
                "class": cls,
                "verifier": verifier,
                "rule": name,
                "fit_s": fit_s,
                **{f"ap_{d}": ev[d] for d in ("easy", "moderate", "hard")},
            }
            if base is None:
                base = row
            for d in ("easy", "moderate", "hard"):
                row[f"gain_{d}"] = row[f"ap_{d}"] - base[f"ap_{d}"]
            rows.append(row)
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--lidars", nargs="+", default=list(LIDARS))
    parser.add_argument("--verifiers", nargs="+", default=["mlp", "hgb"], choices=list(VERIFIERS))
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--out", default="fusion.csv")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    data = load_kitti_val()
    jobs = [
        (lidar, setting, seed, v)
        for lidar in args.lidars
        for setting in SETTINGS
        for seed in args.seeds
        for v in args.verifiers
    ]
    t = time.perf_counter()
    parts = Parallel(n_jobs=args.n_jobs)(delayed(_one)(data, *job) for job in jobs)
    rows = pd.concat(parts, ignore_index=True)
    OUT.mkdir(exist_ok=True)
    rows.to_csv(OUT / args.out, index=False)
    print(f"{len(jobs)} fits in {time.perf_counter() - t:.0f} s")
    pd.set_option("display.width", 250, "display.max_rows", 1000)
    gains = ["gain_easy", "gain_moderate", "gain_hard"]
    table = rows.groupby(["verifier", "rule", "lidar", "class", "setting"], sort=False)[gains]
    print(table.mean().round(2).to_string())
    worst = rows.groupby(["verifier", "rule"], sort=False)[gains]
    print("\nmean over pairs and splits / worst pair-mean:")
    pair_mean = rows.groupby(["verifier", "rule", "lidar", "class", "setting"], sort=False)[
        gains
    ].mean()
    print(
        pd.concat(
            [
                worst.mean().round(2),
                pair_mean.groupby(["verifier", "rule"], sort=False)
                .min()
                .round(2)
                .add_prefix("min_"),
            ],
            axis=1,
        ).to_string()
    )


if __name__ == "__main__":
    main()
