"""What a hostile or careless caller hands the per-frame path (``valid-sklearn stream`` and
``FrameVerifier``): each bad record refused in one line naming its line, frame and field, the
stream going on with the records after it, nothing written outside ``--out``."""

import io
import json
import os
import struct
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from valid_sklearn import FrameVerifier
from valid_sklearn.cli import main
from valid_sklearn.cli.stream import MAX_LINE_BYTES
from valid_sklearn.frame_columns import frame_record, iter_frames
from valid_sklearn.frame_verifier import MAX_FRAME_BOXES
from valid_sklearn.fusion import choose_blends, race_choice
from valid_sklearn.io import read_image_folder_sizes
from valid_sklearn.pretrained import load_pretrained
from valid_sklearn.tables import KittiFormatError
from valid_sklearn.training import fit_model

PACKAGE_DATA = Path(__file__).resolve().parents[1] / "valid_sklearn" / "datasets" / "data"


@pytest.fixture(scope="module")
def model_file(kitti_val, tmp_path_factory):
    data = kitti_val
    lidar = data.lidar["pointgnn"]
    train = lidar[lidar["frame"].isin(data.frames[:300])]
    model = fit_model(
        train, {"rgb": data.cameras["fpointnet"]}, data.ground_truth, data.image_sizes,
        max_iter=10, metrics=("3d",),
    )  # fmt: skip
    path = tmp_path_factory.mktemp("refusals") / "m.skops"
    model.save(path)
    return path


@pytest.fixture(scope="module")
def good(kitti_val):
    """Records of three val frames with boxes, in the stream's column form."""
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    frames = kitti_val.frames[:3]
    return [
        json.loads(frame_record(f, boxes, c))
        for f, boxes, c in iter_frames(kitti_val.lidar["pointgnn"], cams, frames=frames)
    ]


def run_stream(monkeypatch, capsys, args, lines):
    """``valid-sklearn stream`` in this process, ``lines`` on its standard input."""
    data = "".join(line if isinstance(line, str) else line.decode() for line in lines)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data.encode())))
    status = main(["stream", *map(str, args)])
    out, err = capsys.readouterr()
    answers = [json.loads(a)["frame"] for a in out.splitlines()]
    return status, answers, err.strip().splitlines()


def with_frame(record, frame):
    return json.dumps({**record, "frame": frame}) + "\n"


def test_frame_ids_that_are_no_file_name_are_refused_under_out_and_the_stream_goes_on(
    tmp_path, monkeypatch, capsys, model_file, good
):
    out = tmp_path / "run" / "out"
    out.mkdir(parents=True)
    victim = tmp_path / "run" / "victim.txt"
    victim.write_text("keep me")
    os.symlink(victim, out / "000002.txt")  # a link at a frame's target
    absolute = tmp_path / "abs" / "x"
    lines = [
        with_frame(good[0], "../victim"),
        with_frame(good[0], str(absolute)),
        with_frame(good[0], "9" * 300),
        with_frame(good[0], "000002"),
        with_frame(good[2], "000003"),
    ]
    args = ["--model", model_file, "--out", out, "--overwrite"]
    status, answers, errors = run_stream(monkeypatch, capsys, args[:-1], lines[:1])
    assert status == 2 and "folder is not empty" in errors[0]  # the link: not empty
    status, answers, errors = run_stream(monkeypatch, capsys, args, lines)
    assert status == 0
    assert answers == ["000003"]  # the good record after the bad ones answered
    assert len(errors) == 4, errors
    assert (
        "line 1 (frame ../victim): field 'frame': got frame id '../victim'; expected six-digit "
        "frame ids"
    ) in errors[0]
    assert "line 2 (frame /" in errors[1] and "six-digit" in errors[1]
    assert "line 3 (frame 99999999999999999999... (300 characters))" in errors[2]
    assert "line 4 (frame 000002)" in errors[3] and "symbolic link" in errors[3]
    assert victim.read_text() == "keep me" and not absolute.parent.exists()
    assert sorted(p.name for p in out.iterdir()) == ["000002.txt", "000003.txt"]
    assert (out / "000002.txt").is_symlink()

    again = [with_frame(good[0], "000001"), with_frame(good[1], "000001")]
    fresh = ["--model", model_file, "--out", tmp_path / "fresh"]
    status, answers, errors = run_stream(monkeypatch, capsys, fresh, again)
    assert (status, answers) == (0, ["000001"])
    assert errors == [
        "valid-sklearn stream: error: line 2 (frame 000001): frame 000001 was written on "
        "line 1 already; expected each frame once (--overwrite replaces it)"
    ]
    first = (tmp_path / "fresh" / "000001.txt").read_text()
    assert len(first.splitlines()) == len(good[0]["lidar"]["score"])  # the first record's
    status, answers, errors = run_stream(monkeypatch, capsys, [*fresh, "--overwrite"], again)
    assert (status, answers, errors) == (0, ["000001", "000001"], [])
    assert len((tmp_path / "fresh" / "000001.txt").read_text().splitlines()) == len(
        good[1]["lidar"]["score"]
    )


