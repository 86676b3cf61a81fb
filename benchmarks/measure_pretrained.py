"""A verifier for a LiDAR detector it has never seen, without its labels: leave one LiDAR
out, against the same pair trained on its own labels.

    python benchmarks/measure_pretrained.py [--n-jobs 2]
    python benchmarks/measure_pretrained.py --summarise

For every shipped LiDAR (the target) and every split: :func:`fit_label_free` on the other
two LiDARs x both cameras, on the training half; applied label-free (``SavedModel.rescore``:
scores ranked within the target's test-half outputs) to the target with each camera on the
test half. Beside it, the default pipeline trained on the target's own training-half labels
with the same camera, and the shipped ``pretrained:kitti`` (trained on all three, half A)
on half B. Gains are AP R40 over the LiDAR scores, every metric and difficulty, by the
package's evaluator. Splits: the shipped halves (A trains, B tests) and halves drawn by
``split_frames`` (seeds 1, 2). Rows go to ``results/pretrained.csv``, the summary to
``results/pretrained.txt``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import pandas as pd
from _common import machine
from joblib import Parallel, delayed

from valid_sklearn import load_pretrained
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import LIDARS, split_frames
from valid_sklearn.io import read_frame_list
from valid_sklearn.labels import label_detections
from valid_sklearn.metrics import kitti_evaluate
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.pretrained import fit_label_free
from valid_sklearn.rescoring import rescore_detections
from valid_sklearn.tables import ValidSklearnWarning, known_frames

OUT = Path(__file__).resolve().parent / "results"
SPLITS = Path(__file__).resolve().parents[2] / "shared" / "kitti" / "splits"
CAMERAS = {"fpointnet": "Frustum-PointNets", "yolo": "YOLO (saw val)"}
KEYS = ["class", "metric", "difficulty"]


def halves(data, split: str):
    if split == "half A / B":
        return read_frame_list(SPLITS / "val_half_a.txt"), read_frame_list(
            SPLITS / "val_half_b.txt"
        )
    return split_frames(sorted(data.frames), int(split.split()[-1]))


def _gains(data, rescored, lidar, frames) -> pd.DataFrame:
    gt = data.ground_truth
    base = kitti_evaluate(lidar, gt, frames=frames).set_index(KEYS)["ap_r40"]
    ours = kitti_evaluate(rescored, gt, frames=frames).set_index(KEYS)["ap_r40"]
    return (ours - base).rename("gain").reset_index()


def thinned(det: pd.DataFrame, keep: float) -> pd.DataFrame:
    """The detector as if written with a higher score floor: each class's top ``keep``."""
    if keep >= 1:
        return det
    floor = det.groupby("type", observed=True)["score"].transform(lambda s: s.quantile(1 - keep))
    return det[(det["score"] >= floor).to_numpy()]


def _one(data, target, split, densities, lidar_3d="auto", scores="confirmed",
         options=None) -> pd.DataFrame:  # fmt: skip
    warnings.simplefilter("ignore", ValidSklearnWarning)  # classes passing through
    train, test = halves(data, split)
    others = {k: t for k, t in data.lidar.items() if k != target}
    start = time.process_time()
    model = fit_label_free(
        others,
        data.cameras,
        data.ground_truth,
        data.image_sizes,
        train,
        lidar_3d=lidar_3d,
        scores=scores,
        **(options or {}),
    )
    fit_s = time.process_time() - start
    det = data.lidar[target]
    on_test = det["frame"].astype(str).isin(test).to_numpy()
    rows = []
    for cam, label in CAMERAS.items():
        per_camera = []
        cam_test = data.cameras[cam][data.cameras[cam]["frame"].astype(str).isin(test)]
        for keep in densities:  # the target re-written at other densities
            part = thinned(det[on_test], keep)
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always", ValidSklearnWarning)
                unseen = model.rescore(part, {"any name": cam_test}, data.image_sizes)
            fired = [str(w.message) for w in said if "not trained on a detector" in str(w.message)]
            per_camera.append(_gains(data, unseen, part, test).assign(
                kind="unseen, no labels" if keep >= 1 else f"unseen, top {keep:.0%}",
                guard=" | ".join(fired)))  # fmt: skip
        own = make_valid_pipeline({cam: data.cameras[cam]}, data.image_sizes,
                                  ground_truth=data.ground_truth, random_state=0)  # fmt: skip
        on_train = det["frame"].astype(str).isin(train).to_numpy()
        y = label_detections(det[on_train], data.ground_truth)
        own.fit(det[on_train], y)
        mine = rescore_detections(own, det[on_test])
        per_camera.append(_gains(data, mine, det[on_test], test).assign(kind="own labels"))
        if split == "half A / B":
            shipped = load_pretrained("kitti").rescore(det[on_test], {cam: cam_test},
                                                       data.image_sizes)  # fmt: skip
            per_camera.append(
                _gains(data, shipped, det[on_test], test).assign(kind="pretrained:kitti")
            )
        rows += [r.assign(camera=label) for r in per_camera]
    out = pd.concat(rows, ignore_index=True)
    reading = model.features["class_reading"]  # each class's chosen feature set and share
    return out.assign(
        lidar=LIDARS[target],
        split=split,
        fit_s=fit_s,
        chosen=model.fusion,
        share=out["class"].map(lambda c: reading.get(c, {}).get("quantile_share")),
        lidar_3d=out["class"].map(lambda c: reading.get(c, {}).get("lidar_3d")),
    )


