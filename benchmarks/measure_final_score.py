"""The final score chosen per class at fit time (``b='auto'``) against fixed rules, on every
shared LiDAR x camera pair, class and difficulty, over frame splits drawn two ways.

    python benchmarks/measure_final_score.py [--verifiers hgb mlp] [--n-jobs 2]
    python benchmarks/measure_final_score.py --verifiers mlp --param "embedding='piecewise'" \
        --splits default_rng:1 default_rng:2 default_rng:3 --out final_score_mlp_piecewise.csv
    python benchmarks/measure_final_score.py --compare final_score_mlp_piecewise.csv ...

One default pipeline (with the training half's ground truth) per (LiDAR, camera setting,
split, verifier). On the test half, every blend ``score**(1 - b) * p**b`` of the grid is
scored by the package's evaluator (3D AP R40 Easy / Moderate / Hard, rejected boxes demoted,
the fitted verifier's probabilities and thresholds), so the chosen rule, round 3's
``score * p**0.25`` (b = 0.2), the product's ranking (b = 0.5) and ``p`` alone (b = 1) are
read off the same fit. Splits: halves drawn by numpy's ``default_rng`` (the experiment's
``split_frames``; seeds 0-3) and by Python's ``random.Random`` (seeds 1-3).
Rows go to ``benchmarks/results/final_score.csv``; a summary is printed.
"""

from __future__ import annotations

import argparse
import ast
import random
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _common import machine
from joblib import Parallel, delayed

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import LIDARS, SETTINGS, split_frames
from valid_sklearn.fusion import race_blends
from valid_sklearn.labels import label_detections
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.tables import known_frames

OUT = Path(__file__).resolve().parent / "results"
#: (how halves are drawn, seeds)
SPLITS = (("default_rng", (0, 1, 2, 3)), ("random.Random", (1, 2, 3)))
D = ("easy", "moderate", "hard")


def halves(frames, kind: str, seed: int) -> tuple[list[str], list[str]]:
    if kind == "default_rng":
        return split_frames(frames, seed)
    shuffled = sorted(frames)
    random.Random(seed).shuffle(shuffled)
    half = len(shuffled) // 2
    return sorted(shuffled[:half]), sorted(shuffled[half:])


def _one(
    data, lidar: str, setting: str, kind: str, seed: int, verifier: str, params: dict
) -> pd.DataFrame:
    det, gt = data.lidar[lidar], data.ground_truth
    train, _ = halves(known_frames(det), kind, seed)
    on_train = det["frame"].isin(train).to_numpy()
    y = label_detections(det, gt)
    X_tr, X_te = det[on_train], det[~on_train]
    pipe = make_valid_pipeline(
        {c: data.cameras[c] for c in SETTINGS[setting]},
        data.image_sizes,
        verifier=verifier,
        ground_truth=gt,
        random_state=seed,
        **params,
    )
    start = time.process_time()
    pipe.fit(X_tr, y[on_train])
    fit_s = time.process_time() - start
    v = pipe.named_steps["verifier"]
    p = pipe.predict_proba(X_te)[:, 1]
    accepted = p >= v.row_thresholds(X_te["type"].astype(str).to_numpy())
    test = race_blends(X_te, p, accepted, gt, n_resamples=2)
    oof = v.fusion_race_.set_index(["class", "b", "difficulty"])
    test = test.join(oof[["gain", "gain_se"]].add_prefix("oof_"), on=["class", "b", "difficulty"])
    test["chosen"] = test["b"] == test["class"].map(v.fusion_b_)
    return test.drop(columns="gain_se").assign(
        lidar=LIDARS[lidar],
        setting=setting,
        split=kind,
        seed=seed,
        verifier=verifier,
        lidar_3d=bool(pipe.named_steps["features"].lidar_3d),
        params=repr(params) if params else "",
        fit_s=fit_s,
    )


def summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per verifier and rule: mean gain, worst split and worst pair mean per difficulty."""
    rules = {
        "chosen (b='auto')": rows["chosen"].astype(bool),
        "score * p**0.25 (b=0.2, round 3)": pd.Series(np.isclose(rows["b"], 0.2), rows.index),
        "s*p ranking (b=0.5)": pd.Series(np.isclose(rows["b"], 0.5), rows.index),
        "p alone (b=1)": pd.Series(np.isclose(rows["b"], 1.0), rows.index),
    }
    out = []
    for verifier, own in rows.groupby("verifier"):
        for name, pick in rules.items():
            g = own[pick.loc[own.index]].pivot_table(
                index=["lidar", "class", "setting", "split", "seed"],
                columns="difficulty",
                values="gain",
            )[list(D)]
            pair = g.groupby(level=["lidar", "class", "setting"]).mean()
            out.append(
                {
                    "verifier": verifier,
                    "rule": name,
                    **{f"mean {d}": g[d].mean() for d in D},
                    **{f"worst split {d}": g[d].min() for d in D},
                    **{f"worst pair {d}": pair[d].min() for d in D},
                    "splits below -0.3": int((g < -0.3).any(axis=1).sum()),
                }
            )
    return pd.DataFrame(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--verifiers", nargs="+", default=["hgb", "mlp"])
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument(
        "--lidar-3d",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="FeatureBuilder's LiDAR-3D features on or off (default: the pipeline's)",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a verifier parameter (Python literal), e.g. embedding='piecewise'; repeatable",
    )
    parser.add_argument(
        "--splits", nargs="+", default=None, metavar="KIND:SEED", help="e.g. default_rng:1"
    )
    parser.add_argument("--lidars", nargs="+", default=list(LIDARS), choices=list(LIDARS))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--out", default="final_score.csv", help="rows file in results/")
    parser.add_argument(
        "--summarise", action="store_true", help="only print the summary of the saved rows"
    )
    parser.add_argument(
        "--compare",
        nargs="+",
        metavar="FILE",
        help="rows files in results/ to set beside the trees of final_score_lidar3d.csv, on "
        "the pairs and splits they share (the chosen rule)",
    )
    args = parser.parse_args()
    if args.summarise:
        return report(pd.read_csv(OUT / args.out))
    if args.compare:
        return compare(args.compare)
    params = {} if args.lidar_3d is None else {"lidar_3d": args.lidar_3d}
    for item in args.param:
        name, _, value = item.partition("=")
        params[name] = ast.literal_eval(value)
    splits = (
        SPLITS
        if args.splits is None
        else [(k, (int(s),)) for k, _, s in (x.partition(":") for x in args.splits)]
    )
    print(f"machine: {machine()}")
    data = load_kitti_val()
    jobs = [
        (lidar, setting, kind, seed, verifier)
        for verifier in args.verifiers
        for kind, seeds in splits
        for seed in seeds
        for lidar in args.lidars
        for setting in args.settings
    ]
    t = time.perf_counter()
    parts = Parallel(n_jobs=args.n_jobs)(delayed(_one)(data, *job, params) for job in jobs)
    rows = pd.concat(parts, ignore_index=True)
    print(f"{len(jobs)} fits in {time.perf_counter() - t:.0f} s")
    OUT.mkdir(exist_ok=True)
    rows.to_csv(OUT / args.out, index=False)
    report(rows)


def compare(files: list[str]) -> None:
    """The chosen rule of each rows file beside the default trees, on shared pairs/splits."""
    pd.set_option("display.width", 250, "display.max_rows", 500)
    trees = pd.read_csv(OUT / "final_score_lidar3d.csv").assign(variant="trees (default)")
    parts = [trees] + [pd.read_csv(OUT / f).assign(variant=f) for f in files]
    keys = ["lidar", "class", "setting", "split", "seed"]
    rows = pd.concat([p[p["chosen"].astype(bool)] for p in parts], ignore_index=True)
    shared = rows.groupby(keys)["variant"].transform("nunique") == len(parts)
    rows = rows[shared]
    g = rows.pivot_table(index=["variant", *keys], columns="difficulty", values="gain")[list(D)]
    pair = g.groupby(level=["variant", "lidar", "class", "setting"]).mean()
    out = pd.DataFrame({f"mean {d}": g[d].groupby(level="variant").mean() for d in D})
    for d in D:
        out[f"worst split {d}"] = g[d].groupby(level="variant").min()
    for d in D:
        out[f"worst pair {d}"] = pair[d].groupby(level="variant").min()
    mod = pair["moderate"].unstack("variant")
    gap = mod.sub(mod["trees (default)"], axis=0)
    out["pairs within 0.1 of the trees (Moderate)"] = (gap >= -0.1).sum()
    out["fit s"] = rows.groupby("variant")["fit_s"].mean()
    print(f"{len(mod)} pairs, {len(g) // len(parts)} (pair, split) rows each")
    print(out.round(2).to_string())
    print(mod.round(2).to_string())


def report(rows: pd.DataFrame) -> None:
    """The summary, then per pair and class the chosen rule's mean and worst split."""
    pd.set_option("display.width", 250, "display.max_rows", 500)
    print(summary(rows).round(2).to_string())
    chosen = rows[rows["chosen"]].pivot_table(
        index=["verifier", "lidar", "class", "setting"], columns="difficulty", values="gain"
    )[list(D)]
    worst = rows[rows["chosen"]].pivot_table(
        index=["verifier", "lidar", "class", "setting"],
        columns="difficulty",
        values="gain",
        aggfunc="min",
    )[list(D)]
    picks = (
        rows[rows["chosen"] & (rows["difficulty"] == "moderate")]
        .groupby(["verifier", "lidar", "class", "setting"])["b"]
        .agg(lambda b: " ".join(f"{x:g}" for x in b))
    )
    print(chosen.join(worst.add_suffix(" worst")).assign(b=picks).round(2).to_string())


if __name__ == "__main__":
    main()
