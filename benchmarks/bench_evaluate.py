"""kitti_evaluate on the Point-GNN val set: Car 2D, BEV, 3D, AOS, three difficulties.

The official C++ devkit needs about 30 s for this on the project's 2-core machine (the figure
in issue 3); the target is at least 15x faster, with the same numbers.
    python benchmarks/bench_evaluate.py
"""

from __future__ import annotations

from pathlib import Path

from _common import best_of, machine

from valid_sklearn.io import read_frame_list, read_kitti_detections, read_kitti_labels
from valid_sklearn.metrics import kitti_evaluate

KITTI = Path(__file__).resolve().parents[2] / "shared" / "kitti"
DEVKIT_SECONDS = 30.0


def main() -> None:
    val = read_frame_list(KITTI / "splits" / "val.txt")
    gt = read_kitti_labels(KITTI / "label_2.tar.gz", frames=val)
    det = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=val)
    t = best_of(lambda: kitti_evaluate(det, gt, frames=val, progress=False))
    res = kitti_evaluate(det, gt, frames=val, progress=False)
    print(f"machine: {machine()}")
    print(f"{len(val)} frames, {len(det)} detections, {len(res)} (metric, difficulty) rows")
    print(
        f"kitti_evaluate {t:.3f} s = {len(val) / t:,.0f} frames/s; "
        f"{DEVKIT_SECONDS / t:.0f}x faster than the devkit's ~{DEVKIT_SECONDS:.0f} s (target 15x)"
    )
    print(res.drop(columns="precision").round(4).to_string(index=False))


if __name__ == "__main__":
    main()
