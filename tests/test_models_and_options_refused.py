"""Model files, verifier options and command-line options that cannot work: each failure a
one-line error naming the file, option or field (or a correct result)."""

import os
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import KITTI as KITTI_DIR
from conftest import tampered_model_file
from valid_sklearn import HGBVerifier, VaLIDVerifier
from valid_sklearn.cli import main
from valid_sklearn.fusion import race_blends
from valid_sklearn.persistence import SavedModel
from valid_sklearn.training import fit_model

PACKAGE_DATA = Path(__file__).resolve().parents[1] / "valid_sklearn" / "datasets" / "data"


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--out", str(PACKAGE_DATA), "--overwrite"],
            "inside the installed valid_sklearn package",
        ),
        (["--jobs", "0"], r"--jobs 0: expected -1 \(every core\) or a positive number"),
        (["--seeds", "0", "0"], "--seeds: seed 0 given twice; expected each frame split once"),
        (["--seeds", "-1"], r"--seeds -1: expected seeds in \[0, 4294967295\]"),
        (["--seeds", str(10**20)], r"--seeds 100000000000000000000: expected seeds in"),
    ],
)
def test_demo_refuses_what_it_cannot_run_before_training(tmp_path, capsys, args, message):
    before = sorted(p.name for p in PACKAGE_DATA.iterdir())
    argv = ["demo", "--lidars", "pointgnn", *args]
    if "--out" not in args:
        argv += ["--out", str(tmp_path / "demo")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err)
    assert sorted(p.name for p in PACKAGE_DATA.iterdir()) == before  # the data untouched
    assert not (tmp_path / "demo").exists()


def test_no_command_writes_into_the_package(tmp_path, capsys):
    inside = PACKAGE_DATA.parent / "model.skops"
    argv = ["fit", "--lidar", "x", "--gt", "y", "--image-sizes", "z", "--model", str(inside)]
    assert main(argv) == 2
    assert "inside the installed valid_sklearn package" in capsys.readouterr().err
    assert not inside.exists()


@pytest.fixture(scope="module")
def clocs_model(kitti_val):
    frames = kitti_val.frames[:200]
    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(frames)]
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    return fit_model(
        part, cams, kitti_val.ground_truth, kitti_val.image_sizes, method="clocs", max_epochs=2
    )


def test_a_model_file_asking_for_100000_threads_gets_the_machines(tmp_path, clocs_model):
    path = tampered_model_file(
        tmp_path, clocs_model, lambda v: v["params"].update(n_threads=10**5)
    )
    assert SavedModel.load(path).verifier.n_threads == (os.cpu_count() or 1)


def test_a_model_kind_of_the_wrong_type_is_named(tmp_path, clocs_model):
    path = tampered_model_file(tmp_path, clocs_model, lambda v: v.update(kind=["hgb"]))
    with pytest.raises(ValueError, match=r"field 'verifier.kind': got \['hgb'\]; expected one"):
        SavedModel.load(path)


def test_race_blends_names_the_argument_of_the_wrong_length(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:50])]
    p, ok = np.full(len(part), 0.5), np.ones(len(part), bool)
    n = len(part)
    with pytest.raises(ValueError, match=rf"'accepted' has {n - 1} values for the {n} rows"):
        race_blends(part, p, ok[:-1], kitti_val.ground_truth)
    with pytest.raises(ValueError, match=rf"'p' has {n - 1} values for the {n} rows"):
        race_blends(part, p[:-1], ok, kitti_val.ground_truth)


@pytest.mark.parametrize(
    "estimator, name",
    [
        (HGBVerifier(b=True), "b"),
        (HGBVerifier(max_iter=True), "max_iter"),
        (VaLIDVerifier(ensemble_size=True), "ensemble_size"),
        (VaLIDVerifier(threshold=False), "threshold"),
    ],
)
def test_a_bool_is_no_number(estimator, name):
    X = np.random.RandomState(0).normal(size=(60, 3))
    y = np.r_[np.zeros(30), np.ones(30)]
    with pytest.raises(ValueError, match=rf"The '{name}' parameter of .* Got (True|False)"):
        estimator.fit(X, y)