def test_minimal_and_empty_records_are_answered_and_written(
    tmp_path, monkeypatch, capsys, model_file, good
):
    minimal = {
        "frame": good[0]["frame"],
        "lidar": {k: good[0]["lidar"][k] for k in ("type", "x1", "y1", "x2", "y2", "score")},
        "cameras": {"rgb": good[0]["cameras"]["rgb"]},
    }
    empty = {"frame": "000009", "lidar": [], "cameras": {"rgb": []}}
    args = ["--model", model_file, "--out", tmp_path / "out"]
    lines = [json.dumps(minimal) + "\n", json.dumps(empty) + "\n"]
    status, answers, errors = run_stream(monkeypatch, capsys, args, lines)
    assert (status, answers, errors) == (0, [minimal["frame"], "000009"], [])
    rows = (tmp_path / "out" / f"{minimal['frame']}.txt").read_text().splitlines()
    assert len(rows) == len(minimal["lidar"]["score"])
    # what the record did not give is KITTI's placeholder, as verify writes unknown fields
    assert [float(v) for v in rows[0].split()[1:4]] == [-1, -1, -10]
    assert (tmp_path / "out" / "000009.txt").read_text() == ""


def test_records_that_break_the_parser_are_refused_by_line(monkeypatch, capsys, model_file, good):
    huge = dict(good[0], lidar=dict(good[0]["lidar"]))
    line_huge = json.dumps(huge).replace('"x1": [', '"x1": [1' + "0" * 400 + ", ", 1)
    deep = '{"frame": "000004", "lidar": ' + "[" * 100_000 + "]" * 100_000 + "}"
    sized = dict(good[0], image_size=[1e300, 1e300])
    long_line = '{"frame": "000005", "pad": "' + "x" * MAX_LINE_BYTES + '"}'
    lines = [line_huge + "\n", deep + "\n", json.dumps(sized) + "\n", long_line + "\n"]
    lines.append(json.dumps(good[1]) + "\n")
    status, answers, errors = run_stream(monkeypatch, capsys, ["--model", model_file], lines)
    assert status == 0 and answers == [good[1]["frame"]]
    assert len(errors) == 4, errors
    assert "line 1 (frame 000001): a number too large for a float" in errors[0]
    assert "line 2 (frame ?): the record nests too deeply" in errors[1]
    assert (
        "line 3 (frame 000001): frame 000001: image_size [1e+300, 1e+300]; expected (width, "
        "height), each side a whole number of pixels in [1, 1048576]"
    ) in errors[2]
    assert f"line 4 (frame ?): the record is longer than {MAX_LINE_BYTES} bytes" in errors[3]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--model", "pretrained:kitti"], "--model pretrained:kitti: the label-free model"),
        (["--image-sizes", "0x0"], "--image-sizes 0x0: expected WIDTHxHEIGHT, each side a"),
        (["--image-sizes", "99999999x99999999"], "each side a whole number of pixels in"),
        (["--image-sizes", "1242X375"], "no such file or folder; expected a 'frame width"),
        (["--out", PACKAGE_DATA / "new"], "inside the installed valid_sklearn package"),
    ],
)
def test_options_that_cannot_work_are_refused_before_the_first_record(
    monkeypatch, capsys, model_file, args, message
):
    given = dict(zip(args[::2], args[1::2]))
    argv = [*args, *(["--model", model_file] if "--model" not in given else [])]
    status, answers, errors = run_stream(monkeypatch, capsys, argv, [])
    assert status == 2 and len(errors) == 1 and message in errors[0], errors
    assert not (PACKAGE_DATA / "new").exists()


