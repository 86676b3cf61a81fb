"""``evaluate --baseline``: the effect of verification from the command line, AP side by side
and the paper's Table I (false positives removed, true positives lost)."""

import pandas as pd

from conftest import KITTI
from valid_sklearn import kitti_evaluate
from valid_sklearn.cli import main
from valid_sklearn.io import read_kitti_detections, read_kitti_labels

CAMERA = f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
GT = str(KITTI / "label_2.tar.gz")


def fitted_verify(tmp_path, lidar: str, val_frames, n_test: int) -> tuple[list, str]:
    """A model fitted by the command line on 400 val frames; the ``verify`` arguments for
    the next ``n_test`` frames (without ``--out``) and their split file."""
    train, test = tmp_path / "train.txt", tmp_path / "test.txt"
    train.write_text("\n".join(val_frames[:400]) + "\n")
    test.write_text("\n".join(val_frames[400 : 400 + n_test]) + "\n")
    fit = ["fit", "--lidar", lidar, "--camera", CAMERA, "--gt", GT, "--frames", str(train)]
    assert main([*fit, "--model", str(tmp_path / "m.skops")]) == 0
    verify = ["verify", "--model", str(tmp_path / "m.skops"), "--lidar", lidar]
    return [*verify, "--camera", CAMERA, "--frames", str(test)], str(test)


