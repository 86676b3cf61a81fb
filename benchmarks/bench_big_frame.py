"""One frame with 2,000,000 LiDAR boxes: time and memory of evaluation and verification.

The frame is the real val frame with the most cars, and its detections are real Point-GNN
boxes from all val frames (sampled with replacement, jittered) plus jittered copies of the
frame's own labels, so every label has thousands of candidates. Peak memory is the process's
high-water mark (reset before each run) minus what it held before it. Verification uses
the default pipeline trained on the first half of the real val frames (Point-GNN with
Frustum-PointNets), against that frame's real camera boxes. For comparison, the same
verification of 2,000,000 boxes spread over frames as real ones are: the val set replicated
125 times under new frame ids, with its camera boxes and image sizes.
    python benchmarks/bench_big_frame.py [n_boxes]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _common import machine

from valid_sklearn import label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.io import read_frame_list, read_kitti_detections, read_kitti_labels
from valid_sklearn.metrics import kitti_evaluate
from valid_sklearn.pipeline import make_valid_pipeline

KITTI = Path(__file__).resolve().parents[2] / "shared" / "kitti"
MiB = 2**20


def _status(field: str) -> int:
    with open("/proc/self/status") as f:
        line = next(ln for ln in f if ln.startswith(field + ":"))
    return int(line.split()[1]) * 1024


def big_frame(n: int, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    val = read_frame_list(KITTI / "splits" / "val.txt")
    gt = read_kitti_labels(KITTI / "label_2.tar.gz", frames=val)
    det = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=val)
    frame = gt.loc[gt["type"] == "Car", "frame"].value_counts().index[0]
    labels = gt[gt["frame"] == frame]
    rng = np.random.default_rng(seed)
    own = labels[labels["type"].isin(["Car", "Van"])].assign(type="Car", score=0.5)
    near = own.sample(n // 10, replace=True, random_state=seed)
    far = det.sample(n - len(near), replace=True, random_state=seed)
    boxes = pd.concat([near, far], ignore_index=True)
    boxes[["x1", "x2"]] += rng.normal(0, 3, (len(boxes), 1))
    boxes[["x", "z"]] += rng.normal(0, 0.3, (len(boxes), 2))
    boxes["score"] = rng.uniform(0, 1, len(boxes))
    boxes["frame"] = pd.Categorical([frame] * len(boxes), categories=[frame])
    return boxes[det.columns], labels


def many_frames(copies: int) -> dict[str, pd.DataFrame]:
    """The embedded val tables replicated ``copies`` times under new frame ids."""
    data = load_kitti_val()
    index = {f: i for i, f in enumerate(data.frames)}

    def replicate(table: pd.DataFrame) -> pd.DataFrame:
        ids = table["frame"].astype(str).map(index).to_numpy()
        parts = [table.assign(frame=ids + c * len(index)) for c in range(copies)]
        out = pd.concat(parts, ignore_index=True)
        out["frame"] = out["frame"].map("{:06d}".format)
        return out

    return {
        "lidar": replicate(data.lidar["pointgnn"]),
        "camera": replicate(data.cameras["fpointnet"]),
        "sizes": replicate(data.image_sizes),
    }


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    det, gt = big_frame(n)
    frames = [str(gt["frame"].iloc[0])]
    size = det.memory_usage(deep=True).sum()
    print(f"machine: {machine()}")
    print(
        f"one frame ({frames[0]}): {len(det):,} detections, {len(gt)} labels, "
        f"{len(det) * len(gt):,} box pairs; the detection table holds {size / MiB:,.0f} MiB"
    )
    data = load_kitti_val()
    lidar = data.lidar["pointgnn"]
    train = lidar[lidar["frame"].isin(data.frames[: len(data.frames) // 2])]
    cameras = {"fpointnet": data.cameras["fpointnet"]}
    pipe = make_valid_pipeline(cameras, data.image_sizes, random_state=0)
    pipe.fit(train, label_detections(train, data.ground_truth))
    out = _measure("verify", lambda: rescore_detections(pipe, det, drop_rejected=False))
    print(
        f"verified: {int(out['accepted'].sum()):,} of {len(out):,} boxes kept; the result "
        f"table holds {out.memory_usage(deep=True).sum() / MiB:,.0f} MiB"
    )
    for max_boxes in (500_000, None):
        res = _measure(
            f"evaluate, max_boxes={max_boxes}",
            lambda m=max_boxes: kitti_evaluate(det, gt, frames, ["Car"], max_boxes=m),
        )
    print(res.drop(columns="precision").round(2).to_string(index=False))
    fleet = many_frames(125)
    lidar = fleet["lidar"]
    print(
        f"{lidar['frame'].nunique():,} frames, {len(lidar):,} detections "
        f"({lidar.memory_usage(deep=True).sum() / MiB:,.0f} MiB), "
        f"{len(fleet['camera']):,} camera boxes"
    )
    pipe = make_valid_pipeline({"fpointnet": fleet["camera"]}, fleet["sizes"], random_state=0)
    pipe.fit(train, label_detections(train, data.ground_truth))
    _measure("verify", lambda: rescore_detections(pipe, lidar, drop_rejected=False))


def _measure(what: str, fn):
    before = _status("VmRSS")
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # reset the high-water mark
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    peak = _status("VmHWM") - before
    print(
        f"{what}: {wall:.1f} s wall, {cpu:.1f} s CPU, peak {peak / MiB:,.0f} MiB over the "
        f"{before / MiB:,.0f} MiB held before",
        flush=True,
    )
    return out


if __name__ == "__main__":
    main()