def summary(rows: pd.DataFrame) -> str:
    """Per target LiDAR and camera: mean 3D gain E/M/H per kind, and the Moderate ratio."""
    three = rows[rows["metric"] == "3d"]
    index, d = ["lidar", "class", "camera", "kind"], ["easy", "moderate", "hard"]
    t = three.pivot_table(index=index, columns="difficulty", values="gain")[d]
    worst = three.pivot_table(index=index, columns="difficulty", values="gain", aggfunc="min")[d]
    t = t.join(worst.add_suffix(" worst"))
    unseen = t.xs("unseen, no labels", level="kind")["moderate"]
    own = t.xs("own labels", level="kind")["moderate"]
    ratio = (unseen / own).rename("unseen / own (Moderate)")
    other = rows[rows["metric"] != "3d"].pivot_table(
        index=["lidar", "class", "camera", "kind"], columns=["metric", "difficulty"], values="gain"
    )
    fired = rows[rows["guard"].fillna("") != ""] if "guard" in rows else rows.iloc[:0]
    guard = "the guard fired on no held-out detector" if fired.empty else (
        "the guard fired:\n" + fired[["lidar", "camera", "kind", "split", "guard"]]
        .drop_duplicates().to_string(index=False))  # fmt: skip
    return "\n".join([
        guard, "",
        "3D AP R40 gain over the LiDAR scores (mean over splits; worst split):",
        t.round(2).to_string(), "", ratio.round(2).to_string(), "",
        "2D / BEV / AOS (mean over splits):", other.round(2).to_string(),
    ])  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--splits", nargs="+", default=["half A / B", "seed 1", "seed 2"])
    parser.add_argument("--summarise", action="store_true")
    parser.add_argument(
        "--densities",
        nargs="+",
        type=float,
        default=[1.0, 0.7, 0.4],
        help="the target's share of boxes kept (its top scores per class)",
    )
    parser.add_argument("--tag", default="", help="suffix of the results files")
    parser.add_argument(
        "--lidar-3d",
        action=argparse.BooleanOptionalAction,
        default="auto",
        help="the label-free fit with (--lidar-3d) or without (--no-lidar-3d) the LiDAR-side "
        "3D block (default: chosen by the held-out teachers' races, lidar_3d='auto')",
    )
    parser.add_argument(
        "--scores",
        choices=["quantile", "confirmed"],
        default="confirmed",
        help="what the label-free fit reads as a LiDAR score (fit_label_free(scores=...))",
    )
    parser.add_argument(
        "--metrics",
        nargs="+",
        default=None,
        help="what the held-out races may not lower (fit_label_free(metrics=...))",
    )
    parser.add_argument(
        "--admission",
        choices=["strict", "harm"],
        default=None,
        help="the held-out races' admission (default: fit_label_free's, strict)",
    )
    args = parser.parse_args()
    options = {k: v for k, v in (("metrics", args.metrics and tuple(args.metrics)),
                                 ("admission", args.admission)) if v}  # fmt: skip
    pd.set_option("display.width", 250, "display.max_rows", 500, "display.max_columns", 50)
    head = ""
    if args.summarise:
        rows = pd.read_csv(OUT / f"pretrained{args.tag}.csv")
    else:
        data = load_kitti_val()
        assert known_frames(data.ground_truth)  # the embedded copy, all val frames
        jobs = [(t, s) for s in args.splits for t in LIDARS]
        start = time.perf_counter()
        parts = Parallel(n_jobs=args.n_jobs)(
            delayed(_one)(data, *job, args.densities, args.lidar_3d, args.scores, options)
            for job in jobs
        )
        rows = pd.concat(parts, ignore_index=True)
        rows.to_csv(OUT / f"pretrained{args.tag}.csv", index=False)
        head = (f"machine: {machine()}\n{len(jobs)} leave-one-out fits in "
                f"{time.perf_counter() - start:.0f} s ({args.n_jobs} jobs)\n")  # fmt: skip
    text = head + summary(rows)
    (OUT / f"pretrained{args.tag}.txt").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