def test_a_closed_standard_output_is_one_line(monkeypatch, capsys, model_file):
    monkeypatch.setattr(sys, "stdout", None)
    assert main(["stream", "--model", str(model_file)]) == 2
    assert "standard output is closed" in capsys.readouterr().err


@pytest.fixture(scope="module")
def verifier(model_file, kitti_val):
    return FrameVerifier.load(model_file, image_sizes=kitti_val.image_sizes)


def test_frame_verifier_refuses_what_would_verify_wrongly(kitti_val, verifier, model_file):
    with pytest.raises(TypeError, match=r"drop_rejected='False'; expected True, False or None"):
        FrameVerifier(verifier.estimator, drop_rejected="False")
    pretrained = load_pretrained()
    pipe = pretrained.pipeline(kitti_val.lidar["pointgnn"].iloc[:0],
                               {pretrained.camera_names[0]: kitti_val.cameras["fpointnet"]},
                               kitti_val.image_sizes)  # fmt: skip
    with pytest.raises(ValueError, match="a label-free model"):
        FrameVerifier(pipe)
    frame, boxes, cams = next(
        iter_frames(kitti_val.lidar["pointgnn"], {"rgb": kitti_val.cameras["fpointnet"]})
    )
    with pytest.raises(KittiFormatError, match=r"image_size \(1000000000.0, 1000000000.0\)"):
        verifier.verify(boxes, cams, frame=frame, image_size=(1e9, 1e9))
    many = {k: np.resize(v, MAX_FRAME_BOXES + 1) for k, v in boxes.items()}
    with pytest.raises(KittiFormatError, match=f"lidar: {MAX_FRAME_BOXES + 1} boxes; expected"):
        verifier.verify(many, cams, frame=frame)


def test_the_answer_owns_its_arrays(kitti_val, verifier):
    frame, boxes, cams = next(
        iter_frames(kitti_val.lidar["pointgnn"], {"rgb": kitti_val.cameras["fpointnet"]})
    )
    buffers = {k: v.copy() for k, v in boxes.items()}
    answer = verifier.verify(buffers, cams, frame=frame)
    kept = {k: np.array(v) for k, v in answer.items()}
    for v in buffers.values():  # the caller refills its buffers for the next frame
        v[...] = v[::-1] if v.dtype.kind != "f" else -1.0
    for k, v in kept.items():
        assert np.array_equal(answer[k], v, equal_nan=v.dtype.kind == "f"), k
    assert np.array_equal(answer["score_lidar"], boxes["score"])


def _png(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", 13) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: p.write_bytes(_png(2147483648 % 2**32, 375)),
         "image size 2147483648x375; expected each side a whole number of pixels in"),
        (lambda p: p.write_bytes(_png(1242, 375)[:20]), "a PNG cut inside its IHDR header"),
        (lambda p: os.mkfifo(p), "not a regular file; expected an image file"),
    ],
)  # fmt: skip
def test_image_folders_with_impossible_or_unreadable_images_name_the_file(tmp_path, make, message):
    make(tmp_path / "000001.png")
    with pytest.raises(KittiFormatError, match=message) as info:
        read_image_folder_sizes(tmp_path)
    assert str(tmp_path / "000001.png") in str(info.value)


def test_an_empty_race_chooses_nothing():
    import pandas as pd

    race = pd.DataFrame(columns=["class", "b", "metric", "difficulty", "gain", "gain_se"])
    assert choose_blends(race) == {}
    assert race_choice(race).empty


def test_per_frame_ap_is_an_analysis_not_a_refusal(kitti_val):
    from valid_sklearn import kitti_evaluate

    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    frames = kitti_val.frames[:300]
    part = lidar[lidar["frame"].isin(frames)]
    args = {"classes": ["Car"], "metrics": ["3d"], "frames": frames}
    per_frame = kitti_evaluate(part, gt, by="frame", **args).set_index(["stratum", "difficulty"])
    assert len(per_frame) == 3 * len(frames)  # every frame a stratum, boxes or not
    busy = part["frame"].value_counts().index[:3]
    for frame in busy:  # a frame's stratum is that frame evaluated alone
        alone = kitti_evaluate(part[part["frame"] == frame], gt, **{**args, "frames": [frame]})
        for _, row in alone.iterrows():
            got = per_frame.loc[(frame, row["difficulty"])]
            assert (got["ap_r40"], got["tp"], got["fp"]) == (row["ap_r40"], row["tp"], row["fp"])