def test_a_tree_splitting_one_past_the_last_feature_is_refused(tmp_path, kitti_val):
    import io
    import zipfile

    from sklearn.ensemble._hist_gradient_boosting.common import PREDICTOR_RECORD_DTYPE

    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:200])]
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    model = fit_model(part, cams, kitti_val.ground_truth, kitti_val.image_sizes, max_iter=5)
    model.save(tmp_path / "m.skops")
    n = model.verifier.n_features_in_
    source = zipfile.ZipFile(tmp_path / "m.skops")
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as target:
        tampered = 0
        for name in source.namelist():
            data = source.read(name)
            if name.endswith(".npy"):
                nodes = np.load(io.BytesIO(data), allow_pickle=False)
                if nodes.dtype == PREDICTOR_RECORD_DTYPE and (nodes["is_leaf"] == 0).any():
                    nodes["feature_idx"][np.flatnonzero(nodes["is_leaf"] == 0)[-1]] = n
                    buffer = io.BytesIO()
                    np.save(buffer, nodes)
                    data, tampered = buffer.getvalue(), tampered + 1
            target.writestr(name, data)
    assert tampered == 5 * (1 + (model.verifier.model_2d_ is not None))  # every tree
    (tmp_path / "bad.skops").write_bytes(out.getvalue())
    with pytest.raises(ValueError, match=rf"nodes: expected split features in \[0, {n}\)"):
        SavedModel.load(tmp_path / "bad.skops")


def test_bands_are_refused_where_they_cannot_apply(kitti_val, capsys):
    from valid_sklearn import kitti_evaluate
    from valid_sklearn.tables import KittiFormatError

    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    with pytest.raises(KittiFormatError, match=r"bands: given for by='occlusion'; expected"):
        kitti_evaluate(lidar, gt, classes=["Car"], metrics=["3d"], by="occlusion", bands=[0, 1])
    with pytest.raises(KittiFormatError, match=r"bands: got '0,20'; expected a sequence"):
        kitti_evaluate(lidar, gt, classes=["Car"], metrics=["3d"], by="distance", bands="0,20")
    argv = ["evaluate", "--gt", str(KITTI_DIR / "label_2.tar.gz"), "--det"]
    argv += [str(KITTI_DIR / "lidar" / "pointgnn_val.tar.gz"), "--by", "distance", "--bands", ""]
    assert main(argv) == 2
    assert "--bands '': expected increasing numbers" in capsys.readouterr().err


def test_a_model_of_a_future_format_says_it_is_newer(tmp_path, clocs_model):
    from skops.io import dumps, loads

    clocs_model.save(tmp_path / "m.skops")
    payload = loads((tmp_path / "m.skops").read_bytes(), trusted=[])
    payload["format_version"] = 99
    (tmp_path / "future.skops").write_bytes(dumps(payload))
    with pytest.raises(ValueError, match=r"model format 99, written by a newer valid_sklearn"):
        SavedModel.load(tmp_path / "future.skops")


def _rewritten(tmp_path, model, change):
    """``model`` saved, its whole payload changed by ``change``, written back."""
    from skops.io import dumps, get_untrusted_types, loads

    model.save(tmp_path / "m.skops")
    data = (tmp_path / "m.skops").read_bytes()
    payload = loads(data, trusted=get_untrusted_types(data=data))
    change(payload)
    (tmp_path / "bad.skops").write_bytes(dumps(payload))
    return tmp_path / "bad.skops"


def test_class_lists_that_disagree_are_refused(tmp_path, kitti_val, clocs_model):
    lidar = kitti_val.lidar["pointrcnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:200])]
    cams = {"rgb": kitti_val.cameras["fpointnet"]}
    trees = fit_model(part, cams, kitti_val.ground_truth, kitti_val.image_sizes, max_iter=5)
    assert trees.features["classes"] == ["Car", "Cyclist", "Pedestrian"]

    def swap(payload):
        payload["features"]["classes"] = ["Car", "Pedestrian", "Cyclist"]

    with pytest.raises(ValueError, match=r"field 'features.classes': got .*; expected the"):
        SavedModel.load(_rewritten(tmp_path, trees, swap))

    def rename(payload):
        payload["features"]["classes"] = ["Aar", "Car", "Cyclist"]

    with pytest.raises(ValueError, match=r"one-hot columns for \['Car', 'Cyclist', 'Pedestr"):
        SavedModel.load(_rewritten(tmp_path, trees, rename))

    def reorder(payload):
        payload["verifier"]["fitted"]["class_names_"] = ["Car", "Bus"]

    with pytest.raises(ValueError, match=r"'verifier.fitted.class_names_': got \[.Car., .Bus."):
        SavedModel.load(_rewritten(tmp_path, clocs_model, reorder))


def test_labels_with_frame_ids_of_another_spelling_are_named(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:50])]
    gt = kitti_val.ground_truth.copy()
    gt["frame"] = gt["frame"].astype(str).astype(int)  # 1 instead of '000001'
    p, ok = np.full(len(part), 0.5), np.ones(len(part), bool)
    with pytest.raises(ValueError, match=r"ground_truth row 0 .*field 'frame'.*six-digit"):
        race_blends(part, p, ok, gt)


