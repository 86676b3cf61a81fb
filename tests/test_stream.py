"""``valid-sklearn stream``: frames in on standard input, each rescored frame out as soon as
it is done, the same results and files as ``verify``; a bad record named, the stream going on."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from conftest import KITTI
from valid_sklearn.cli import main
from valid_sklearn.frame_columns import frame_record, iter_frames
from valid_sklearn.training import fit_model


@pytest.fixture(scope="module")
def model_file(kitti_val, tmp_path_factory):
    data = kitti_val
    lidar = data.lidar["pointgnn"]
    train = lidar[lidar["frame"].isin(data.frames[:400])]
    cams = {"fpointnet": data.cameras["fpointnet"]}
    model = fit_model(train, cams, data.ground_truth, data.image_sizes, max_iter=20)
    path = tmp_path_factory.mktemp("stream") / "m.skops"
    model.save(path)
    return path


def stream(args, **kwargs):
    command = [sys.executable, "-m", "valid_sklearn", "stream", *map(str, args)]
    return subprocess.Popen(
        command,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def records(data, frames):
    cams = {"fpointnet": data.cameras["fpointnet"]}
    return [
        frame_record(f, boxes, c)
        for f, boxes, c in iter_frames(data.lidar["pointgnn"], cams, frames=frames)
    ]


def test_every_val_frame_of_pointgnn_gives_verifys_files(kitti_val, model_file, tmp_path):
    sizes = KITTI / "image_sizes.txt"
    camera = f"fpointnet={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
    lidar = KITTI / "lidar" / "pointgnn_val.tar.gz"
    frames = KITTI / "splits" / "val.txt"
    common = ["--model", model_file, "--image-sizes", sizes]
    verify = ["verify", *common, "--lidar", lidar, "--camera", camera, "--frames", frames]
    assert main([*map(str, verify), "--out", str(tmp_path / "verify")]) == 0
    lines = records(kitti_val, kitti_val.frames)
    proc = stream([*common, "--out", tmp_path / "stream", "--summary"])
    out, err = proc.communicate("\n".join(lines) + "\n", timeout=300)
    assert proc.returncode == 0, err
    assert "3769 frames verified, 0 refused" in err
    written = sorted(p.name for p in (tmp_path / "stream").iterdir())
    assert written == sorted(p.name for p in (tmp_path / "verify").iterdir())
    assert len(written) == 3769
    for name in written:  # byte for byte
        assert (tmp_path / "stream" / name).read_bytes() == (
            tmp_path / "verify" / name
        ).read_bytes()
    answers = [json.loads(line) for line in out.splitlines()]
    assert [a["frame"] for a in answers] == list(kitti_val.frames)
    assert sum(len(a["lidar"]["score"]) for a in answers) == len(kitti_val.lidar["pointgnn"])


def test_each_frame_is_answered_before_the_next_arrives(kitti_val, model_file):
    lines = records(kitti_val, kitti_val.frames[:3])
    proc = stream(["--model", model_file, "--image-sizes", KITTI / "image_sizes.txt"])
    try:
        for line, frame in zip(lines, kitti_val.frames[:3]):
            proc.stdin.write(line + "\n")
            proc.stdin.flush()
            answer = json.loads(proc.stdout.readline())  # blocks unless flushed per frame
            assert answer["frame"] == frame
            n = len(json.loads(line)["lidar"]["score"])
            assert len(answer["lidar"]["p_valid"]) == n
            assert set(answer["lidar"]) >= {"score", "score_lidar", "accepted", "camera_iou"}
        proc.send_signal(signal.SIGINT)  # Ctrl-C ends it cleanly
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "interrupted after 3 frames" in err
    assert "Traceback" not in err


def test_a_bad_record_is_named_and_the_stream_goes_on(kitti_val, model_file):
    good = records(kitti_val, kitti_val.frames[:2])
    bad = json.loads(good[1])
    bad["lidar"]["x2"][0] = -1e9
    lines = [good[0], "{not json", json.dumps(bad), '{"frame": 5}', good[1]]
    args = ["--model", model_file, "--image-sizes", KITTI / "image_sizes.txt"]
    proc = stream(args)
    out, err = proc.communicate("\n".join(lines) + "\n", timeout=120)
    assert proc.returncode == 0
    assert [json.loads(a)["frame"] for a in out.splitlines()] == list(kitti_val.frames[:2])
    errors = err.strip().splitlines()
    assert len(errors) == 3
    assert errors[0].startswith("valid-sklearn stream: error: line 2 (frame ?): Expecting")
    assert errors[1].startswith(
        "valid-sklearn stream: error: line 3 (frame 000002): frame 000002, lidar row 0, "
        "field 'x2': got -1000000000.0; expected x2 >= x1"
    )
    assert errors[2] == (
        "valid-sklearn stream: error: line 4 (frame 000005): no 'lidar' field; expected the "
        "frame's LiDAR boxes"
    )
    proc = stream([*args, "--stop-on-error"])
    out, err = proc.communicate("\n".join(lines) + "\n", timeout=120)
    assert proc.returncode == 2
    assert len(out.splitlines()) == 1
    assert "line 2 (frame ?)" in err


def test_records_round_trip_nan_as_null(kitti_val):
    line = records(kitti_val, kitti_val.frames[:1])[0]
    record = json.loads(line)  # valid JSON: no NaN
    assert record["lidar"]["truncated"][0] is None
    boxes = next(iter_frames(kitti_val.lidar["pointgnn"], frames=kitti_val.frames[:1]))[1]
    assert np.array_equal(np.asarray(record["lidar"]["x1"]), boxes["x1"])
    assert os.linesep not in line


def test_the_record_builder_moved_to_the_library_and_the_old_name_warns():
    import valid_sklearn.cli.stream as stream
    from valid_sklearn.frame_columns import frame_record as moved

    with pytest.warns(FutureWarning, match="moved to valid_sklearn.frame_columns.frame_record"):
        assert stream.frame_record is moved
    with pytest.raises(AttributeError, match="no attribute 'frame_recorder'"):
        stream.frame_recorder  # noqa: B018
