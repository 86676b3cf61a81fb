"""
VaLID outside Python: one ONNX graph, replayed through onnxruntime
==================================================================

A perception stack in a car runs C++ and ONNX Runtime, not a Python process.
:func:`~valid_sklearn.deploy.to_onnx` writes everything
:class:`~valid_sklearn.FrameVerifier` does to one frame (each camera's best same-class match,
the features, the trees, the class thresholds and the final score) as one graph of standard
operators. Here the default pipeline (Point-GNN, both cameras) is trained on one half of the
val frames, exported, and the other half is replayed through onnxruntime: the latency of a
frame and the agreement with the Python path.
"""

# %%
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import onnx

from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.deploy import read_metadata
from valid_sklearn.experiment import split_frames
from valid_sklearn.frame_columns import iter_frames

data = load_kitti_val()
lidar, gt = data.lidar["pointgnn"], data.ground_truth
train_frames, test_frames = split_frames(data.frames, seed=0)
train = lidar[lidar["frame"].isin(train_frames)]
pipe = make_valid_pipeline(data.cameras, data.image_sizes, ground_truth=gt, random_state=0)
pipe.fit(train, label_detections(train, gt))
python = FrameVerifier(pipe)

path = Path(tempfile.mkdtemp()) / "valid.onnx"
graph = python.to_onnx(path)
opsets = sorted((o.domain or "ai.onnx", o.version) for o in graph.opset_import)
print(f"{path.name}: {path.stat().st_size / 1024:.0f} KiB, {len(graph.graph.node)} nodes, "
      f"opsets {opsets}")  # fmt: skip
onnx.checker.check_model(graph, full_check=True)

# %%
# What a C++ caller reads
# -----------------------
# The graph names its inputs and carries what maps them: the class codes, the camera order,
# the feature layout and the model's rules.
meta = read_metadata(graph)
for key in ("classes", "cameras", "camera_iou_thresholds", "final_scores", "rejected"):
    print(f"{key}: {meta[key]}")
print("inputs:", ", ".join(f"{name} {kind}{shape}" for name, kind, shape in meta["inputs"]))

# %%
# The replay
# ----------
# The held-out frames one at a time, first straight through onnxruntime (the inputs a C++
# caller would hand over), then through ``FrameVerifier.load("valid.onnx")`` (the same
# checks and columns as the Python path) and the Python path itself.
onnx_verifier = FrameVerifier.load(path, image_sizes=data.image_sizes)
frames = list(iter_frames(lidar, data.cameras, frames=test_frames))
inputs = [onnx_verifier.inputs(boxes, cams, frame=frame) for frame, boxes, cams in frames]
session = onnx_verifier._session


def timed(call, items):
    out = []
    for item in items:
        t = time.perf_counter()
        call(item)
        out.append((time.perf_counter() - t) * 1e3)
    return np.array(out)


runs = timed(lambda feed: session.run(None, feed), inputs)
wrapped = timed(lambda f: onnx_verifier.verify(f[1], f[2], frame=f[0]), frames)
native = timed(lambda f: python.verify(f[1], f[2], frame=f[0]), frames)
for label, ms in (("onnxruntime run", runs), ("load('valid.onnx').verify", wrapped),
                  ("FrameVerifier.verify (Python)", native)):  # fmt: skip
    print(f"{label:30s} median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms")

# %%
# The same answers
# ----------------
# ``accepted`` and the camera evidence are the same; ``p_valid`` and ``score`` agree to a few
# units in the last place (the runtime's exp and pow are not the C library's).
got = [onnx_verifier.verify(b, c, frame=f) for f, b, c in frames]
want = [python.verify(b, c, frame=f) for f, b, c in frames]
same = all((g["accepted"] == w["accepted"]).all() for g, w in zip(got, want))
gap = max(float(np.abs(g["score"] - w["score"]).max(initial=0)) for g, w in zip(got, want))
print(f"{sum(len(g['score']) for g in got)} boxes: accepted the same: {same}; "
      f"largest score difference {gap:.1e}")  # fmt: skip

fig, ax = plt.subplots(figsize=(6, 3.2))
bins = np.linspace(0, np.percentile(native, 99.5), 60)
for label, ms in (("onnxruntime run", runs), ("load('valid.onnx').verify", wrapped),
                  ("FrameVerifier (Python)", native)):  # fmt: skip
    ax.hist(ms, bins=bins, histtype="step", label=label)
ax.set_xlabel("ms per frame")
ax.set_ylabel("frames")
ax.legend()
fig.tight_layout()
