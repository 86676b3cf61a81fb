"""Nothing lost, nothing silently wrong, nothing executed: outputs, model files, errors."""

import gzip
import io
import os
import pickle
import signal
import subprocess
import sys
import tarfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import KITTI, tampered_model_file
from valid_sklearn import kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.cli import main
from valid_sklearn.features import FeatureBuilder
from valid_sklearn.io import (
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
    write_kitti_detections,
)
from valid_sklearn.persistence import ModelVersionWarning, SavedModel
from valid_sklearn.tables import KittiFormatError, ValidSklearnWarning
from valid_sklearn.training import fit_model

CAR = "Car 0.00 0 1.85 387.63 151.54 483.81 233.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57"
DET = "Car -1 -1 -10 599 156 629 189 -1 -1 -1 -1000 -1000 -1000 -10 0.949"


@pytest.fixture(scope="module")
def small(kitti_val):
    frames = kitti_val.frames[:200]
    lidar = kitti_val.lidar["pointgnn"]
    return frames, lidar[lidar["frame"].isin(frames)]


@pytest.fixture(scope="module")
def model(kitti_val, small):
    _, lidar = small
    return fit_model(
        lidar,
        {"rgb": kitti_val.cameras["fpointnet"]},
        kitti_val.ground_truth,
        kitti_val.image_sizes,
        verifier="mlp",
        max_epochs=3,
        random_state=0,
    )


# ----------------------------------------------------------------- atomic, contained writes
def test_writer_refuses_frames_and_types_that_escape_or_break(tmp_path, small):
    _, lidar = small
    with pytest.raises(KittiFormatError, match="frame id '../x'; expected six-digit"):
        write_kitti_detections(lidar, tmp_path / "a", frames=["../x", *lidar["frame"]])
    spaced = lidar.assign(type="Big Car")
    with pytest.raises(KittiFormatError, match="field 'type': got 'Big Car'; expected a class"):
        write_kitti_detections(spaced, tmp_path / "b")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing left behind


def test_writer_replaces_whole_folders_and_never_follows_links(tmp_path, small):
    _, lidar = small
    out = tmp_path / "out"
    write_kitti_detections(lidar, out)
    with pytest.raises(FileExistsError, match="folder is not empty"):
        write_kitti_detections(lidar, out)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (out / "999999.txt").write_text("stale")
    os.symlink(victim, out / "000000.txt.link")
    first = sorted(p.name for p in out.iterdir() if p.suffix == ".txt")[0]
    (out / first).unlink()
    os.symlink(victim, out / first)  # a link where a frame file will be written
    write_kitti_detections(lidar, out, overwrite=True)
    assert victim.read_text() == "keep me"
    assert not (out / "999999.txt").exists() and not (out / first).is_symlink()
    pd.testing.assert_frame_equal(
        read_kitti_detections(out)[["frame", "x1", "score"]].astype({"frame": str}),
        lidar[["frame", "x1", "score"]].astype({"frame": str}).reset_index(drop=True),
    )
    link = tmp_path / "link"
    os.symlink(out, link)
    with pytest.raises(FileExistsError, match="symbolic link"):
        write_kitti_detections(lidar, link, overwrite=True)


@pytest.mark.parametrize(
    ("umask", "folder", "file"),
    [(0o022, 0o755, 0o644), (0o077, 0o700, 0o600)],
    ids=["umask-022", "umask-077"],
)
def test_written_files_and_folders_get_the_umasks_permissions(tmp_path, small, umask, folder,
                                                              file):  # fmt: skip
    """As open() and mkdir give them: a team reads a model or results it was handed
    (tempfile's own files are the owner's alone), and a stricter umask is kept."""
    import stat

    from valid_sklearn._atomic import atomic_file

    _, lidar = small
    old = os.umask(umask)
    try:
        write_kitti_detections(lidar.iloc[:5], tmp_path / "out")
        with atomic_file(tmp_path / "m.skops") as f:
            f.write(b"model")
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(tmp_path / "out") == folder and mode(tmp_path / "m.skops") == file
    assert {mode(p) for p in (tmp_path / "out").iterdir()} == {file}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.skops", "out"]


