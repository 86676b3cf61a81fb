"""
Where do the false positives live, and which ones does VaLID remove?
====================================================================

Detection tables are pandas DataFrames, so the analysis is plain pandas: bin the LiDAR false
positives (3D IoU < 0.7) by distance, box height in the image and score band, before and
after verification with both cameras.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from valid_sklearn import label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline

data = load_kitti_val()
lidar, gt = data.lidar["pointgnn"], data.ground_truth
y = label_detections(lidar, gt)
train_frames, _ = split_frames(data.frames, seed=0)
train = lidar["frame"].isin(train_frames).to_numpy()
pipe = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe.fit(lidar[train], y[train])
test = rescore_detections(pipe, lidar[~train], drop_rejected=False)
test["real"] = y[~train] == 1

# %%
# False positives by distance, image height and LiDAR score
# ----------------------------------------------------------
test["distance (m)"] = pd.cut(np.hypot(test["x"], test["z"]), [0, 10, 20, 30, 40, 50, 90])
test["height (px)"] = pd.cut(test["y2"] - test["y1"], [0, 25, 40, 60, 100, 400])
test["score band"] = pd.qcut(test["score_lidar"], 5)
fp = test[~test["real"]]
for by in ("distance (m)", "height (px)", "score band"):
    table = fp.groupby(by, observed=True)["accepted"].agg(before="size", after="sum")
    table["removed"] = 1 - table["after"] / table["before"]
    print(table.to_string(formatters={"removed": "{:.0%}".format}), "\n")

# %%
# The same by distance, as a picture
# ----------------------------------
table = fp.groupby("distance (m)", observed=True)["accepted"].agg(before="size", after="sum")
ax = table.plot.bar(rot=0, color=["tab:gray", "tab:blue"])
ax.set(ylabel="False positives", title="Point-GNN false positives before / after VaLID")
plt.tight_layout()
