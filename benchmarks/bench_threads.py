"""Threads that fit the load: the default fit with busy processes beside it, against the
same fit inside ``threadpool_limits(1)`` and the same fit with free OpenMP pools (round 3).

    python benchmarks/bench_threads.py [--busy 2] [--frames 1800]

The fit is the default pipeline (tree verifier, both cameras, the training frames' ground
truth) on PointRCNN's boxes of ``--frames`` val frames. ``--busy`` processes spin on the
CPU throughout. Target: the default within 1.3x of ``threadpool_limits(1)``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

from _common import machine
from threadpoolctl import threadpool_limits

from valid_sklearn import label_detections, make_valid_pipeline
from valid_sklearn.datasets import load_kitti_val


def _spin(stop):
    while not stop.is_set():
        sum(range(10_000))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--busy", type=int, default=2)
    parser.add_argument("--frames", type=int, default=1800)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    data = load_kitti_val()
    lidar = data.lidar["pointrcnn"]
    part = lidar[lidar["frame"].isin(sorted(data.frames)[: args.frames])]
    y = label_detections(part, data.ground_truth)
    print(f"{len(part)} PointRCNN boxes on {args.frames} frames, {args.busy} busy processes")

    def fit(**params):
        pipe = make_valid_pipeline(
            data.cameras,
            data.image_sizes,
            ground_truth=data.ground_truth,
            random_state=0,
            **params,
        )
        start = time.perf_counter()
        pipe.fit(part, y)
        return time.perf_counter() - start

    stop = mp.Event()
    spinners = [mp.Process(target=_spin, args=(stop,)) for _ in range(args.busy)]
    for p in spinners:
        p.start()
    try:
        rows = {}
        for _ in range(args.repeat):
            rows.setdefault("default (n_threads=1)", []).append(fit())
            with threadpool_limits(1):
                rows.setdefault("inside threadpool_limits(1)", []).append(fit())
            rows.setdefault("free pools (n_threads=None)", []).append(fit(n_threads=None))
    finally:
        stop.set()
        for p in spinners:
            p.join()
    ref = min(rows["inside threadpool_limits(1)"])
    for name, times in rows.items():
        print(f"{name:32s} best {min(times):6.1f} s wall  ({min(times) / ref:.2f}x)")


if __name__ == "__main__":
    main()