def test_a_commands_warning_is_its_own_line_not_pythons(kitti_val, tmp_path, capsys):
    from conftest import KITTI
    from valid_sklearn.io import write_kitti_detections

    frames = kitti_val.frames[:20]
    lidar = kitti_val.lidar["pointgnn"]
    lidar = lidar[lidar["frame"].isin(frames)].copy()
    lidar["type"] = lidar["type"].astype(str)
    lidar.iloc[0, lidar.columns.get_loc("type")] = "Tram"
    write_kitti_detections(lidar, tmp_path / "lidar", frames=frames)
    (tmp_path / "f.txt").write_text("\n".join(frames) + "\n")
    argv = ["verify", "--model", "pretrained:kitti", "--lidar", str(tmp_path / "lidar"),
            "--camera", f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}",
            "--frames", str(tmp_path / "f.txt"), "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    warned = [line for line in err if "pass through unchanged" in line]
    assert warned == [
        "valid-sklearn verify: warning: 1 boxes of Tram pass through unchanged: the model "
        "knows Car, Cyclist, Pedestrian"
    ]
    assert not any(".py:" in line for line in err)  # no Python path, no source line


def test_a_type_column_of_the_wrong_shape_is_named_as_type(kitti_val, verifier):
    frame, boxes, cams = next(
        iter_frames(kitti_val.lidar["pointgnn"], {"rgb": kitti_val.cameras["fpointnet"]})
    )
    with pytest.raises(KittiFormatError, match=r"field 'type': got 'Car'; expected a list"):
        verifier.verify({**boxes, "type": "Car"}, cams, frame=frame)
    short = {**boxes, "type": boxes["type"][:-1]}
    with pytest.raises(KittiFormatError, match=rf"field 'type': got {len(boxes['x1']) - 1} "):
        verifier.verify(short, cams, frame=frame)


def test_a_result_pickle_onto_a_folder_is_refused_before_the_work(tmp_path, capsys):
    from conftest import KITTI

    (tmp_path / "out").mkdir()
    lidar = str(KITTI / "lidar" / "pointgnn_val.tar.gz")
    camera = f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
    out = str(tmp_path / "out")
    argv = ["verify", "--model", "pretrained:kitti", "--lidar", lidar, "--camera", camera,
            "--out", out, "--out-format", "openpcdet", "--overwrite"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"--out {tmp_path / 'out'}: is a folder; expected the path of one "
                        "result pickle with --out-format openpcdet (e.g. result.pkl)")  # fmt: skip
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary file left


def test_the_label_free_models_warnings_name_the_users_camera_and_code(kitti_val):
    import warnings

    from valid_sklearn.tables import ValidSklearnWarning

    model = load_pretrained()
    lidar = kitti_val.lidar["pointgnn"]
    lidar = lidar[lidar["frame"].isin(kitti_val.frames[:100])]
    cam = kitti_val.cameras["fpointnet"]
    few = cam[cam["frame"].isin(kitti_val.frames[:5])]  # 5 of the 100 frames covered
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        model.rescore(lidar, {"rgb": few}, kitti_val.image_sizes)
    coverage = [w for w in said if "LiDAR frames" in str(w.message)]
    assert len(coverage) == 1 and coverage[0].category is ValidSklearnWarning
    assert str(coverage[0].message).startswith("cameras['rgb'] has boxes on ")  # the user's name
    assert coverage[0].filename == __file__  # the line of the caller, not scikit-learn's


def test_the_stream_clears_what_a_killed_run_left_once_at_its_start(
    tmp_path, monkeypatch, capsys, model_file, good
):
    out = tmp_path / "out"
    out.mkdir()
    old, young = out / ".000001.txt.k1ll.tmp", out / ".000002.txt.w0rk.tmp"
    old.write_text("half")
    young.write_text("another run's")
    os.utime(old, (0, 0))  # 1970: a leftover, not a write in progress
    args = ["--model", model_file, "--out", out, "--overwrite"]
    status, answers, errors = run_stream(monkeypatch, capsys, args, [json.dumps(good[0]) + "\n"])
    assert (status, answers) == (0, [good[0]["frame"]])
    assert any("removed 1 leftover(s)" in line and old.name in line for line in errors)
    assert not old.exists() and young.exists()
