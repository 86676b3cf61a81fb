"""
Which boxes did the camera save, and which did it reject?
=========================================================

Every rescored box carries its range (``distance``) and the camera match that decided it
(``camera``, ``camera_iou``, ``camera_score``), so the question is one ``groupby`` away:
per distance band, how many real boxes and false positives each camera matched, and how
the final score moved them. Then KITTI AP per band, the devkit's way
(``kitti_evaluate(..., by="distance")``), tells where that evidence pays.
"""

# %%
import matplotlib.pyplot as plt
import pandas as pd

from valid_sklearn import kitti_evaluate, label_detections, make_valid_pipeline, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames

data = load_kitti_val()
lidar, gt = data.lidar["ted_s"], data.ground_truth  # the paper's LiDAR detector
y = label_detections(lidar, gt)
train_frames, test_frames = split_frames(data.frames, seed=0)
train = lidar["frame"].isin(train_frames).to_numpy()
pipe = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe.fit(lidar[train], y[train])
boxes = rescore_detections(pipe, lidar[~train])
boxes["real"] = y[~train] == 1

# %%
# The camera evidence, box by box
# -------------------------------
# ``camera`` is the camera whose box matched best (``'none'``: no camera box of the class
# overlapped by the matching IoU). A real box without a camera match is one the camera
# could not vouch for; a false positive with one is a camera mistake.
boxes["band"] = pd.cut(boxes["distance"], [0, 20, 40, 90], labels=["0-20 m", "20-40 m", "40+ m"])
evidence = boxes.groupby(["band", "real", "camera"], observed=True).size().unstack("camera")
print(evidence.fillna(0).astype(int).to_string(), "\n")

# %%
# What the final score did with them: rejected (demoted below every kept box) per band
rejected = boxes.groupby(["band", "real"], observed=True)["accepted"].agg(
    boxes="size", rejected=lambda a: int((~a).sum())
)
rejected["share"] = rejected["rejected"] / rejected["boxes"]
print(rejected.to_string(formatters={"share": "{:.1%}".format}), "\n")

# %%
# Where it pays: 3D AP per distance band, before and after
# ---------------------------------------------------------
before = kitti_evaluate(
    lidar[~train], gt, frames=test_frames, classes=["Car"], metrics=["3d"], by="distance"
)
after = kitti_evaluate(
    boxes, gt, frames=test_frames, classes=["Car"], metrics=["3d"], by="distance"
)
table = before[before["difficulty"] == "moderate"].set_index("stratum")[["n_gt", "ap_r40"]]
table["VaLID"] = after[after["difficulty"] == "moderate"].set_index("stratum")["ap_r40"]
table = table.rename(columns={"ap_r40": "LiDAR only"})
print(table.round(2).to_string())

ax = table[["LiDAR only", "VaLID"]].plot.bar(rot=0, color=["tab:gray", "tab:blue"])
ax.set(
    ylabel="3D AP R40, moderate (%)",
    xlabel="distance band",
    ylim=(0, 100),
    title="TED-S + both cameras: AP per distance band (test half)",
)
plt.tight_layout()
