"""VaLID outside Python: the exported graph's latency per frame beside FrameVerifier's.

For each LiDAR, the default pipeline with both shipped cameras (trees) and the paper's MLP
are fitted on one half of the val frames (``default_rng(0)``, as ``bench_frames.py``) and
exported (:func:`valid_sklearn.deploy.to_onnx`); then every val frame (3769) is replayed back
to back, one thread, after a warm-up of 50 frames. Per frame, median and p99 of:

* ``onnxruntime``: one ``InferenceSession.run`` on the frame's prepared inputs (what a C++
  caller pays);
* ``load("m.onnx").verify``: :class:`~valid_sklearn.deploy.OnnxFrameVerifier` on numpy
  columns (the Python wrapper: checks, class codes, the run, the output columns);
* ``FrameVerifier.verify`` on numpy columns and on small DataFrames (the Python path), and
  their ratio timed frame by frame in turn (paired: the VM's drift cancels);

and the largest difference of ``p_valid`` / ``score`` between the graph and the Python path
and how many ``accepted`` differ, over every frame; and the VM's speed around the cell
(``control ms``, :func:`control_ms` before the first timed pass and after each, lowest to
highest: the shared host slows every number with it, and changes speed within a cell).

    python benchmarks/bench_onnx.py [--lidars pointgnn pointrcnn ted_s] [--frames N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from _common import machine
from bench_frames import WARM_UP, fitted, halves, latencies

from valid_sklearn import FrameVerifier
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.frame_columns import iter_frames


def control_ms() -> float:
    """The VM's speed now: 20000 numpy additions of 50 numbers (5 ms on this VM when quiet;
    the shared host slows it by up to 3x, and every cell of the table with it)."""
    a = np.random.default_rng(0).random(50)
    t = time.perf_counter()
    for _ in range(20000):
        np.add(a, a)
    return (time.perf_counter() - t) * 1e3


def spread(controls: list[float]) -> str:
    """The control's lowest and highest reading around a cell's timed passes (before the
    first, after each): a cell whose VM changed speed reads e.g. ``7-13``."""
    low, high = round(min(controls)), round(max(controls))
    return f"{low}" if low == high else f"{low}-{high}"


def quantiles(seconds: np.ndarray) -> str:
    ms = seconds * 1e3
    return f"{np.median(ms):.3f} / {np.percentile(ms, 99):.3f}"


def main() -> None:
    import onnxruntime

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--lidars", nargs="+", default=["pointgnn", "pointrcnn", "ted_s"])
    parser.add_argument("--frames", type=int, default=None, help="the first N val frames")
    args = parser.parse_args()
    print(f"machine: {machine()}, onnxruntime {onnxruntime.__version__}")
    data = load_kitti_val()
    train_frames, _ = halves(data.frames)
    frames = list(data.frames)[: args.frames]
    folder = Path(tempfile.mkdtemp())
    print(f"{len(frames)} val frames back to back, warm-up {WARM_UP}; median / p99 ms a frame")
    print(
        "| LiDAR, verifier | graph nodes | onnxruntime run | load('m.onnx').verify | "
        "FrameVerifier numpy | FrameVerifier DataFrame | DataFrame / numpy, paired | "
        "max abs diff p / score | accepted differ | control ms |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.lidars:
        lidar = data.lidar[name]
        replay = list(iter_frames(lidar, data.cameras, frames=frames))
        as_frames = [
            (pd.DataFrame(boxes), {c: pd.DataFrame(v) for c, v in cams.items()}, frame)
            for frame, boxes, cams in replay
        ]
        items = [(boxes, cams, frame) for frame, boxes, cams in replay]
        for kind in ("hgb", "mlp"):
            pipe = fitted(data, name, kind, train_frames)
            python = FrameVerifier(pipe)
            path = folder / f"{name}_{kind}.onnx"
            graph = python.to_onnx(path)
            graph_verifier = FrameVerifier.load(path, image_sizes=data.image_sizes)
            feeds = [(graph_verifier.inputs(b, c, frame=f),) for b, c, f in items]
            session = graph_verifier._session

            def run(inputs, session=session):
                session.run(None, inputs)

            def verify(boxes, cams, frame, fv=graph_verifier):
                fv.verify(boxes, cams, frame=frame)

            def verify_python(boxes, cams, frame, fv=python):
                fv.verify(boxes, cams, frame=frame)

            timed, control = {}, [control_ms()]
            for label, fn, work in (
                ("run", run, feeds),
                ("graph", verify, items),
                ("numpy", verify_python, items),
                ("frames", verify_python, as_frames),
            ):
                latencies(fn, work[:WARM_UP], 0)
                timed[label] = latencies(fn, work, 0)
                control.append(control_ms())
            # the two Python inputs frame by frame in turn: their ratio whatever the VM does
            paired = np.array([
                [latencies(verify_python, [n], 0)[0], latencies(verify_python, [d], 0)[0]]
                for n, d in zip(items, as_frames)
            ])  # fmt: skip
            ratio = np.median(paired[:, 1]) / np.median(paired[:, 0])
            worst_p = worst_s = 0.0
            flips = 0
            for boxes, cams, frame in items:
                a = python.verify(boxes, cams, frame=frame)
                b = graph_verifier.verify(boxes, cams, frame=frame)
                if len(a["p_valid"]):
                    worst_p = max(worst_p, float(np.abs(a["p_valid"] - b["p_valid"]).max()))
                    worst_s = max(worst_s, float(np.abs(a["score"] - b["score"]).max()))
                flips += int((a["accepted"] != b["accepted"]).sum())
            boxes = len(lidar[lidar["frame"].isin(frames)]) / len(frames)
            print(
                f"| {name} ({boxes:.1f} boxes/frame), {kind} | {len(graph.graph.node)} | "
                f"{quantiles(timed['run'])} | {quantiles(timed['graph'])} | "
                f"{quantiles(timed['numpy'])} | {quantiles(timed['frames'])} | {ratio:.2f}x | "
                f"{worst_p:.1e} / {worst_s:.1e} | {flips} | {spread(control)} |"
            )
            sys.stdout.flush()
    # the shipped label-free model given a reference of 300 frames of the detector's outputs
    from valid_sklearn import load_pretrained

    first = list(train_frames)[:300]
    for name in args.lidars:
        lidar, cam = data.lidar[name], data.cameras["fpointnet"]
        reference = {"rgb": cam[cam["frame"].isin(first)]}
        model = load_pretrained().with_reference(lidar[lidar["frame"].isin(first)], reference)
        python = FrameVerifier.from_saved(model, image_sizes=data.image_sizes)
        path = folder / f"{name}_label_free.onnx"
        graph = python.to_onnx(path)
        graph_verifier = FrameVerifier.load(path, image_sizes=data.image_sizes)
        items = [(b, c, f) for f, b, c in iter_frames(lidar, {"rgb": cam}, frames=frames)]
        feeds = [graph_verifier.inputs(b, c, frame=f) for b, c, f in items]
        timed, control = {}, [control_ms()]
        for label, fn, work in (
            ("run", lambda fd, s=graph_verifier._session: s.run(None, fd), [(x,) for x in feeds]),
            ("graph", lambda b, c, f, v=graph_verifier: v.verify(b, c, frame=f), items),
            ("numpy", lambda b, c, f, v=python: v.verify(b, c, frame=f), items),
        ):
            latencies(fn, work[:WARM_UP], 0)
            timed[label] = latencies(fn, work, 0)
            control.append(control_ms())
        worst = max(
            (float(np.nanmax(np.abs(python.verify(b, c, frame=f)["score"]
                                    - graph_verifier.verify(b, c, frame=f)["score"])))
             for b, c, f in items if len(b["score"])),
            default=0.0,
        )  # fmt: skip
        print(
            f"| {name}, pretrained:kitti + 300-frame reference (Frustum-PointNets) | "
            f"{len(graph.graph.node)} | {quantiles(timed['run'])} | {quantiles(timed['graph'])} "
            f"| {quantiles(timed['numpy'])} | - | - | - / {worst:.1e} | - | {spread(control)} |"
        )
        sys.stdout.flush()
    print(f"control at the end: {control_ms():.0f} ms")


if __name__ == "__main__":
    main()
