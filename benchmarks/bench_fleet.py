"""A synthetic fleet on a LocalCluster: verification and evaluation frames/s, worker memory.

The fleet replicates the real val frames (Point-GNN LiDAR boxes, KITTI labels,
Frustum-PointNets camera boxes) with jittered boxes and new frame ids; partitions are made
on the workers (nothing large travels from the client). Target size (issue 11): 10^6 frames;
six-digit KITTI ids allow exactly that many.

    python benchmarks/bench_fleet.py [--frames 10000 100000] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from _common import machine

VAL_FRAMES = 3769
_BOX = ["x1", "y1", "x2", "y2"]


def _copy(table: pd.DataFrame, copy: int, frames: list[str], jitter: bool) -> pd.DataFrame:
    """Copy ``copy`` of a val table: frame ids shifted, boxes jittered (seeded)."""
    index = {f: i for i, f in enumerate(frames)}
    out = table.copy()
    ids = out["frame"].astype(str).map(index).to_numpy() + copy * VAL_FRAMES
    out["frame"] = pd.Series(ids).map("{:06d}".format).to_numpy()
    if jitter and copy:
        rng = np.random.default_rng(copy)
        shift = rng.normal(0, 1.0, (len(out), 1))  # pixels, the same for a box's corners
        out[_BOX] = out[_BOX].to_numpy() + shift
        out["x"] = out["x"] + 0.05 * shift[:, 0]
        out["score"] = out["score"] * rng.uniform(0.97, 1.03, len(out))
    return out


def _part(kind: str, first: int, last: int, n_frames: int) -> pd.DataFrame:
    from valid_sklearn.datasets import load_kitti_val

    data = load_kitti_val()
    table = {
        "lidar": data.lidar["pointgnn"],
        "gt": data.ground_truth,
        "camera": data.cameras["fpointnet"],
    }[kind]
    parts = [_copy(table, c, data.frames, kind != "gt") for c in range(first, last)]
    out = pd.concat(parts, ignore_index=True)
    out = out[out["frame"].astype(int) < n_frames]
    out.index = out.index + first * 10**6  # distinct indices across partitions
    return out


def fleet(n_frames: int, copies_per_part: int = 3):
    import dask
    import dask.dataframe as dd

    copies = -(-n_frames // VAL_FRAMES)
    bounds = list(range(0, copies, copies_per_part)) + [copies]
    meta = {k: _part(k, 0, 1, 0) for k in ("lidar", "gt", "camera")}
    return {
        k: dd.from_delayed(
            [dask.delayed(_part)(k, a, b, n_frames) for a, b in zip(bounds[:-1], bounds[1:])],
            meta=meta[k],
        )
        for k in meta
    }


def main() -> None:
    from distributed import Client, LocalCluster

    from valid_sklearn import label_detections
    from valid_sklearn.datasets import load_kitti_val
    from valid_sklearn.pipeline import make_valid_pipeline
    from valid_sklearn.scale import kitti_evaluate_dask, rescore_detections_dask

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--memory-limit", default="6GiB", help="per worker")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    data = load_kitti_val()
    lidar = data.lidar["pointgnn"]
    train = lidar[lidar["frame"].isin(data.frames[: VAL_FRAMES // 2])]
    n_max = max(args.frames)
    copies = range(-(-n_max // VAL_FRAMES))
    ids = [(data.image_sizes.index + c * VAL_FRAMES).map("{:06d}".format) for c in copies]
    sizes = pd.concat([data.image_sizes.assign(frame=i) for i in ids], ignore_index=True)
    # trained on half of the real frames; at verification it reads the fleet's cameras
    pipe = make_valid_pipeline(
        {"fpointnet": data.cameras["fpointnet"].iloc[:0]}, sizes, random_state=0
    )
    pipe.fit(train, label_detections(train, data.ground_truth))
    print(
        "| frames | LiDAR boxes | workers | verify s | verify frames/s | evaluate s | "
        "evaluate frames/s | peak worker memory |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for workers in args.workers:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            memory_limit=args.memory_limit,
            dashboard_address=None,
        )
        with Client(cluster) as client:
            for n in args.frames:
                f = dict(zip(fleet(n), client.persist(list(fleet(n).values()))))
                n_boxes = int(f["lidar"].shape[0].compute())
                t = time.perf_counter()
                out = rescore_detections_dask(pipe, f["lidar"], cameras={"fpointnet": f["camera"]})
                out = client.persist(out)
                kept = len(out)
                t_verify = time.perf_counter() - t
                t = time.perf_counter()
                res = kitti_evaluate_dask(out, f["gt"], classes=["Car"], npartitions=4 * workers)
                t_eval = time.perf_counter() - t
                peak = max(client.run(_peak).values()) / 2**30
                print(
                    f"| {n:,} | {n_boxes:,} | {workers} | {t_verify:.1f} | {n / t_verify:,.0f} "
                    f"| {t_eval:.1f} | {n / t_eval:,.0f} | {peak:.2f} GiB |",
                    flush=True,
                )
                assert kept <= n_boxes and len(res) == 12
        cluster.close()


def _peak() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


if __name__ == "__main__":
    main()
