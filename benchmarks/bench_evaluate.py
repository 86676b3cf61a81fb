"""KITTI evaluation of the Point-GNN val set (Car 2D, BEV, 3D, AOS, three difficulties).

Three timings: the stratified evaluation by distance against the plain one (Car 3D),
``kitti_evaluate`` in-process (best of 5, CPU seconds), and the whole
``valid-sklearn evaluate`` command as a user runs it (start-up, reading both archives,
evaluation, printing; best and median of 7, CPU seconds of the child process). The official
devkit, built from its public C++ with ``g++ -O3``, took 14.8-15.9 s of CPU for the same work
on the project's machines (issue 11, measured twice); the goal is at least 15x less.
    python benchmarks/bench_evaluate.py
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _common import machine

from valid_sklearn.io import read_frame_list, read_kitti_detections, read_kitti_labels
from valid_sklearn.metrics import kitti_evaluate

KITTI = Path(__file__).resolve().parents[2] / "shared" / "kitti"
DEVKIT_CPU = (14.8, 15.9)


def _cpu(fn) -> float:
    t = time.process_time()
    fn()
    return time.process_time() - t


def _command_cpu() -> float:
    """CPU seconds (user + system) of one ``valid-sklearn evaluate`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(
        [sys.executable, "-m", "valid_sklearn", "evaluate", "--gt", str(KITTI / "label_2.tar.gz")]
        + ["--det", str(KITTI / "lidar" / "pointgnn_val.tar.gz")]
        + ["--frames", str(KITTI / "splits" / "val.txt")],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    val = read_frame_list(KITTI / "splits" / "val.txt")
    gt = read_kitti_labels(KITTI / "label_2.tar.gz", frames=val)
    det = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=val)
    res = kitti_evaluate(det, gt, frames=val, progress=False)
    inside = min(_cpu(lambda: kitti_evaluate(det, gt, frames=val)) for _ in range(5))
    # the stratified evaluation (Car 3D, 3 distance bands x 3 difficulties) against the plain
    # one of the same rows: target within 2x
    car3d = {"frames": val, "classes": ["Car"], "metrics": ["3d"]}
    plain = min(_cpu(lambda: kitti_evaluate(det, gt, **car3d)) for _ in range(5))
    banded = min(_cpu(lambda: kitti_evaluate(det, gt, by="distance", **car3d)) for _ in range(5))
    whole = [_command_cpu() for _ in range(7)]
    lo, hi = DEVKIT_CPU
    print(f"machine: {machine()}")
    print(f"{len(val)} frames, {len(det)} detections, {len(res)} (metric, difficulty) rows")
    print(f"kitti_evaluate in-process: {inside:.3f} s CPU (best of 5)")
    print(
        f"Car 3D: plain {plain:.3f} s, by distance (3 bands) {banded:.3f} s CPU "
        f"({banded / plain:.2f}x; goal <= 2x)"
    )
    print(
        f"valid-sklearn evaluate, whole process: best {min(whole):.2f} s, median "
        f"{statistics.median(whole):.2f} s, worst {max(whole):.2f} s CPU (7 runs); "
        f"the devkit's {lo}-{hi} s CPU is {lo / max(whole):.1f}-{hi / min(whole):.1f}x that "
        f"(median {statistics.mean(DEVKIT_CPU) / statistics.median(whole):.1f}x; goal 15x)"
    )
    print(res.drop(columns="precision").round(4).to_string(index=False))


if __name__ == "__main__":
    main()
