"""
Bringing your own detector outputs in from files
================================================

Any LiDAR detector that writes KITTI result files (16 columns, one ``NNNNNN.txt`` per
frame) and any camera detector that writes KITTI files or a one-list file
(``image_path cls score x1 y1 x2 y2``) can be used. Here the embedded tables are written to
disk in those formats and read back with :mod:`valid_sklearn.io`, as your own files would be.
The same steps are available from the shell as ``valid-sklearn fit`` / ``verify`` /
``evaluate``.
"""

# %%
import tempfile
from pathlib import Path

import numpy as np

from valid_sklearn import kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.io import (
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    write_kitti_detections,
)
from valid_sklearn.pipeline import make_valid_pipeline

data = load_kitti_val()
work = Path(tempfile.mkdtemp())

# %%
# Write the files a detector would produce
# ----------------------------------------
write_kitti_detections(data.lidar["pointgnn"], work / "lidar" / "data")
cam = data.cameras["fpointnet"]
ids = {"Pedestrian": 1, "Car": 2, "Cyclist": 3}
lines = [
    f"image_2/{f}.png {ids[t]} {s} {x1:.0f} {y1:.0f} {x2:.0f} {y2:.0f}"
    for f, t, s, x1, y1, x2, y2 in cam[
        ["frame", "type", "score", "x1", "y1", "x2", "y2"]
    ].itertuples(index=False)
]
(work / "rgb_detections.txt").write_text("\n".join(lines) + "\n")
sizes = data.image_sizes
(work / "image_sizes.txt").write_text(sizes.to_csv(sep=" ", header=False, index=False))
print(sorted(p.name for p in work.iterdir()))

# %%
# Read them as a user would
# -------------------------
lidar = read_kitti_detections(work / "lidar" / "data")
camera = read_frame_list_detections(work / "rgb_detections.txt", frames=data.frames)
image_sizes = read_image_sizes(work / "image_sizes.txt")
print(lidar.head(3).T)
assert len(lidar) == len(data.lidar["pointgnn"]) and len(camera) == len(cam)

# %%
# Train, verify, write KITTI results the official devkit can read
# ---------------------------------------------------------------
y = label_detections(lidar, data.ground_truth)
first = lidar["frame"].isin(data.frames[::2]).to_numpy()
pipe = make_valid_pipeline(
    {"rgb": camera}, image_sizes, ground_truth=data.ground_truth, random_state=0
)
pipe.fit(lidar[first], y[first])
rescored = rescore_detections(pipe, lidar[~first])
paths = write_kitti_detections(rescored, work / "verified" / "data", frames=data.frames[1::2])
n_accepted = int(rescored["accepted"].sum())
print(
    f"{len(paths)} result files; {n_accepted} of {len(rescored)} boxes accepted, the rest demoted"
)

res = kitti_evaluate(
    read_kitti_detections(work / "verified" / "data"),
    data.ground_truth,
    frames=data.frames[1::2],
    metrics=["3d"],
)
print(res.drop(columns="precision").round(2).to_string(index=False))
np.testing.assert_array_less(0, res["ap_r40"])
