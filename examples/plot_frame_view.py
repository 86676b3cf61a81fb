"""
What VaLID did to one frame
===========================

Train the verifier on one half of the embedded KITTI val frames (Point-GNN, both cameras),
then look at a test frame: the LiDAR boxes it kept and rejected, with their ``p``, the
camera boxes that matched them, and the ground truth, in the image and from above.
"""

# %%
import numpy as np

from valid_sklearn import label_detections, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.report import FrameDisplay

data = load_kitti_val()
lidar, gt = data.lidar["pointgnn"], data.ground_truth
y = label_detections(lidar, gt)
train_frames, _ = split_frames(data.frames, seed=0)
train = lidar["frame"].isin(train_frames).to_numpy()
pipe = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe.fit(lidar[train], y[train])
rescored = rescore_detections(pipe, lidar[~train], drop_rejected=False)

# %%
# The test frame where the verifier rejected the most false positives
# -------------------------------------------------------------------
false_rejected = (~rescored["accepted"].to_numpy()) & (y[~train] == 0)
per_frame = np.bincount(rescored["frame"].cat.codes[false_rejected], minlength=len(data.frames))
frame = rescored["frame"].cat.categories[per_frame.argmax()]
print(f"frame {frame}: {per_frame.max()} false positives rejected")
FrameDisplay.from_detections(rescored, gt, frame, data.cameras, data.image_sizes)
