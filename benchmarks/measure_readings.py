"""Every candidate reading of the label-free fit on a LiDAR it has never seen: what each
(LiDAR-side block, quantile share) gives the held-out detector, beside what the teachers'
races said of it, so that the rule choosing among them is judged on detectors it did not see.

    python benchmarks/measure_readings.py [--n-jobs 2] [--splits ...]

For every shipped LiDAR (the target) and split, as ``measure_pretrained.py``: the candidates
of :func:`fit_label_free` fitted once on the two other LiDARs x both cameras (training half),
then each candidate alone applied label-free to the target with each camera (test half).
Rows (``results/readings.csv``): the held-out gain per candidate, class, camera, metric and
difficulty; ``results/readings_race.csv``: each candidate's races on the teachers held out
(gain and standard error per detector, class, blend, metric and difficulty) and the value
``fit_label_free`` chooses by.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import pandas as pd
from _common import machine
from joblib import Parallel, delayed
from measure_pretrained import CAMERAS, _gains, halves

from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import LIDARS
from valid_sklearn.pretrained import (
    QUANTILE_SHARES,
    UNSEEN_METRICS,
    _candidates,
    _label_free_model,
)
from valid_sklearn.tables import ValidSklearnWarning

OUT = Path(__file__).resolve().parent / "results"


def _one(data, target, split) -> tuple[pd.DataFrame, pd.DataFrame]:
    warnings.simplefilter("ignore", ValidSklearnWarning)  # classes passing through
    train, test = halves(data, split)
    others = {k: t for k, t in data.lidar.items() if k != target}
    fits = _candidates(others, data.cameras, data.ground_truth, data.image_sizes, train,
                       "confirmed", list(QUANTILE_SHARES), [False, True], UNSEEN_METRICS, 0,
                       {})  # fmt: skip
    det = data.lidar[target]
    det = det[det["frame"].astype(str).isin(test).to_numpy()]
    rows, races = [], []
    for key, (_, verifier, values) in fits.items():
        tag = {"lidar_3d": key[0], "share": key[1]}
        model = _label_free_model(fits, dict.fromkeys(values, key), "confirmed", others, train)
        for cam, label in CAMERAS.items():
            cam_test = data.cameras[cam][data.cameras[cam]["frame"].astype(str).isin(test)]
            out = model.rescore(det, {"any name": cam_test}, data.image_sizes)
            rows.append(_gains(data, out, det, test).assign(camera=label, **tag))
        race = verifier.fusion_race_.assign(**tag)
        races.append(race.assign(value=race["class"].map(values)))
    where = {"lidar": LIDARS[target], "split": split}
    return (pd.concat(rows, ignore_index=True).assign(**where),
            pd.concat(races, ignore_index=True).assign(**where))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument(
        "--splits", nargs="+", default=["half A / B", "seed 1", "seed 2", "seed 3", "seed 4"]
    )
    args = parser.parse_args()
    data = load_kitti_val()
    jobs = [(t, s) for s in args.splits for t in LIDARS]
    start = time.perf_counter()
    parts = Parallel(n_jobs=args.n_jobs)(delayed(_one)(data, *job) for job in jobs)
    pd.concat([p[0] for p in parts], ignore_index=True).to_csv(OUT / "readings.csv", index=False)
    pd.concat([p[1] for p in parts], ignore_index=True).to_csv(
        OUT / "readings_race.csv", index=False
    )
    print(f"machine: {machine()}\n{len(jobs)} fits in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