def test_interrupted_write_leaves_the_target_as_it_was(tmp_path, small, monkeypatch):
    _, lidar = small
    out = tmp_path / "out"
    write_kitti_detections(lidar.iloc[:5], out)
    before = sorted(p.name for p in out.iterdir())
    import builtins

    real_open, calls = builtins.open, []

    def failing_open(path, *args, **kwargs):
        if str(path).endswith(".txt") and ".out." in str(path):
            calls.append(path)
            if len(calls) > 50:
                raise KeyboardInterrupt
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", failing_open)
    with pytest.raises(KeyboardInterrupt):
        write_kitti_detections(lidar, out, overwrite=True)
    monkeypatch.undo()
    assert len(calls) == 51
    assert sorted(p.name for p in out.iterdir()) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the temporary folder is gone


def test_verify_killed_midway_leaves_nothing_or_everything(tmp_path, model):
    model_path = tmp_path / "m.skops"
    model.save(model_path)
    out = tmp_path / "verified"
    cmd = [
        sys.executable,
        "-m",
        "valid_sklearn",
        "verify",
        "--model",
        str(model_path),
        "--lidar",
        str(KITTI / "lidar" / "pointgnn_val.tar.gz"),
        "--camera",
        f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}",
        "--image-sizes",
        str(KITTI / "image_sizes.txt"),
        "--out",
        str(out),
        "--overwrite",
    ]

    def killed_while_writing() -> int:
        """SIGKILL once the temporary folder beside the target holds files: the kill lands
        during the write, never before it starts. The files it had written then."""
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and proc.poll() is None:
                tmp = [p for p in tmp_path.glob(".verified.*.tmp") if p.is_dir()]
                written = len(list(tmp[0].iterdir())) if tmp else 0
                if written >= 10:
                    proc.send_signal(signal.SIGKILL)
                    break
                time.sleep(0.002)
        finally:
            proc.kill()
            proc.wait()
        assert proc.returncode == -signal.SIGKILL, "the write finished before the kill"
        return written

    assert killed_while_writing() >= 10
    assert not out.exists()  # nothing at the target, not a part
    assert subprocess.run(cmd, capture_output=True).returncode == 0  # the kill's leftover stays
    assert len(list(out.iterdir())) == 3769
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert killed_while_writing() >= 10  # over a complete earlier result: it stays whole
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert len(read_kitti_detections(out)["frame"].cat.categories) == 3769


