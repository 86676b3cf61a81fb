"""Do the optional features pay off? Matched flags and zero weights for ignored boxes.

Same protocol as the demo (seeded half split of the val frames, Point-GNN + both cameras),
three seeds each:
    python benchmarks/measure_options.py
"""

from __future__ import annotations

import pandas as pd
from _common import machine

from valid_sklearn import kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import make_valid_pipeline, split_frames


def main() -> None:
    data = load_kitti_val()
    lidar, gt = data.lidar["pointgnn"], data.ground_truth
    y, ignored = label_detections(lidar, gt, return_ignored=True)
    rows = []
    for seed in (0, 1, 2):
        train_frames, test_frames = split_frames(data.frames, seed)
        tr = lidar["frame"].isin(train_frames).to_numpy()
        base = kitti_evaluate(
            lidar[~tr], gt, frames=test_frames, classes=["Car"], metrics=["3d"], progress=False
        )["ap_r40"].iloc[1]
        for name, flag, weights in (
            ("default", False, None),
            ("matched_flag", True, None),
            ("ignored weight 0", False, (~ignored[tr]).astype(float)),
        ):
            pipe = make_valid_pipeline(
                data.cameras, data.image_sizes, matched_flag=flag, random_state=seed
            )
            pipe.fit(lidar[tr], y[tr], verifier__sample_weight=weights)
            r = rescore_detections(pipe, lidar[~tr], drop_rejected=False)
            kept, yt = r["accepted"].to_numpy(), y[~tr]
            ap = kitti_evaluate(
                r[kept], gt, frames=test_frames, classes=["Car"], metrics=["3d"], progress=False
            )["ap_r40"].iloc[1]
            rows.append(
                {
                    "seed": seed,
                    "variant": name,
                    "fp_reduction": 1 - (kept & (yt == 0)).sum() / (yt == 0).sum(),
                    "tp_loss": 1 - (kept & (yt == 1)).sum() / (yt == 1).sum(),
                    "ap3d_mod_gain": ap - base,
                }
            )
    table = pd.DataFrame(rows)
    print(f"machine: {machine()}")
    print(
        table.groupby("variant")[["fp_reduction", "tp_loss", "ap3d_mod_gain"]]
        .agg(["mean", "std"])
        .round(4)
        .to_string()
    )


if __name__ == "__main__":
    main()
