"""
Quick start: verify Point-GNN boxes with a camera, rescore, evaluate
====================================================================

Train the default VaLID pipeline (a tree-ensemble verifier) on half of the KITTI val
frames, rescore the other half ``score * p**0.25`` with the boxes it rejects kept below
every accepted one, and compare Car AP with the LiDAR detector alone, using the
devkit-exact :func:`~valid_sklearn.kitti_evaluate`.
"""

# %%
# The data: real KITTI ground truth, a LiDAR and two camera detectors
# --------------------------------------------------------------------
import pandas as pd

from valid_sklearn import kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline

data = load_kitti_val()
lidar, gt = data.lidar["pointgnn"], data.ground_truth
print(data.DESCR.splitlines()[0])
print(f"{len(lidar)} Point-GNN boxes on {len(data.frames)} frames")

# %%
# Labels and a split by frame (never by row: boxes of one frame stay together)
# ----------------------------------------------------------------------------
y = label_detections(lidar, gt)  # 1 when 3D IoU >= 0.7 with a ground-truth car
train_frames, test_frames = split_frames(data.frames, seed=0)
train = lidar["frame"].isin(train_frames).to_numpy()
print(f"positives: {y.mean():.1%} of all boxes")

# %%
# Fit FeatureBuilder -> HGBVerifier with the YOLO camera (it likely saw val: optimistic)
# ---------------------------------------------------------------------------------------
pipe = make_valid_pipeline(
    {"yolo": data.cameras["yolo"]}, data.image_sizes, ground_truth=gt, random_state=0
)
pipe.fit(lidar[train], y[train])

rescored = rescore_detections(pipe, lidar[~train])  # every box; rejected ones demoted
kept = rescored["accepted"].to_numpy()
y_test = y[~train]
fp_cut = 1 - (kept & (y_test == 0)).sum() / (y_test == 0).sum()
tp_cut = 1 - (kept & (y_test == 1)).sum() / (y_test == 1).sum()
print(f"false positives removed: {fp_cut:.1%}, true positives lost: {tp_cut:.2%}")

# %%
# KITTI AP before and after
# -------------------------
before = kitti_evaluate(
    lidar[~train], gt, frames=test_frames, classes=["Car"], metrics=["2d", "3d"]
)
after = kitti_evaluate(rescored, gt, frames=test_frames, classes=["Car"], metrics=["2d", "3d"])
table = before[["metric", "difficulty", "ap_r40"]].assign(valid=after["ap_r40"].to_numpy())
print(table.round(2).to_string(index=False))

# %%
# The precision-recall curves behind those numbers
# ------------------------------------------------
from valid_sklearn.report import KittiPRCurveDisplay  # noqa: E402

KittiPRCurveDisplay.from_results(
    {"Point-GNN": before, "VaLID": after}, metric="3d", difficulties=("moderate",)
)

# %%
# Three classes in one pipeline
# -----------------------------
# PointRCNN detects cars, pedestrians and cyclists. The same pipeline takes its table as
# it is: the class reaches the verifier as a one-hot feature, the labels use each class's
# KITTI overlap (0.7 Car, 0.5 Pedestrian and Cyclist), and the operating point is chosen
# per class (at most 0.25% of each class's real boxes rejected, out of fold).
multi = data.lidar["pointrcnn"]
y_multi = label_detections(multi, gt)
train_multi = multi["frame"].isin(train_frames).to_numpy()
pipe3 = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe3.fit(multi[train_multi], y_multi[train_multi])
print("thresholds per class:", pipe3.named_steps["verifier"].class_thresholds_)
scored = rescore_detections(pipe3, multi[~train_multi])
res = pd.concat(
    {
        "PointRCNN": kitti_evaluate(multi[~train_multi], gt, frames=test_frames, metrics=["3d"]),
        "VaLID": kitti_evaluate(scored, gt, frames=test_frames, metrics=["3d"]),
    },
    names=["setting"],
)
print(
    res.reset_index()
    .pivot_table(index=["class", "difficulty"], columns="setting", values="ap_r40", sort=False)
    .round(2)
    .to_string()
)
