"""
Tuning with GridSearchCV, GroupKFold by frame and KittiAPScorer
===============================================================

:class:`~valid_sklearn.KittiAPScorer` makes KITTI AP a scikit-learn scorer, so the camera
matching threshold, the network size and the learning rate can be tuned like any other
hyper-parameter. Folds must group boxes by frame: a row-level split would put boxes of one
frame on both sides. Each fold's AP covers the frames present in that fold.

To stay within a minute on two cores this grid trains for 20 epochs on the training half.
"""

# %%
import pandas as pd
from sklearn.model_selection import GridSearchCV, GroupKFold

from valid_sklearn import KittiAPScorer, label_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline

data = load_kitti_val()
lidar, gt = data.lidar["pointgnn"], data.ground_truth
y = label_detections(lidar, gt)
train_frames, _ = split_frames(data.frames, seed=0)
train = lidar["frame"].isin(train_frames).to_numpy()

pipe = make_valid_pipeline(
    data.cameras,
    data.image_sizes,
    verifier="mlp",
    max_epochs=20,
    max_tp_loss=None,
    ground_truth=gt,
    random_state=0,
)
grid = {
    "features__iou_threshold": [0.5, 0.7],
    "verifier__hidden_sizes": [(32, 16), (64, 32)],
    "verifier__lr": [1e-4, 1e-3],
}
scoring = {
    "ap3d_moderate": KittiAPScorer(gt, metric="3d", difficulty="moderate"),
    "ap2d_moderate": KittiAPScorer(gt, metric="2d", difficulty="moderate"),
}
search = GridSearchCV(
    pipe, grid, scoring=scoring, refit="ap3d_moderate", cv=GroupKFold(n_splits=2)
)
search.fit(lidar[train], y[train], groups=lidar["frame"][train].astype(str))

# %%
# Results, best first
# -------------------
res = pd.DataFrame(search.cv_results_)
cols = [
    "param_features__iou_threshold",
    "param_verifier__hidden_sizes",
    "param_verifier__lr",
    "mean_test_ap3d_moderate",
    "mean_test_ap2d_moderate",
]
scores = ["mean_test_ap3d_moderate", "mean_test_ap2d_moderate"]
best_first = res.sort_values("rank_test_ap3d_moderate")[cols]
print(best_first.round({c: 2 for c in scores}).to_string(index=False))
print("best:", search.best_params_)
