"""VaLID at sensor rate: the val frames replayed through the per-frame path, latency per frame.

For each LiDAR, the default pipeline with both shipped cameras (and, with ``--mlp``, the
paper's MLP) is fitted on one half of the val frames (``default_rng(0)``) with that half's
ground truth; then every val frame (3769) is replayed one at a time, LiDAR and camera boxes
of a frame arriving together as numpy columns (:func:`~valid_sklearn.frame_columns.iter_frames`),
at ``--rate`` frames per second (0: back to back). Reported per frame after a warm-up of 50
frames, one thread: median, p95, p99 and max of :meth:`FrameVerifier.verify`, beside the
batch cost per frame (one :func:`rescore_detections` call over the same frames, divided by
their number) and :func:`rescore_detections` called once per frame (its small-table path).

    python benchmarks/bench_frames.py [--rate 10] [--lidars pointgnn pointrcnn ted_s] [--mlp]
    python benchmarks/bench_frames.py --stream 100000   # memory of the streaming command

``--stream N`` pipes N frames (the val frames replayed) through ``valid-sklearn stream`` and
samples its resident memory every 1000 frames, and reports frames per second.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _common import machine

from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline, rescore_detections
from valid_sklearn.datasets import load_kitti_val
from valid_sklearn.frame_columns import frame_record, iter_frames
from valid_sklearn.persistence import SavedModel

WARM_UP = 50


def halves(frames, seed: int = 0):
    order = np.random.default_rng(seed).permutation(len(frames))
    half = len(frames) // 2
    return sorted(np.asarray(frames)[order[:half]]), sorted(np.asarray(frames)[order[half:]])


def fitted(data, name: str, verifier: str, train_frames):
    lidar = data.lidar[name]
    train = lidar[lidar["frame"].isin(train_frames)]
    pipe = make_valid_pipeline(
        data.cameras,
        data.image_sizes,
        verifier=verifier,
        ground_truth=data.ground_truth,
        random_state=0,
    )
    return pipe.fit(train, label_detections(train, data.ground_truth))


def latencies(fn, items, rate: float) -> np.ndarray:
    """Seconds per call of ``fn(*item)``, each call started on the clock of ``rate`` Hz."""
    out = np.empty(len(items))
    period = 1.0 / rate if rate > 0 else 0.0
    start = time.perf_counter()
    for k, item in enumerate(items):
        if period:
            wait = start + k * period - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        t = time.perf_counter()
        fn(*item)
        out[k] = time.perf_counter() - t
    return out


def row(label: str, ms: np.ndarray, batch_ms: float, table_ms: np.ndarray) -> str:
    q = np.percentile(ms, [50, 95, 99])
    return (
        f"| {label} | {q[0]:.3f} | {q[1]:.3f} | {q[2]:.3f} | {ms.max():.2f} | {batch_ms:.3f} | "
        f"{np.median(table_ms):.2f} | {np.median(ms) / batch_ms:.1f}x |"
    )


def machine_control(rate: float) -> str:
    """The machine's own slow-down after idling: 200 tiny numpy additions, back to back and
    on the replay's clock (a shared VM's cores lose their caches and speed while idle)."""
    a = np.random.default_rng(0).random(50)

    def work():
        x = a
        for _ in range(200):
            x = np.add(x, a)

    items = [()] * 200
    warm = np.median(latencies(work, items, 0)) * 1e6
    idle = np.median(latencies(work, items, rate)) * 1e6 if rate else warm
    return f"control (200 numpy additions): {warm:.0f} us back to back, {idle:.0f} us at this rate"


def replay(args, data) -> None:
    train_frames, _ = halves(data.frames)
    test_frames = list(data.frames)[: args.frames]  # latency does not depend on training
    print(
        f"replay of {len(test_frames)} val frames at "
        f"{f'{args.rate:g} Hz' if args.rate else 'full speed'}, warm-up {WARM_UP} frames"
    )
    print(
        "| LiDAR, verifier | median ms | p95 ms | p99 ms | max ms | batch ms/frame | "
        "rescore_detections per frame, median ms | per-frame / batch |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    control = machine_control(args.rate)
    verifiers = ["hgb", *(["mlp"] if args.mlp else [])]
    for name in args.lidars:
        lidar = data.lidar[name]
        for kind in verifiers:
            pipe = fitted(data, name, kind, train_frames)
            fv = FrameVerifier(pipe)
            test = lidar[lidar["frame"].isin(test_frames)]
            t = time.perf_counter()
            rescore_detections(pipe, test)
            batch_ms = (time.perf_counter() - t) * 1e3 / len(test_frames)
            frames = list(iter_frames(lidar, data.cameras, frames=test_frames))
            items = [(boxes, cams, frame) for frame, boxes, cams in frames]

            def verify(boxes, cams, frame, fv=fv):
                fv.verify(boxes, cams, frame=frame)

            latencies(verify, items[:WARM_UP], 0)
            ms = latencies(verify, items, args.rate) * 1e3
            per_frame_tables = [(pipe, test[test["frame"] == f]) for f in test_frames[:300]]
            table_ms = latencies(rescore_detections, per_frame_tables, 0)
            boxes = len(test) / len(test_frames)
            print(row(f"{name} ({boxes:.1f} boxes/frame), {kind}", ms, batch_ms, table_ms * 1e3))
            sys.stdout.flush()
    print(control)


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        return int(next(ln for ln in f if ln.startswith("VmRSS:")).split()[1])


def stream_memory(args, data) -> None:
    train_frames, _ = halves(data.frames)
    name = args.lidars[0]
    pipe = fitted(data, name, "hgb", train_frames)
    folder = Path(tempfile.mkdtemp())
    SavedModel.from_pipeline(pipe).save(folder / "m.skops")
    sizes = folder / "sizes.txt"
    sizes.write_text(
        "".join(f"{f} {w:g} {h:g}\n" for f, w, h in data.image_sizes.itertuples(index=False))
    )
    lines = [
        frame_record(frame, boxes, cams)
        for frame, boxes, cams in iter_frames(data.lidar[name], data.cameras, frames=data.frames)
    ]
    command = [sys.executable, "-m", "valid_sklearn", "stream", "--model", str(folder / "m.skops")]
    command += ["--image-sizes", str(sizes)]
    proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    rss, times = [], []

    def feed():
        for k in range(args.stream):
            proc.stdin.write(lines[k % len(lines)] + "\n")
        proc.stdin.close()

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    start = time.perf_counter()
    for k in range(args.stream):
        json.loads(proc.stdout.readline())
        if (k + 1) % 1000 == 0:
            rss.append(_rss_kib(proc.pid))
            times.append(time.perf_counter() - start)
    proc.wait()
    rss = np.asarray(rss) / 1024
    print(
        f"stream: {args.stream} frames ({name}, both cameras, default pipeline) in "
        f"{times[-1]:.1f} s, {args.stream / times[-1]:.0f} frames/s (JSON in and out, one "
        f"process); resident memory after 1000 frames {rss[0]:.1f} MiB, after {args.stream} "
        f"{rss[-1]:.1f} MiB (growth {rss[-1] - rss[0]:+.1f} MiB, largest {rss.max():.1f} MiB)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rate", type=float, default=10.0, help="frames per second (0: max)")
    parser.add_argument("--lidars", nargs="+", default=["pointgnn", "pointrcnn", "ted_s"])
    parser.add_argument("--mlp", action="store_true", help="also the paper's MLP")
    parser.add_argument("--frames", type=int, default=None, help="the first N val frames")
    parser.add_argument("--stream", type=int, default=0, metavar="N", help="memory of N frames")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    data = load_kitti_val()
    if args.stream:
        stream_memory(args, data)
    else:
        replay(args, data)


if __name__ == "__main__":
    main()