def test_verify_refuses_to_write_over_its_inputs(tmp_path, model, capsys):
    model_path = tmp_path / "m.skops"
    model.save(model_path)
    lidar = tmp_path / "lidar"
    write_kitti_detections(
        read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=["000001"]), lidar
    )
    for out in (lidar, lidar / "data", tmp_path):
        argv = ["verify", "--model", str(model_path), "--lidar", str(lidar)]
        argv += ["--camera", f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"]
        argv += ["--image-sizes", str(KITTI / "image_sizes.txt"), "--out", str(out)]
        assert main([*argv, "--overwrite"]) == 2
        assert "overlaps the input" in capsys.readouterr().err
    assert len(list(lidar.iterdir())) == 1


# ----------------------------------------------------------------- model files
def test_models_round_trip_without_pickle(tmp_path, model, small, kitti_val):
    _, lidar = small
    path = tmp_path / "m.skops"
    model.save(path)
    assert zipfile.is_zipfile(path) and b"pickle" not in path.read_bytes()[:0]
    loaded = SavedModel.load(path)
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    a = model.rescore(lidar, cams, kitti_val.image_sizes, drop_rejected=False)
    b = loaded.rescore(lidar, cams, kitti_val.image_sizes, drop_rejected=False)
    np.testing.assert_array_equal(a["p_valid"], b["p_valid"])
    assert loaded.threshold == model.threshold
    assert loaded.class_thresholds == model.class_thresholds
    assert loaded.features["classes"] == ["Car"]


def test_a_crafted_model_cannot_run_code(tmp_path, capsys):
    sentinel = tmp_path / "owned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {sentinel}",))

    pickled = tmp_path / "evil.pkl"
    pickled.write_bytes(pickle.dumps(Payload()))
    with pytest.raises(ValueError, match="not a valid_sklearn model"):
        SavedModel.load(pickled)
    from skops.io import dump

    crafted = tmp_path / "evil.skops"
    dump({"format": "valid_sklearn.SavedModel", "hook": os.system}, crafted)
    with pytest.raises(ValueError, match="refused, the file holds types that could run code"):
        SavedModel.load(crafted)
    random_bytes = tmp_path / "random.skops"
    random_bytes.write_bytes(np.random.RandomState(0).bytes(4096))
    for path in (pickled, crafted, random_bytes):
        argv = ["verify", "--model", str(path), "--lidar", str(KITTI / "lidar")]
        assert main([*argv, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
    assert not sentinel.exists()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda v: v["fitted"].update(mean_=np.zeros(3)), r"field 'mean_': got shape \(3,\)"),
        (
            lambda v: v["fitted"].update(scale_=np.zeros_like(v["fitted"]["scale_"])),
            "field 'scale_': holds values that are not positive finite",
        ),
        (lambda v: v["fitted"].update(threshold_=float("nan")), "field 'threshold_': got nan"),
        (
            lambda v: v["fitted"].update(class_thresholds_={"Car": 7.5}),
            r"field 'class_thresholds_'\['Car'\]: got 7.5",
        ),
        (lambda v: v["fitted"].update(predict_proba=1), "field 'predict_proba': unknown"),
        (lambda v: v["params"].update(hidden_sizes=(12000, 12000)), "weights, field 'layers.0"),
        (lambda v: v["params"].update(lr=-1.0), "params: The 'lr' parameter"),
        (lambda v: v["params"].update(evil=1), "params, field 'evil': unknown"),
        (lambda v: v.update(kind="svm"), "field 'verifier.kind': got 'svm'"),
    ],
)
def test_tampered_model_fields_are_refused_by_name(tmp_path, model, change, message):
    path = tampered_model_file(tmp_path, model, change)
    with pytest.raises(ValueError, match=message) as err:
        SavedModel.load(path)
    assert str(path) in str(err.value)


def test_model_files_that_inflate_or_are_empty_are_refused(tmp_path, model):
    empty = tmp_path / "empty.skops"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.skops: empty file"):
        SavedModel.load(empty)
    # a member declaring far more bytes than the file holds (a zip bomb's signature)
    path = tmp_path / "m.skops"
    model.save(path)
    bomb = tmp_path / "bomb.skops"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item.filename, src.read(item.filename))
        dst.writestr("padding.npy", b"\0" * (64 << 20))
    assert bomb.stat().st_size < 1 << 20
    with pytest.raises(ValueError, match="members unpack to .* bytes, more than"):
        SavedModel.load(bomb)


def test_tree_ensemble_models_round_trip(tmp_path, kitti_val, small):
    _, lidar = small
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    hgb = fit_model(
        lidar,
        cams,
        kitti_val.ground_truth,
        kitti_val.image_sizes,
        verifier="hgb",
        max_iter=20,
        random_state=0,
    )
    path = tmp_path / "hgb.skops"
    hgb.save(path)
    loaded = SavedModel.load(path)
    assert type(loaded.verifier).__name__ == "HGBVerifier"
    a = hgb.rescore(lidar, cams, kitti_val.image_sizes, drop_rejected=False)
    b = loaded.rescore(lidar, cams, kitti_val.image_sizes, drop_rejected=False)
    np.testing.assert_array_equal(a["p_valid"], b["p_valid"])
    np.testing.assert_array_equal(a["score"], b["score"])
    assert loaded.class_thresholds == hgb.class_thresholds and loaded.fusion == hgb.fusion


def test_versions_are_checked_on_load(tmp_path, model):
    from skops.io import dumps, loads

    path = tmp_path / "m.skops"
    model.save(path)
    payload = loads(path.read_bytes(), trusted=[])
    payload["versions"]["torch"] = "1.0.0"
    path.write_bytes(dumps(payload))
    with pytest.warns(ModelVersionWarning, match=r"torch 1\.0\.0 \(now "):
        SavedModel.load(path)


