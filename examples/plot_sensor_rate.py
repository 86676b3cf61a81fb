"""
VaLID at sensor rate: val frames replayed at 10 Hz
==================================================

A perception stack hands the verifier one frame at a time: the LiDAR detector's boxes and
the camera detectors' boxes of the same frame, as they come. :class:`~valid_sklearn.FrameVerifier`
reads the fitted pipeline once and rescores each frame on plain numpy arrays. Here the
default pipeline (TED-S, both cameras) is trained on one half of the val frames, then val
frames are replayed on a 10 Hz clock, as a KITTI LiDAR spins, and the time of every call is
recorded. The results are the batch's, bit for bit.
"""

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.experiment import split_frames
from valid_sklearn.frame_columns import iter_frames

data = load_kitti_val()
lidar, gt = data.lidar["ted_s"], data.ground_truth
train_frames, test_frames = split_frames(data.frames, seed=0)
train = lidar[lidar["frame"].isin(train_frames)]
pipe = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe.fit(train, label_detections(train, gt))
verifier = FrameVerifier(pipe)

# %%
# The replay
# ----------
# 150 held-out frames (15 s of driving), each started on the 10 Hz clock; the LiDAR and
# camera boxes of a frame arrive together as numpy columns.
frames = list(iter_frames(lidar, data.cameras, frames=test_frames[:150]))
period, start = 0.1, time.perf_counter()
latency, results = [], []
for k, (frame, boxes, cameras) in enumerate(frames):
    time.sleep(max(0.0, start + k * period - time.perf_counter()))
    t = time.perf_counter()
    results.append(verifier.verify(boxes, cameras, frame=frame))
    latency.append((time.perf_counter() - t) * 1e3)
latency = np.array(latency)
print(
    f"per frame: median {np.median(latency):.2f} ms, p95 {np.percentile(latency, 95):.2f} ms, "
    f"p99 {np.percentile(latency, 99):.2f} ms, max {latency.max():.2f} ms "
    f"(the 10 Hz budget for the whole stack: 100 ms)"
)

# %%
# The same as the batch
# ---------------------
held_out = lidar[lidar["frame"].isin([f for f, _, _ in frames])]
batch = rescore_detections(pipe, held_out)
order = np.lexsort((np.arange(len(held_out)), held_out["frame"].astype(str).to_numpy()))
same = np.array_equal(
    np.concatenate([r["score"] for r in results]), batch["score"].to_numpy()[order]
)
print(f"{len(held_out)} boxes, final scores equal to rescore_detections' bit for bit: {same}")

# %%
# Latency over the drive
# ----------------------
fig, (ax, hist) = plt.subplots(1, 2, figsize=(9, 3.2), width_ratios=(2, 1))
ax.plot(np.arange(len(latency)) * period, latency, lw=1)
ax.set(xlabel="time (s)", ylabel="FrameVerifier.verify (ms)", title="one call per frame, 10 Hz")
hist.hist(latency, bins=30)
hist.set(xlabel="ms", ylabel="frames", title="distribution")
fig.tight_layout()
plt.show()
