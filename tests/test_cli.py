import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import KITTI, REFERENCE
from valid_sklearn.cli import main
from valid_sklearn.io import read_kitti_detections
from valid_sklearn.tables import known_frames


def test_help_from_module_and_script():
    script = Path(sys.executable).with_name("valid-sklearn")  # installed beside this python
    for cmd in ([sys.executable, "-m", "valid_sklearn", "--help"], [str(script), "--help"]):
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        assert "demo" in out and "evaluate" in out and "verify" in out


def test_evaluate_reproduces_the_devkit(tmp_path, capsys, shared):
    csv = tmp_path / "ap.csv"
    rc = main(
        [
            "evaluate",
            "--gt",
            str(KITTI / "label_2.tar.gz"),
            "--det",
            str(KITTI / "lidar" / "pointgnn_val.tar.gz"),
            "--frames",
            str(KITTI / "splits" / "val.txt"),
            "--output",
            str(csv),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "AP_R40" in printed and "82.29" in printed
    got = pd.read_csv(csv)
    ref = pd.read_csv(REFERENCE / "summary.csv")
    ref = ref[ref["set"] == "pointgnn_val"].drop(columns="set")
    merged = got.merge(ref, on=["class", "metric", "difficulty"], suffixes=("", "_ref"))
    assert len(merged) == len(ref) == 12
    np.testing.assert_allclose(merged["ap_r40"], merged["ap_r40_ref"], atol=0.01)
    np.testing.assert_allclose(merged["ap_r11"], merged["ap_r11_ref"], atol=0.01)


def test_evaluate_list_format_with_classes(tmp_path, shared):
    csv = tmp_path / "ap.csv"
    assert (
        main(
            [
                "evaluate",
                "--gt",
                str(KITTI / "label_2.tar.gz"),
                "--det",
                str(KITTI / "camera" / "fpointnet_rgb_val.txt.gz"),
                "--det-format",
                "list",
                "--frames",
                str(KITTI / "splits" / "val.txt"),
                "--classes",
                "Pedestrian",
                "--output",
                str(csv),
            ]
        )
        == 0
    )
    got = pd.read_csv(csv)
    assert got["class"].unique().tolist() == ["Pedestrian"]
    assert got["ap_r40"].round(2).tolist() == [86.80, 79.09, 73.24]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--gt", "/nope", "--det", "/nope"], "no such file or folder"),
        (
            [
                "--gt",
                str(KITTI / "label_2.tar.gz"),
                "--det",
                str(KITTI / "image_sizes.txt"),
                "--det-format",
                "kitti",
            ],
            "not a folder, .zip or .tar.gz",
        ),
        (
            [
                "--gt",
                str(KITTI / "label_2.tar.gz"),
                "--det",
                str(KITTI / "splits" / "val.txt"),
                "--det-format",
                "list",
            ],
            "got 1 fields; expected 7",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys, shared):
    assert main(["evaluate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("valid-sklearn evaluate: error:") and message in err
    assert "\n" not in err and "Traceback" not in err


def test_fit_then_verify_then_evaluate(tmp_path, capsys, shared, val_frames):
    frames = tmp_path / "part.txt"
    frames.write_text("\n".join(val_frames[:300]))
    common = [
        "--lidar",
        str(KITTI / "lidar" / "pointgnn_val.tar.gz"),
        "--camera",
        f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}",
        "--image-sizes",
        str(KITTI / "image_sizes.txt"),
        "--frames",
        str(frames),
    ]
    model = tmp_path / "model.skops"
    assert (
        main(
            [
                "fit",
                *common,
                "--gt",
                str(KITTI / "label_2.tar.gz"),
                "--model",
                str(model),
                "--verifier",
                "mlp",
                "--epochs",
                "20",
                "--max-tp-loss",
                "0.02",
                "--rejected",
                "drop",
                "--fusion",  # a fixed rule: the race may leave a class untouched
                "product",
            ]
        )
        == 0
    )
    fitted = capsys.readouterr().out
    from valid_sklearn.persistence import SavedModel

    saved = SavedModel.load(model)
    assert f"threshold {saved.threshold:.4f}" in fitted and "20 epochs" in fitted
    out = tmp_path / "rescored"
    assert main(["verify", "--model", str(model), *common, "--out", str(out)]) == 0
    said = capsys.readouterr().out
    written = read_kitti_detections(out)
    assert f"{len(written)} boxes; the verifier accepted {len(written)} of" in said
    assert f"threshold {saved.threshold:.4f}" in said
    lidar = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=frames)
    assert known_frames(written) == val_frames[:300]  # one file per frame, empty ones too
    assert 0 < len(written) < len(lidar)
    assert (written["score"] <= lidar["score"].max()).all()
    capsys.readouterr()
    # a model trained with camera 'rgb' refuses a differently named camera set
    other = ["--camera", f"yolo={KITTI / 'camera' / 'yolo_2d.tar.gz'}"]
    bad = [a for a in common if not a.startswith("rgb=") and a != "--camera"] + other
    assert main(["verify", "--model", str(model), *bad, "--out", str(out)]) == 2
    assert "trained with cameras ['rgb']" in capsys.readouterr().err
    assert main(["verify", "--model", str(frames), *common, "--out", str(tmp_path / "o")]) == 2
    assert "not a valid_sklearn model" in capsys.readouterr().err
    # an existing result folder is not mixed with new files, unless replaced as a whole
    assert main(["verify", "--model", str(model), *common, "--out", str(out)]) == 2
    assert "folder is not empty" in capsys.readouterr().err
    (out / "999999.txt").write_text("stale")
    argv = ["verify", "--model", str(model), *common, "--out", str(out), "--keep-rejected"]
    assert main([*argv, "--overwrite"]) == 0
    said = capsys.readouterr().out
    assert not (out / "999999.txt").exists()
    every = read_kitti_detections(out)
    assert len(every) == len(lidar) and f"{len(lidar)} boxes; the verifier accepted" in said
    assert "rejected boxes written too" in said


def test_default_fit_demotes_and_the_peer_fits(tmp_path, capsys, shared, val_frames):
    """The defaults (tree ensemble, rejected boxes kept below every accepted one), the
    CLOCs-style fusion, and the refusals of fit's options (each one line, exit 2)."""
    frames = tmp_path / "part.txt"
    frames.write_text("\n".join(val_frames[:300]))
    rgb = f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
    sizes = ["--image-sizes", str(KITTI / "image_sizes.txt")]
    common = ["--lidar", str(KITTI / "lidar" / "pointrcnn_val.tar.gz"), "--camera", rgb, *sizes]
    common += ["--frames", str(frames)]
    gt = ["--gt", str(KITTI / "label_2.tar.gz")]
    model = tmp_path / "model.skops"
    assert main(["fit", *common, *gt, "--model", str(model)]) == 0
    said = capsys.readouterr().out
    assert "hgb verifier" in said and "rejected demoted" in said
    assert "final score per class: Car " in said  # chosen by 3D AP of the --gt frames
    out = tmp_path / "out"
    assert main(["verify", "--model", str(model), *common, "--out", str(out)]) == 0
    said = capsys.readouterr().out
    written = read_kitti_detections(out)
    lidar = read_kitti_detections(KITTI / "lidar" / "pointrcnn_val.tar.gz", frames=frames)
    n_accepted = int(said.split("the verifier accepted ")[1].split(" of")[0])
    assert len(written) == len(lidar) > n_accepted  # nothing dropped: rejected ones demoted
    assert (written["score"] < 0).sum() == len(lidar) - n_accepted
    assert "rejected boxes kept, scored below every accepted one" in said
    # again without --overwrite: refused before training
    assert main(["fit", *common, *gt, "--model", str(model)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    # the CLOCs-style peer through the same commands
    clocs = tmp_path / "clocs.skops"
    assert main(["fit", *common, *gt, "--model", str(clocs), "--method", "clocs"]) == 0
    assert "CLOCs-style pair fusion" in capsys.readouterr().out
    assert main(["verify", "--model", str(clocs), *common, "--out", str(tmp_path / "c")]) == 0
    assert len(read_kitti_detections(tmp_path / "c")) == len(lidar)
    capsys.readouterr()
    # MLP-only options with the trees, ground truth that misses the LiDAR frames, a camera
    # whose classes match nothing, a duplicate class id
    bad = [
        (["--epochs", "5"], "--epochs applies to --verifier mlp only"),
        (["--gt", str(tmp_path / "nolabels")], "no ground truth for"),
    ]
    (tmp_path / "nolabels").mkdir()
    (tmp_path / "nolabels" / f"{val_frames[0]}.txt").write_text("")
    for extra, message in bad:
        # without --frames: every LiDAR frame, whatever the ground truth covers
        argv = ["fit", *common[:-2], "--model", str(tmp_path / "m2.skops"), *extra]
        argv += gt if "--gt" not in extra else []
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    from valid_sklearn.io import write_coco_detections

    cam = read_kitti_detections(KITTI / "camera" / "yolo_2d.tar.gz", frames=frames)
    coco = tmp_path / "cam.json"
    write_coco_detections(cam[cam["score"] > 0.3], coco)
    numbered = tmp_path / "numbered.json"
    import json

    records = json.loads(coco.read_text())
    numbered.write_text(
        json.dumps([{k: v for k, v in r.items() if k != "category_name"} for r in records])
    )
    argv = ["verify", "--model", str(model), *common[:2], *sizes, "--frames", str(frames)]
    assert main([*argv, "--camera", f"rgb=coco:{numbered}", "--out", str(tmp_path / "x")]) == 2
    assert "match none of the LiDAR classes" in capsys.readouterr().err
    # the package's own COCO file names its classes: read back without a class map
    assert main([*argv, "--camera", f"rgb=coco:{coco}", "--out", str(tmp_path / "y")]) == 0
    capsys.readouterr()
    ids = "1=Car,1=Pedestrian"
    assert (
        main(
            [
                *argv,
                "--camera",
                f"rgb=coco:{numbered}",
                "--class-map",
                ids,
                "--out",
                str(tmp_path / "z"),
            ]
        )
        == 2
    )
    assert "id 1 given twice" in capsys.readouterr().err


def test_openpcdet_frames_missing_from_the_pickle_are_an_error(tmp_path, capsys, shared):
    import pickle

    lidar = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz")
    first = sorted(set(lidar["frame"].astype(str)))[:10]
    entries = [
        {
            "frame_id": f,
            "name": np.array([]),
            "bbox": np.zeros((0, 4)),
            "dimensions": np.zeros((0, 3)),
            "location": np.zeros((0, 3)),
            "rotation_y": np.zeros(0),
            "score": np.zeros(0),
        }
        for f in first
    ]
    pkl = tmp_path / "result.pkl"
    pkl.write_bytes(pickle.dumps(entries))
    frames = tmp_path / "frames.txt"
    frames.write_text("\n".join(sorted(set(lidar["frame"].astype(str)))[:40]))
    argv = ["evaluate", "--gt", str(KITTI / "label_2.tar.gz")]
    model = tmp_path / "m.skops"
    assert (
        main(
            [
                "fit",
                "--lidar",
                f"openpcdet:{pkl}",
                *argv[1:],
                "--image-sizes",
                str(KITTI / "image_sizes.txt"),
                "--frames",
                str(frames),
                "--model",
                str(model),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "30 of the requested frames are not in the pickle" in err and err.count("\n") == 1


def test_evaluate_reads_every_detection_format_the_other_commands_read(
    tmp_path, shared, ted_s, fpointnet, gt_val, val_frames
):
    """``--det`` takes each prefix ``--lidar`` / ``--camera`` take: TED-S's result pickle
    gives the devkit's numbers, COCO and list files the in-memory evaluation."""
    gt, frames = str(KITTI / "label_2.tar.gz"), str(KITTI / "splits" / "val.txt")

    def evaluate(*det):
        csv = tmp_path / "ap.csv"
        argv = ["evaluate", "--gt", gt, "--frames", frames, "--output", str(csv), *det]
        assert main(argv) == 0
        return pd.read_csv(csv).set_index(["class", "metric", "difficulty"]).sort_index()

    got = evaluate("--det", f"openpcdet:{KITTI / 'lidar' / 'ted_s_val.pkl'}")
    files = {"2d": "detection", "bev": "detection_ground", "3d": "detection_3d"}
    files["aos"] = "orientation"
    for metric, name in files.items():
        ref = np.loadtxt(REFERENCE / "ted_s_val" / f"stats_car_{name}.txt")
        want = 100 * ref[:, 1:].mean(axis=1)  # AP R40 of easy, moderate, hard
        have = got.loc[("Car", metric), "ap_r40"].loc[["easy", "moderate", "hard"]]
        np.testing.assert_allclose(have, want, atol=5e-5, rtol=0)  # six printed decimals
    from valid_sklearn import kitti_evaluate
    from valid_sklearn.io import write_coco_detections

    want = kitti_evaluate(fpointnet, gt_val, frames=val_frames, metrics=["2d"])
    want = want.set_index(["class", "metric", "difficulty"]).sort_index()["ap_r40"]
    coco = tmp_path / "fpointnet.json"
    write_coco_detections(fpointnet, coco)
    listed = KITTI / "camera" / "fpointnet_rgb_val.txt.gz"
    for det in ([f"coco:{coco}"], [f"list:{listed}"], [str(listed), "--det-format", "list"]):
        have = evaluate("--det", *det)["ap_r40"]
        have = have[have.index.get_level_values("metric") == "2d"]
        np.testing.assert_allclose(have.loc[want.index], want, atol=1e-9, rtol=0)
    assert main(["evaluate", "--gt", f"coco:{coco}", "--det", str(listed)]) == 2


def test_options_that_would_do_nothing_are_refused(tmp_path, capsys, shared, val_frames):
    """The peer's fit refuses VaLID's options, an exponent verify would refuse is refused
    at fit, a class id beyond any integer is one line, a Car-only peer refuses 3 classes."""
    frames = tmp_path / "part.txt"
    frames.write_text("\n".join(val_frames[:80]))
    common = ["--camera", f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"]
    common += ["--image-sizes", str(KITTI / "image_sizes.txt"), "--frames", str(frames)]
    fit = ["fit", *common, "--gt", str(KITTI / "label_2.tar.gz"), "--model"]
    pgnn = ["--lidar", str(KITTI / "lidar" / "pointgnn_val.tar.gz")]
    model = tmp_path / "m.skops"
    for extra, message in (
        (["--method", "clocs", "--epochs", "5"], "--epochs applies to --method valid"),
        (["--method", "clocs", "--threshold", "0.3"], "--threshold applies to --method valid"),
        (["--method", "clocs", "--fusion", "product"], "--fusion applies to --method valid"),
        (["--method", "clocs", "--hidden-sizes", "8"], "--hidden-sizes applies to --method"),
        (["--gamma", "1e6"], "'gamma' parameter of HGBVerifier must be"),
        (["--fusion", "product", "--gamma", "0.5"], "--gamma applies to --fusion power"),
    ):
        assert main([*fit, str(model), *pgnn, *extra]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert not model.exists()
    ids = "1" + "0" * 400 + "=Car"
    assert (
        main(["evaluate", "--gt", str(KITTI / "label_2.tar.gz"), "--det", "x", "--class-map", ids])
        == 2
    )
    assert "expected an id below 10**18" in capsys.readouterr().err
    assert main([*fit, str(model), *pgnn, "--method", "clocs"]) == 0
    capsys.readouterr()
    rcnn = ["--lidar", str(KITTI / "lidar" / "pointrcnn_val.tar.gz")]
    out = ["--out", str(tmp_path / "v")]
    assert main(["verify", "--model", str(model), *common, *rcnn, *out]) == 2
    err = capsys.readouterr().err
    assert "class 'Cyclist' (2 in all) was not among the fitted classes ['Car']" in err


def test_ctrl_c_in_training_writes_nothing(tmp_path, capsys, shared, val_frames, monkeypatch):
    """skorch would end the epochs quietly and the model would be saved as finished."""
    from valid_sklearn.verifiers import _nn

    epochs = []

    def interrupted(self, *args, **kwargs):
        epochs.append(1)
        if len(epochs) == 2:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    original = _nn._Net.run_single_epoch
    monkeypatch.setattr(_nn._Net, "run_single_epoch", interrupted)
    frames = tmp_path / "part.txt"
    frames.write_text("\n".join(val_frames[:80]))
    model = tmp_path / "m.skops"
    argv = ["fit", "--lidar", str(KITTI / "lidar" / "pointgnn_val.tar.gz"), "--gt"]
    argv += [str(KITTI / "label_2.tar.gz"), "--image-sizes", str(KITTI / "image_sizes.txt")]
    argv += ["--frames", str(frames), "--model", str(model), "--verifier", "mlp"]
    assert main(argv) == 130
    assert "interrupted; nothing written" in capsys.readouterr().err
    assert not model.exists() and len(epochs) == 2