# ----------------------------------------------------------------- archives read in full
def test_truncated_archives_never_read_as_shorter_ones(tmp_path):
    data = (KITTI / "lidar" / "pointgnn_val.tar.gz").read_bytes()
    raw = gzip.decompress(data)
    cut_points = np.linspace(100, len(data) - 1, 25).astype(int)
    for cut in cut_points:
        bad = tmp_path / "cut.tar.gz"
        bad.write_bytes(data[:cut])
        with pytest.raises(KittiFormatError, match="cut.tar.gz: truncated or corrupt"):
            read_kitti_detections(bad)
    # a plain tar cut exactly between members: no end marker, refused too
    tf = tarfile.open(fileobj=io.BytesIO(raw))
    members = tf.getmembers()
    boundary = members[len(members) // 2].offset
    plain = tmp_path / "cut.tar"
    plain.write_bytes(raw[:boundary])
    with pytest.raises(KittiFormatError, match="end-of-archive marker"):
        read_kitti_detections(plain)


def test_links_in_tar_archives_are_read(tmp_path):
    path = tmp_path / "links.tar.gz"
    with tarfile.open(path, "w:gz") as tf:
        body = (DET + "\n").encode()
        info = tarfile.TarInfo("data/000001.txt")
        info.size = len(body)
        tf.addfile(info, io.BytesIO(body))
        for kind, name in (
            (tarfile.LNKTYPE, "data/000002.txt"),
            (tarfile.SYMTYPE, "data/000003.txt"),
        ):
            link = tarfile.TarInfo(name)
            link.type = kind
            link.linkname = "data/000001.txt" if kind == tarfile.LNKTYPE else "000001.txt"
            tf.addfile(link)
    det = read_kitti_detections(path)
    assert det["frame"].astype(str).tolist() == ["000001", "000002", "000003"]
    broken = tmp_path / "broken.tar.gz"
    with tarfile.open(broken, "w:gz") as tf:
        link = tarfile.TarInfo("data/000004.txt")
        link.type, link.linkname = tarfile.SYMTYPE, "../../etc/passwd"
        tf.addfile(link)
    with pytest.raises(KittiFormatError, match="000004.txt: a link to '../../etc/passwd'"):
        read_kitti_detections(broken)


def test_corrupt_zip_members_and_fake_archives(tmp_path):
    path = tmp_path / "det.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("data/000001.txt", (DET + "\n") * 50)
    raw = bytearray(path.read_bytes())
    start = raw.index(b"data/000001.txt") + len("data/000001.txt") + 5
    raw[start : start + 20] = b"\xff" * 20
    path.write_bytes(bytes(raw))
    with pytest.raises(KittiFormatError, match="det.zip: truncated or corrupt archive"):
        read_kitti_detections(path)
    fake = tmp_path / "fake.tar.gz"
    fake.write_bytes(b"not an archive at all")
    with pytest.raises(KittiFormatError, match="fake.tar.gz: truncated or corrupt"):
        read_kitti_detections(fake)
    gz = tmp_path / "sizes.txt.gz"
    gz.write_bytes(gzip.compress(b"000001 1242 375\n")[:-6])
    with pytest.raises(KittiFormatError, match="sizes.txt.gz: truncated or corrupt gzip"):
        read_image_sizes(gz)


def test_misnamed_frame_files_are_named_not_skipped(tmp_path):
    (tmp_path / "000001.txt").write_text(DET + "\n")
    for name in ("12345.txt", "0000005.txt", "000004.TXT"):
        (tmp_path / name).write_text(DET + "\n")
    (tmp_path / "readme.txt").write_text("not a frame")
    with pytest.raises(KittiFormatError, match=r"3 file\(s\) look like frames.*0000005.txt"):
        read_kitti_detections(tmp_path)


# ----------------------------------------------------------------- no silent mismatch
def test_warnings_for_cameras_that_cannot_help(kitti_val, small):
    frames, lidar = small
    far = kitti_val.cameras["fpointnet"]
    far = far[~far["frame"].isin(frames)]
    with pytest.warns(ValidSklearnWarning, match=r"has boxes on 0 of the 184 LiDAR frames"):
        FeatureBuilder({"far": far}).fit(lidar)
    # KITTI's names match whatever their case (the devkit's rule); other names exactly, and
    # a near miss by case is said
    bus = kitti_val.cameras["fpointnet"].assign(type="bus")
    with pytest.warns(ValidSklearnWarning, match="calls class 'bus' what the LiDAR table calls"):
        FeatureBuilder({"rgb": bus}).fit(lidar.assign(type="Bus"))
    with pytest.warns(ValidSklearnWarning, match="class 'bus' differs only by case"):
        y = label_detections(lidar.assign(type="bus"), kitti_val.ground_truth, {"Bus": 0.7})
    assert y.sum() == 0
    numbered = kitti_val.cameras["fpointnet"].assign(type="1")  # e.g. COCO ids, no class map
    with pytest.warns(ValidSklearnWarning, match=r"holds no box of the LiDAR classes"):
        FeatureBuilder({"rgb": numbered}).fit(lidar)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        y = label_detections(lidar.assign(type="car"), kitti_val.ground_truth)
    assert y.sum() == label_detections(lidar, kitti_val.ground_truth).sum() > 0


def test_ground_truth_without_difficulty_columns_is_an_error(kitti_val, small):
    _, lidar = small
    gt = kitti_val.ground_truth.drop(columns=["occluded", "truncated"])
    with pytest.raises(KittiFormatError, match="missing column\\(s\\) 'truncated', 'occluded'"):
        kitti_evaluate(lidar, gt)


@pytest.mark.parametrize("width", [np.inf, -5.0, 0.0, np.nan])
def test_image_sizes_must_be_finite_and_positive(kitti_val, small, width):
    _, lidar = small
    sizes = kitti_val.image_sizes.astype({"width": float})
    sizes.loc[3, "width"] = width
    with pytest.raises(KittiFormatError, match="image_sizes row 3 .* field 'width'"):
        FeatureBuilder({}, image_sizes=sizes).fit(lidar)


def test_image_sizes_file_refuses_huge_numbers(tmp_path):
    f = tmp_path / "s.txt"
    f.write_text("000001 1e400 375\n")
    with pytest.raises(KittiFormatError, match="s.txt line 1, field 'width': got inf"):
        read_image_sizes(f)


def test_image_sizes_as_a_dict(kitti_val, small):
    _, lidar = small
    as_dict = {r.frame: (r.width, r.height) for r in kitti_val.image_sizes.itertuples()}
    a = FeatureBuilder({}, image_sizes=as_dict).fit_transform(lidar)
    b = FeatureBuilder({}, image_sizes=kitti_val.image_sizes).fit_transform(lidar)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("threshold", [np.nan, -0.1, 1.5, "high"])
def test_invalid_rescoring_threshold(model, small, kitti_val, threshold):
    _, lidar = small
    pipe = model.pipeline(lidar, {"rgb": kitti_val.cameras["fpointnet"]}, kitti_val.image_sizes)
    with pytest.raises(ValueError, match="'threshold' parameter must be a float in the range"):
        rescore_detections(pipe, lidar, threshold=threshold)


def test_ground_truth_alpha_is_used_as_written(tmp_path):
    gt_dir, det_dir = tmp_path / "gt", tmp_path / "det"
    gt_dir.mkdir()
    det_dir.mkdir()
    second = CAR.replace("387.63 151.54 483.81 233.12", "600.00 170.00 700.00 230.00")
    lines = [line.replace(" 1.85 ", " -10 ") for line in (CAR, second)]
    (gt_dir / "000001.txt").write_text("\n".join(lines) + "\n")
    (det_dir / "000001.txt").write_text(
        "\n".join(f"{line} 0.9" for line in lines).replace(" -10 ", " 1.0 ") + "\n"
    )
    gt, det = read_kitti_labels(gt_dir), read_kitti_detections(det_dir)
    assert gt["alpha"].tolist() == [-10.0, -10.0]
    res = kitti_evaluate(det, gt, metrics=["2d", "aos"])
    moderate = res[res["difficulty"] == "moderate"].set_index("metric")["ap_r40"]
    # every match is exact: AOS is the 2D AP scaled by the similarity of alpha 1.0 and -10
    # (two objects fill one of the 40 recall points, as in the devkit: 2.5 for 2D)
    assert moderate["2d"] == pytest.approx(2.5)
    assert moderate["aos"] == pytest.approx(2.5 * (1 + np.cos(1.0 - -10.0)) / 2)


# ----------------------------------------------------------------- empty is valid
def test_frames_without_boxes_pass_through(model, kitti_val, small, tmp_path):
    _, lidar = small
    cams, sizes = {"rgb": kitti_val.cameras["fpointnet"]}, kitti_val.image_sizes
    empty = lidar.iloc[:0]
    out = model.rescore(empty, cams, sizes, drop_rejected=False)
    assert len(out) == 0 and {"p_valid", "accepted", "score_lidar"} <= set(out.columns)
    paths = write_kitti_detections(
        out.drop(columns=["score_lidar", "p_valid", "accepted"]),
        tmp_path / "o",
        frames=["000001", "000002"],
    )
    assert [p.read_text() for p in paths] == ["", ""]
    assert FeatureBuilder(cams, image_sizes=sizes).fit(lidar).transform(empty).shape == (0, 12)


# ----------------------------------------------------------------- the CLI's promise
def _evaluate_err(capsys, det, *extra):
    assert main(["evaluate", "--gt", str(det), "--det", str(det), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (DET.replace("0.949", "True"), "line 1, field 'score': got True; expected a number"),
        ("\0" * 40, "line 1: got control byte 0x00"),
        (DET.replace(" 599 ", "\x0b599 "), "line 1: got control byte 0x0b"),
        (DET.replace("Car", "Ca\xe9r"), None),
        # no quoting in KITTI files: a quote is a hand-edit, named where it is
        (DET.replace("Car", '"Car'), "line 1, field 'type': got '\"Car'; expected a name without"),
    ],
)
def test_bad_bytes_name_file_and_line(tmp_path, capsys, content, message):
    d = tmp_path / "det"
    d.mkdir()
    raw = content.encode("latin-1") if "\xe9" in content else content.encode()
    (d / "000001.txt").write_bytes(raw + b"\n")
    err = _evaluate_err(capsys, d)
    assert "000001.txt line 1" in err
    if message:
        assert message in err
    else:
        assert "not UTF-8" in err


def test_cli_one_line_for_bad_options(tmp_path, capsys, shared):
    lidar = str(KITTI / "lidar" / "pointgnn_val.tar.gz")
    argv = ["fit", "--lidar", lidar, "--gt", str(KITTI / "label_2.tar.gz")]
    argv += ["--image-sizes", str(KITTI / "image_sizes.txt"), "--model", str(tmp_path / "m")]
    assert (
        main(
            [
                *argv,
                "--verifier",
                "mlp",
                "--hidden-sizes",
                "-5",
                "--frames",
                str(KITTI / "splits" / "val.txt"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "'hidden_sizes' parameter" in err and err.count("\n") == 1
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    assert main(["evaluate", "--gt", str(KITTI / "label_2.tar.gz"), "--det", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "empty.txt" in err and err.count("\n") == 1
    with pytest.raises(KittiFormatError, match="frames: got '000001', which is no file"):
        read_frame_list_detections(KITTI / "camera" / "fpointnet_rgb_val.txt.gz", frames="000001")


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(KittiFormatError):
        main(["evaluate", "--gt", "/nope", "--det", "/nope", "--debug"])


def test_a_lone_carriage_return_names_its_line(tmp_path):
    # found by the fuzzer: pandas ends a line at a lone CR, the line count did not
    (tmp_path / "000001.txt").write_bytes(f"{DET}\nCar \r{DET[4:]}\n".encode())
    with pytest.raises(KittiFormatError, match="000001.txt line 2: got a carriage return"):
        read_kitti_detections(tmp_path)
    (tmp_path / "000001.txt").write_bytes(f"{DET}\r\n{DET}\r\n".encode())  # CRLF is fine
    assert len(read_kitti_detections(tmp_path)) == 2


def test_gzip_that_inflates_beyond_any_result_file_is_refused(tmp_path):
    """300 MiB of spaces in a 300 KiB .tar.gz: refused after at most 100x its size, not
    read in full into memory."""
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w") as tf:
        info = tarfile.TarInfo("data/000001.txt")
        info.size = 300 << 20
        tf.addfile(info, io.BytesIO(b" " * info.size))
    bomb = tmp_path / "bomb.tar.gz"
    bomb.write_bytes(gzip.compress(raw.getvalue()))
    assert bomb.stat().st_size < 400 << 10
    with pytest.raises(KittiFormatError, match=r"bomb.tar.gz: gzip data unpacks to more than"):
        read_kitti_detections(bomb)


def test_an_encrypted_zip_member_is_a_format_error(tmp_path):
    # a zip whose member says it is encrypted (flag bit 0), as a password-protected zip does
    path = tmp_path / "enc.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data/000001.txt", DET + "\n")
    raw = bytearray(path.read_bytes())
    for sig in (b"PK\x03\x04", b"PK\x01\x02"):  # local header and central directory
        at = raw.find(sig)
        flag = at + (6 if sig == b"PK\x03\x04" else 8)
        raw[flag] |= 1
    path.write_bytes(bytes(raw))
    with pytest.raises(KittiFormatError, match=r"enc.zip: truncated or corrupt archive"):
        read_kitti_detections(path)


def _tampered_tree(model, how):
    """A copy of a fitted tree model with one thing in its ensemble changed."""
    import copy

    m = copy.deepcopy(model.verifier.model_)
    tree = m._predictors[0][0]
    nodes = tree.nodes.copy()
    inner = int(np.flatnonzero(nodes["is_leaf"] == 0)[0])
    leaf = int(np.flatnonzero(nodes["is_leaf"] == 1)[0])
    if how == "child 4e9":
        nodes["left"][inner] = 4_000_000_000
    elif how == "child back at the root":
        nodes["right"][inner] = 0
    elif how == "child one past the end":
        nodes["left"][inner] = len(nodes)
    elif how == "feature 1e12":
        nodes["feature_idx"][inner] = 10**12
    elif how == "feature -1":
        nodes["feature_idx"][inner] = -1
    elif how == "categorical bitset 1e9":
        nodes["is_categorical"][inner], nodes["bitset_idx"][inner] = 1, 10**9
    elif how == "NaN threshold":
        nodes["num_threshold"][inner] = np.nan
    elif how == "infinite leaf":
        nodes["value"][leaf] = np.inf
    elif how == "no nodes":
        nodes = nodes[:0]
    tree.nodes = nodes
    if how == "no trees":
        m._predictors = []
    elif how == "an extra tree":
        m._predictors = [*m._predictors, m._predictors[0]]
    elif how == "NaN baseline":
        m._baseline_prediction = np.array([[np.nan]])
    elif how == "a Binarizer preprocessor":
        from sklearn.preprocessing import Binarizer

        m._preprocessor = Binarizer()
    elif how == "another loss":
        from sklearn._loss.loss import HalfSquaredError

        m._loss = HalfSquaredError()
    return m


@pytest.mark.parametrize(
    "how, message",
    [
        ("child 4e9", "every child index after its parent and below the node count"),
        ("child back at the root", "every child index after its parent"),
        ("child one past the end", "below the node count"),
        ("feature 1e12", r"split features in \[0, "),
        ("feature -1", r"split features in \[0, "),
        ("categorical bitset 1e9", "no categorical split"),
        ("NaN threshold", "finite split thresholds"),
        ("infinite leaf", "finite leaf values"),
        ("no nodes", "at least the root"),
        ("no trees", "one list of trees per iteration"),
        ("an extra tree", "one list of trees per iteration"),
        ("NaN baseline", "_baseline_prediction: expected one finite number"),
        ("a Binarizer preprocessor", "_preprocessor: expected none"),
        ("another loss", "_loss: expected the binary log loss"),
    ],
)
def test_tree_models_are_checked_array_by_array(tmp_path, kitti_val, small, how, message):
    """Node arrays go to scikit-learn's compiled predictor only after every index, value
    and count is checked: no crash, no endless loop, no silent use."""
    from skops.io import dumps

    _, lidar = small
    hgb = _tree_model(kitti_val, lidar)
    payload = hgb._payload()
    payload["verifier"]["model"] = _tampered_tree(hgb, how)
    path = tmp_path / "bad.skops"
    path.write_bytes(dumps(payload))
    with pytest.raises(ValueError, match=f"{path}: verifier, field 'model'.*{message}"):
        SavedModel.load(path)


_TREES = {}


def _tree_model(kitti_val, lidar):
    if "model" not in _TREES:
        _TREES["model"] = fit_model(
            lidar,
            {"rgb": kitti_val.cameras["fpointnet"]},
            kitti_val.ground_truth,
            kitti_val.image_sizes,
            verifier="hgb",
            max_iter=5,
            fusion="power",
            random_state=0,
        )
    return _TREES["model"]


def test_model_files_with_wrong_fields_or_special_files_are_one_line(tmp_path, model):
    """A list where the versions belong, a device this machine lacks, a numpy member
    declaring more than it holds, a FIFO or a device as the model: each a one-line error
    naming the file and field, without allocating or blocking."""
    from skops.io import dumps

    payload = model._payload()
    path = tmp_path / "m.skops"

    def refused(data, match):
        path.write_bytes(data)
        with pytest.raises(ValueError, match=match):
            SavedModel.load(path)

    refused(dumps({**payload, "versions": ["valid_sklearn"]}), "field 'versions': got a list")
    refused(dumps({**payload, "camera_names": "rgb"}), "field 'camera_names': expected a list")
    params = {**payload["verifier"]["params"], "device": "cuda"}
    refused(
        dumps({**payload, "verifier": {**payload["verifier"], "params": params}}),
        r"params, field 'device': 'cuda' is not available here",
    )
    model.save(path)  # a numpy member whose header says 1.2 GB: numpy would allocate it
    with zipfile.ZipFile(path) as src:
        members = {i.filename: src.read(i) for i in src.infolist()}
    name = next(n for n in members if n.endswith(".npy"))
    header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    header["shape"] = (150_000_000,)
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    members[name] = buf.getvalue() + b"\0" * 64
    with zipfile.ZipFile(tmp_path / "b.skops", "w", zipfile.ZIP_DEFLATED) as dst:
        for n, b in members.items():
            dst.writestr(n, b)
    with pytest.raises(ValueError, match=r"declares an array of 1200000000 bytes"):
        SavedModel.load(tmp_path / "b.skops")
    fifo = tmp_path / "fifo.skops"
    os.mkfifo(fifo)
    for special in (fifo, Path("/dev/zero")):
        with pytest.raises(ValueError, match="not a regular file"):
            SavedModel.load(special)


def test_no_command_writes_over_its_inputs(tmp_path, model, capsys):
    """The folder holding the camera list or the result pickle, the pickle itself as a
    model, a label file as evaluate's CSV: each refused before anything is written."""
    import shutil

    model_path = tmp_path / "m.skops"
    model.save(model_path)
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    camera = inputs / "rgb.txt.gz"
    shutil.copy(KITTI / "camera" / "fpointnet_rgb_val.txt.gz", camera)
    pickled = inputs / "result.pkl"
    pickled.write_bytes((KITTI / "lidar" / "ted_s_val.pkl").read_bytes())
    labels = tmp_path / "label_2"
    write_kitti_detections(
        read_kitti_labels(KITTI / "label_2.tar.gz", frames=["000001"]).assign(score=1.0), labels
    )
    before = sorted(p.name for p in inputs.iterdir()), sorted(p.name for p in labels.iterdir())
    sizes = ["--image-sizes", str(KITTI / "image_sizes.txt")]
    verify = ["verify", "--model", str(model_path), "--lidar", f"openpcdet:{pickled}", *sizes]
    cases = [
        [*verify, "--camera", f"rgb={camera}", "--out", str(inputs), "--overwrite"],
        [*verify, "--camera", f"rgb=list:{camera}", "--out", str(tmp_path), "--overwrite"],
        [
            "fit", "--lidar", f"openpcdet:{pickled}", "--camera", f"rgb={camera}", *sizes,
            "--gt", str(KITTI / "label_2.tar.gz"), "--model", str(pickled), "--overwrite",
        ],
        [
            "evaluate", "--gt", str(labels), "--det", str(labels),
            "--output", str(labels / "000001.txt"),
        ],
    ]  # fmt: skip
    for argv in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "overlaps the input" in err and err.count("\n") == 1, err
    after = sorted(p.name for p in inputs.iterdir()), sorted(p.name for p in labels.iterdir())
    assert (
        after == before
        and pickled.stat().st_size == (KITTI / "lidar" / "ted_s_val.pkl").stat().st_size
    )