def test_evaluate_against_the_lidar_files_counts_what_the_verifier_rejected(
    tmp_path, shared, val_frames, capsys
):
    lidar = str(KITTI / "lidar" / "pointgnn_val.tar.gz")
    verify, test = fitted_verify(tmp_path, lidar, val_frames, 400)
    assert main([*verify, "--out", str(tmp_path / "v")]) == 0
    capsys.readouterr()
    argv = ["evaluate", "--gt", GT, "--det", str(tmp_path / "v"), "--baseline", lidar]
    argv += ["--frames", test, "--classes", "Car", "--output", str(tmp_path / "e.csv")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "boxes rejected by the verifier (demoted below 0)" in out
    table = pd.read_csv(tmp_path / "e.csv", dtype={"difficulty": str})
    # the mechanics: the same numbers kitti_evaluate gives for each file
    frames = val_frames[400:800]
    labels = read_kitti_labels(KITTI / "label_2.tar.gz", frames=frames)
    rescored = read_kitti_detections(tmp_path / "v")
    base = read_kitti_detections(KITTI / "lidar" / "pointgnn_val.tar.gz", frames=frames)
    keys = ["class", "metric", "difficulty"]
    ours = kitti_evaluate(rescored, labels, frames, ["Car"]).set_index(keys)
    theirs = kitti_evaluate(base, labels, frames, ["Car"]).set_index(keys)
    kept = kitti_evaluate(rescored[rescored["score"] >= 0], labels, frames, ["Car"])
    kept = kept.set_index(keys)
    row = table.set_index(keys).loc[("Car", "3d", "moderate")]
    want = ("Car", "3d", "moderate")
    assert abs(row["AP_R40"] - ours.loc[want, "ap_r40"]) < 1e-4
    assert abs(row["gain"] - (ours.loc[want, "ap_r40"] - theirs.loc[want, "ap_r40"])) < 1e-4
    removed = 100 * (theirs.loc[want, "fp"] - kept.loc[want, "fp"]) / theirs.loc[want, "fp"]
    assert abs(row["FP_removed_%"] - removed) < 1e-3 and row["FP_removed_%"] > 0
    assert row["tp"] == theirs.loc[want, "tp"] and row["tp_kept"] == kept.loc[want, "tp"]


def test_verify_writes_a_result_pickle_that_reads_back_equal(tmp_path, shared, val_frames):
    from valid_sklearn.io import read_openpcdet_results

    lidar = str(KITTI / "lidar" / "ted_s_val.pkl")  # an OpenPCDet result.pkl, no prefix
    verify, test = fitted_verify(tmp_path, lidar, val_frames, 300)
    assert main([*verify, "--out", str(tmp_path / "kitti")]) == 0
    pkl = tmp_path / "result.pkl"
    assert main([*verify, "--out", str(pkl), "--out-format", "openpcdet"]) == 0
    a = read_kitti_detections(tmp_path / "kitti")
    b = read_openpcdet_results(pkl)
    assert list(b["frame"].cat.categories) == sorted(val_frames[400:700])
    for col in ("x1", "y2", "h", "l", "z", "ry", "score"):
        assert (a[col].to_numpy() == b[col].to_numpy()).all(), col
    for det in (str(tmp_path / "kitti"), f"openpcdet:{pkl}"):
        argv = ["evaluate", "--gt", GT, "--det", det, "--frames", test, "--classes", "Car"]
        assert main([*argv, "--output", str(tmp_path / f"{len(det)}.csv")]) == 0
    one, two = (pd.read_csv(p) for p in sorted(tmp_path.glob("*.csv")))
    pd.testing.assert_frame_equal(one, two)


def test_a_class_the_baseline_lacks_has_ap_0_and_raw_negative_scores_are_no_rejections(
    tmp_path, kitti_val, capsys
):
    from valid_sklearn.io import write_kitti_detections

    frames = kitti_val.frames[:200]
    (tmp_path / "f.txt").write_text("\n".join(frames) + "\n")
    lidar = kitti_val.lidar["pointrcnn"]
    lidar = lidar[lidar["frame"].isin(frames)]
    write_kitti_detections(lidar, tmp_path / "det", frames=frames)
    write_kitti_detections(lidar[lidar["type"] == "Car"], tmp_path / "cars", frames=frames)
    base = ["evaluate", "--gt", GT, "--frames", str(tmp_path / "f.txt")]
    out = tmp_path / "e.csv"
    argv = [*base, "--det", str(tmp_path / "det"), "--baseline", str(tmp_path / "cars")]
    assert main([*argv, "--output", str(out)]) == 0
    assert "no box of Cyclist, Pedestrian in the baseline: its AP 0" in capsys.readouterr().out
    table = pd.read_csv(out)
    ped = table[table["class"] == "Pedestrian"]
    assert (ped["baseline_AP_R40"] == 0).all() and (ped["gain"] == ped["AP_R40"]).all()
    assert (ped["AP_R40"] > 0).all()
    # a detector whose own scores go below 0 (logits): a negative score is no rejection
    shifted = lidar.assign(score=lidar["score"] - 100.0)
    write_kitti_detections(shifted, tmp_path / "logits", frames=frames)
    argv = [*base, "--det", str(tmp_path / "logits"), "--baseline", str(tmp_path / "logits")]
    assert main([*argv, "--output", str(tmp_path / "l.csv")]) == 0
    assert "demoted boxes cannot be told apart" in capsys.readouterr().out
    assert "FP_removed_%" not in pd.read_csv(tmp_path / "l.csv").columns


def test_an_empty_result_is_compared_with_the_baseline_not_skipped(tmp_path, kitti_val, capsys):
    from valid_sklearn.io import write_kitti_detections
    from valid_sklearn.tables import empty_table

    frames = kitti_val.frames[:100]
    (tmp_path / "f.txt").write_text("\n".join(frames) + "\n")
    lidar = kitti_val.lidar["pointgnn"]
    write_kitti_detections(lidar[lidar["frame"].isin(frames)], tmp_path / "base", frames=frames)
    write_kitti_detections(empty_table(frames), tmp_path / "none", frames=frames)
    argv = ["evaluate", "--gt", GT, "--frames", str(tmp_path / "f.txt"), "--det",
            str(tmp_path / "none"), "--baseline", str(tmp_path / "base"),
            "--output", str(tmp_path / "e.csv")]  # fmt: skip
    assert main(argv) == 0
    assert "against the baseline" in capsys.readouterr().out
    table = pd.read_csv(tmp_path / "e.csv")
    assert set(table["class"]) == {"Car"} and len(table) == 4 * 3
    assert (table["AP_R40"] == 0).all() and (table["gain"] == -table["baseline_AP_R40"]).all()
    assert (table["baseline_AP_R40"] > 0).all()
