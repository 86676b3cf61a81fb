"""No harm on every metric ``evaluate`` prints: the final score's race guarding 2D, BEV, 3D
and AOS AP (the default) against the race on 3D alone, on every shared LiDAR x camera pair,
class, difficulty and metric, over frame splits drawn two ways.

    python benchmarks/measure_no_harm.py [--n-jobs 2] [--variants ...] [--lidars ...]
    python benchmarks/measure_no_harm.py --fresh-splits [--settings Frustum-PointNets]
    python benchmarks/measure_no_harm.py --summarise

One default pipeline (with the training half's ground truth) per (LiDAR, camera setting,
split, variant); the test half is rescored by ``rescore_detections`` and scored by the
package's evaluator (AP R40, every metric and difficulty) against the LiDAR scores.
Variants (the race's admission in brackets where it is not the default's: a candidate's
gain less ``sigmas`` standard errors must reach ``-tolerance`` at every guarded metric and
difficulty):

* ``3d`` -- ``metrics=('3d',)``: 3D AP alone (round 4's race, with 1 sigma and 0.1);
* ``3d+bev`` -- ``metrics=('3d', 'bev')``;
* ``all, no image model`` -- the default metrics, the tree verifier without its image model
  (``p`` is the 3D model's alone);
* ``all`` -- every metric guarded, the image model weighed in where the race finds it pays
  (``a in 0 / 0.5 / 1``: ``p_2d`` alone tried too); ``all (0.5.0: strict)``: 2 sigmas,
  tolerance 0;
* ``all, harm (default)`` -- every metric guarded by ``admission='harm'`` (a loss over
  ``max(0.1, a tenth of the 3D gain)``, or one the frames show beyond that tenth, refuses);
  ``3d, harm`` the same admission on 3D alone; ``all, harm, 1 standard error`` the loss
  taken as the gain less one standard error (a non-inferiority test); the default races the
  image model's floors (``p = max(p_3d, k * p_2d)``, ``FLOORS_2D``) beside its weight, ``all,
  harm, no floor (0.6.0.dev)`` without them (every other variant too, as measured before).

Splits: halves drawn by numpy's ``default_rng`` (the experiment's ``split_frames``; seeds
0-3) and by Python's ``random.Random`` (seeds 1-3), as ``measure_final_score.py``;
``--fresh-splits``: seeds 4-8 of both (no default was chosen on them), rows and summary to
``results/no_harm_fresh.*``. Rows go
to ``benchmarks/results/no_harm.csv``; the summary (per variant: mean gain per metric and
difficulty over the 15 pairs, worst pair mean, worst split, the mean 3D Moderate gain) to
``results/no_harm.txt``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
from _common import machine
from joblib import Parallel, delayed
from measure_final_score import SPLITS, halves

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import LIDARS, SETTINGS
from valid_sklearn.labels import label_detections
from valid_sklearn.metrics import kitti_evaluate
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.rescoring import rescore_detections
from valid_sklearn.tables import known_frames
from valid_sklearn.verifiers._operating_point import FLOORS_2D as DEFAULT_FLOORS

OUT = Path(__file__).resolve().parent / "results"
ALL = ("2d", "bev", "3d", "aos")
VARIANTS = {
    "3d (round 4: 1 sigma, tolerance 0.1)": {"metrics": ("3d",), "sigmas": 1.0, "tolerance": 0.1},
    "3d+bev (1 sigma, tolerance 0.1)": {"metrics": ("3d", "bev"), "sigmas": 1.0, "tolerance": 0.1},
    "all, no image model (1 sigma, tolerance 0.1)": {
        "metrics": ALL, "image_model": False, "sigmas": 1.0, "tolerance": 0.1},
    "all (1 sigma, tolerance 0.1)": {"metrics": ALL, "sigmas": 1.0, "tolerance": 0.1},
    "all, a in 0 / 0.5 / 1 (1 sigma, tolerance 0.1)": {
        "metrics": ALL, "weights_2d": (0.0, 0.5, 1.0), "sigmas": 1.0, "tolerance": 0.1},
    "all (1 sigma, tolerance 0)": {"metrics": ALL, "sigmas": 1.0, "tolerance": 0.0},
    "3d": {"metrics": ("3d",), "admission": "strict"},
    "all, no image model": {"metrics": ALL, "image_model": False, "admission": "strict"},
    "all (0.5.0: strict)": {"metrics": ALL, "admission": "strict"},
    "3d, harm": {"metrics": ("3d",)},
    "all, harm, 1 standard error": {"metrics": ALL, "harm_sigmas": 1.0},
    "all, harm, no floor (0.6.0.dev)": {"metrics": ALL, "floors_2d": ()},
    "all, harm (default)": {"metrics": ALL},
}  # fmt: skip
M, D = ("2d", "aos", "bev", "3d"), ("easy", "moderate", "hard")
#: halves drawn by the same two generators with seeds the defaults were never judged on
FRESH = (("default_rng", (4, 5, 6, 7, 8)), ("random.Random", (4, 5, 6, 7, 8)))


def _one(data, lidar: str, setting: str, kind: str, seed: int, variant: str) -> pd.DataFrame:
    det, gt = data.lidar[lidar], data.ground_truth
    train, test = halves(known_frames(det), kind, seed)
    on_train = det["frame"].isin(train).to_numpy()
    y = label_detections(det, gt)
    from valid_sklearn.fusion import RACE_SIGMAS, RACE_TOLERANCE
    from valid_sklearn.verifiers import _operating_point

    params = dict(VARIANTS[variant])
    if "tolerance" in params:  # the tolerance is the strict admission's
        params.setdefault("admission", "strict")
    image_model = params.pop("image_model", True)
    # the race's constants, as this variant sets them (workers run several variants)
    _operating_point.WEIGHTS_2D = params.pop("weights_2d", (0.0, 0.5))
    # the image model's floors: the default's, or none (the variants measured before them)
    default = "floors_2d" not in params and variant.endswith("(default)")
    _operating_point.FLOORS_2D = DEFAULT_FLOORS if default else params.pop("floors_2d", ())
    _operating_point.RACE_TOLERANCE = params.pop("tolerance", RACE_TOLERANCE)
    _operating_point.RACE_SIGMAS = params.pop("sigmas", RACE_SIGMAS)
    from valid_sklearn.fusion import _race

    _race.HARM_SIGMAS = params.pop("harm_sigmas", 0.0)
    pipe = make_valid_pipeline(
        {c: data.cameras[c] for c in SETTINGS[setting]},
        data.image_sizes,
        ground_truth=gt,
        random_state=seed,
        **params,
    )
    v = pipe.named_steps["verifier"]
    v._IMAGE_MODEL = image_model  # an instance attribute: this fit only
    start = time.process_time()
    pipe.fit(det[on_train], y[on_train])
    fit_s = time.process_time() - start
    rescored = rescore_detections(pipe, det[~on_train])
    keys = ["class", "metric", "difficulty"]
    base = kitti_evaluate(det[~on_train], gt, frames=test).set_index(keys)["ap_r40"]
    ours = kitti_evaluate(rescored, gt, frames=test).set_index(keys)["ap_r40"]
    rows = (ours - base).rename("gain").reset_index()
    b = rows["class"].map(v.fusion_b_)
    lidar_kept = rows["class"].map(lambda c: v.class_thresholds_.get(c, -1) == 0.0)
    return rows.assign(
        lidar_ap=base.to_numpy(),
        lidar=LIDARS[lidar],
        setting=setting,
        split=kind,
        seed=seed,
        variant=variant,
        b=b,
        weight_2d=v.weight_2d_,
        lidar_ranking=lidar_kept,
        fit_s=fit_s,
    )


def summary(rows: pd.DataFrame) -> str:
    """Per variant: mean gain, worst pair mean and worst split per metric and difficulty."""
    lines = []
    cols = [(m, d) for m in M for d in D]
    for variant in VARIANTS:
        own = rows[rows["variant"] == variant]
        if own.empty:
            continue
        g = own.pivot_table(
            index=["lidar", "class", "setting", "split", "seed"],
            columns=["metric", "difficulty"],
            values="gain",
        )[cols]
        pair = g.groupby(level=["lidar", "class", "setting"]).mean()
        table = pd.DataFrame(
            {"mean": g.mean(), "worst pair": pair.min(), "worst split": g.min()}
        ).T
        mod3d = pair[("3d", "moderate")].mean()
        lines += [
            f"== {variant}: {len(pair)} pairs x {len(g) // max(len(pair), 1)} splits; mean 3D "
            f"Moderate gain over the pairs {mod3d:+.2f}; pair means below -0.05: "
            f"{int((pair < -0.05).sum().sum())}; splits below -0.3: "
            f"{int((g < -0.3).sum().sum())}; fit {own['fit_s'].mean():.1f} s CPU",
            table.round(2).to_string(),
            "",
        ]
    return "\n".join(lines)


def frontier(rows: pd.DataFrame) -> str:
    """Per variant: mean 3D Moderate gain against the worst 2D / AOS pair mean and split."""
    out = []
    for variant, own in rows.groupby("variant", sort=False):
        image = own[own["metric"].isin(["2d", "aos"])]
        pair = image.groupby(["lidar", "class", "setting", "metric", "difficulty"])["gain"].mean()
        mod = own[(own["metric"] == "3d") & (own["difficulty"] == "moderate")]
        out.append(
            {
                "variant": variant,
                "3D Moderate (mean of pairs)": mod.groupby(["lidar", "class", "setting"])["gain"]
                .mean()
                .mean(),
                "worst 2D/AOS pair mean": pair.min(),
                "worst 2D/AOS split": image["gain"].min(),
            }
        )
    return pd.DataFrame(out).round(2).to_string(index=False)


def per_pair(rows: pd.DataFrame) -> str:
    """Per variant and pair: mean gain of every metric at Easy and Hard, 3D Moderate."""
    pick = rows[(rows["difficulty"] != "moderate") | (rows["metric"] == "3d")]
    table = pick.pivot_table(
        index=["variant", "lidar", "class", "setting"],
        columns=["metric", "difficulty"],
        values="gain",
    )
    return table.round(2).to_string()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--summarise", action="store_true", help="only summarise saved rows")
    parser.add_argument(
        "--fresh-splits",
        action="store_true",
        help=f"splits no default was judged on ({FRESH}), into results/no_harm_fresh.*",
    )
    parser.add_argument("--lidars", nargs="+", default=list(LIDARS), choices=list(LIDARS))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    args = parser.parse_args()
    pd.set_option("display.width", 250, "display.max_rows", 500, "display.max_columns", 50)
    name = "no_harm_fresh" if args.fresh_splits else "no_harm"
    if not args.summarise:
        data = load_kitti_val()
        jobs = [
            (lidar, setting, kind, seed, variant)
            for variant in args.variants
            for kind, seeds in (FRESH if args.fresh_splits else SPLITS)
            for seed in seeds
            for lidar in args.lidars
            for setting in args.settings
        ]
        t = time.perf_counter()
        parts = Parallel(n_jobs=args.n_jobs)(delayed(_one)(data, *job) for job in jobs)
        wall = time.perf_counter() - t
        rows = pd.concat(parts, ignore_index=True)
        OUT.mkdir(exist_ok=True)
        if args.variants != list(VARIANTS) and (OUT / f"{name}.csv").exists():
            kept = pd.read_csv(OUT / f"{name}.csv")  # the other variants' rows stay
            rows = pd.concat([kept[~kept["variant"].isin(args.variants)], rows])
        rows.to_csv(OUT / f"{name}.csv", index=False)
        head = f"machine: {machine()}\n{len(jobs)} fits in {wall:.0f} s ({args.n_jobs} jobs)\n"
    else:
        rows = pd.read_csv(OUT / f"{name}.csv")
        head = ""
    text = "\n".join(
        [head, summary(rows), "frontier:", frontier(rows), "", "per pair:", per_pair(rows)]
    )
    (OUT / f"{name}.txt").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