def test_strata_of_the_wrong_length_or_by_the_thousand_are_refused(kitti_val):
    from valid_sklearn import kitti_evaluate
    from valid_sklearn.tables import KittiFormatError

    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    with pytest.raises(KittiFormatError, match=r"by: the function gave 3 labels for the \d+ "):
        kitti_evaluate(lidar, gt, classes=["Car"], metrics=["3d"], by=lambda t: ["a", "b", "c"])
    with pytest.raises(KittiFormatError, match=r"by: 'score' gives \d+ strata; expected at most"):
        kitti_evaluate(lidar, gt, classes=["Car"], metrics=["3d"], by="score")


@pytest.mark.parametrize("name, text", [("empty.txt", ""), ("empty.json", "[]")])
def test_an_empty_detection_file_gives_ap_0_and_the_label_counts(tmp_path, capsys, name, text):
    (tmp_path / name).write_text(text)
    fmt = "list" if name.endswith(".txt") else "coco"
    argv = ["evaluate", "--gt", str(KITTI_DIR / "label_2.tar.gz")]
    argv += [
        "--det",
        f"{fmt}:{tmp_path / name}",
        "--frames",
        str(KITTI_DIR / "splits" / "val.txt"),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "AP 0 for every class and difficulty; labels: Car 14385, Pedestrian 2280" in out
    assert "Empty DataFrame" not in out


def test_what_a_killed_write_left_is_removed_by_the_next_and_said(tmp_path):
    from valid_sklearn._atomic import STALE_SECONDS, atomic_file, atomic_folder
    from valid_sklearn.tables import ValidSklearnWarning

    old_file = tmp_path / ".m.skops.k1l2.tmp"
    old_folder = tmp_path / ".verified.x9y8.tmp"
    young = tmp_path / ".m.skops.busy.tmp"  # another run may still be writing it
    old_file.write_bytes(b"half a model")
    old_folder.mkdir()
    (old_folder / "000001.txt").write_text("")
    young.write_bytes(b"")
    then = os.path.getmtime(young) - STALE_SECONDS - 60
    for p in (old_file, old_folder):
        os.utime(p, (then, then))
    with pytest.warns(ValidSklearnWarning, match=r"removed 1 leftover\(s\) of an interrupted"):
        with atomic_file(tmp_path / "m.skops") as f:
            f.write(b"model")
    with pytest.warns(ValidSklearnWarning, match=r"\.verified\.x9y8\.tmp"):
        with atomic_folder(tmp_path / "verified") as out:
            (out / "000001.txt").write_text("")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".m.skops.busy.tmp",
        "m.skops",
        "verified",
    ]


def test_a_huge_array_is_refused_from_its_header_before_the_file_is_read(tmp_path, clocs_model):
    import subprocess
    import sys
    import zipfile

    from numpy.lib import format as npy

    clocs_model.save(tmp_path / "m.skops")
    n = 40_000_000  # 320 MB of float64, stored uncompressed as skops stores its members
    with (
        zipfile.ZipFile(tmp_path / "m.skops") as src,
        zipfile.ZipFile(tmp_path / "big.skops", "w", zipfile.ZIP_STORED) as out,
    ):
        for info in src.infolist():
            out.writestr(info, src.read(info))
        with out.open("huge.npy", "w", force_zip64=True) as f:
            header = {"descr": "<f8", "fortran_order": False, "shape": (n,)}
            npy.write_array_header_1_0(f, header)
            zeros = bytes(1 << 24)
            for _ in range(n * 8 // len(zeros)):
                f.write(zeros)
    code = (
        "import resource, sys; from valid_sklearn.persistence import SavedModel\n"
        "try:\n    SavedModel.load(sys.argv[1])\nexcept ValueError as e:\n    print(e)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)"
    )

    def load(name):
        done = subprocess.run(
            [sys.executable, "-c", code, str(tmp_path / name)],
            capture_output=True,
            text=True,
            check=True,
        )
        *message, peak_mib = done.stdout.strip().splitlines()
        return " ".join(message), int(peak_mib)

    message, peak = load("big.skops")
    assert "member 'huge.npy' declares an array of 320000000 bytes" in message
    _, small = load("m.skops")
    assert peak < small + 100  # refused before the 320 MB file was read
