"""The default fit's time: one half of val for each LiDAR with both cameras, CPU seconds.

    python benchmarks/bench_fit.py            # this checkout
    PYTHONPATH=/path/to/other/checkout python benchmarks/bench_fit.py   # another version

Prints the machine, the package version's path and, per LiDAR, the best of ``--repeat``
fits of ``make_valid_pipeline(cameras, image_sizes[, ground_truth=gt])`` on the training
half of seed 1 (the ground truth is passed where the version takes it).
"""

from __future__ import annotations

import argparse
import inspect
import time

from _common import machine

import valid_sklearn
from valid_sklearn import label_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {machine()}\npackage: {valid_sklearn.__file__}")
    data = load_kitti_val()
    takes_gt = "ground_truth" in inspect.signature(make_valid_pipeline).parameters
    extra = {"ground_truth": data.ground_truth} if takes_gt else {}
    train, _ = split_frames(data.frames, seed=1)
    for name, lidar in data.lidar.items():
        part = lidar[lidar["frame"].isin(train)]
        y = label_detections(part, data.ground_truth)
        times = []
        for _ in range(args.repeat):
            pipe = make_valid_pipeline(data.cameras, data.image_sizes, random_state=1, **extra)
            start = time.process_time()
            pipe.fit(part, y)
            times.append(time.process_time() - start)
        print(f"{name:10s} {len(part):6d} boxes  best {min(times):5.1f} s CPU")


if __name__ == "__main__":
    main()
