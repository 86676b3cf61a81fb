"""The verifier shipped trained (``pretrained:kitti``): label-free inputs, the final score
chosen on held-out detectors, the shipped file rebuilt bit for bit, and its command line."""

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from valid_sklearn import FrameVerifier, kitti_evaluate, load_pretrained
from valid_sklearn.cli import main
from valid_sklearn.fusion import race_choice_across
from valid_sklearn.io import read_frame_list, read_kitti_detections
from valid_sklearn.label_free import score_quantiles, with_confirmed, with_quantiles
from valid_sklearn.pretrained import (
    PRETRAINED,
    UNSEEN_SIGMAS,
    UNSEEN_TOLERANCE,
    fit_label_free,
)
from valid_sklearn.tables import ValidSklearnWarning

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_model_is_rebuilt_bit_for_bit(shared):
    assert (shared / "kitti" / "splits" / "val_half_a.txt").is_file()
    run = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "build_pretrained.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0 and "identical" in run.stdout, run.stdout + run.stderr


def test_quantiles_keep_every_class_order_and_so_its_ap(kitti_val):
    det = kitti_val.lidar["pointrcnn"]
    q = score_quantiles(det)
    assert ((q > 0) & (q < 1)).all()
    np.testing.assert_array_equal(q, score_quantiles(det[["type", "score"]]))  # nothing else
    for cls in ("Car", "Pedestrian"):
        own = (det["type"] == cls).to_numpy()
        s = det["score"].to_numpy()[own]
        i, j = np.triu_indices(200, 1)
        a, b = s[:200], q[own][:200]
        assert (np.sign(a[i] - a[j]) == np.sign(b[i] - b[j])).all()
    want = kitti_evaluate(det, kitti_val.ground_truth)
    got = kitti_evaluate(with_quantiles(det), kitti_val.ground_truth)
    np.testing.assert_allclose(got["ap_r40"], want["ap_r40"], atol=1e-12)


def test_verifying_needs_no_label(kitti_val, monkeypatch):
    """Labels hidden: the label function raises and the table has detection columns only."""
    import valid_sklearn.labels

    def no_labels(*args, **kwargs):
        raise AssertionError("a label was read")

    monkeypatch.setattr(valid_sklearn.labels, "label_detections", no_labels)
    frames = sorted(kitti_val.frames)[:400]
    det = kitti_val.lidar["ted_s"]
    det = det[det["frame"].isin(frames)].reset_index(drop=True)
    cam = kitti_val.cameras["yolo"]
    cam = cam[cam["frame"].isin(frames)]
    model = load_pretrained()
    bare = det[["frame", "type", "x1", "y1", "x2", "y2", "h", "w", "l", "x", "y", "z", "ry",
                "score"]]  # fmt: skip
    out = model.rescore(bare, {"front": cam}, kitti_val.image_sizes)
    full = model.rescore(det, {"front": cam}, kitti_val.image_sizes)
    np.testing.assert_array_equal(out["score"].to_numpy(), full["score"].to_numpy())
    np.testing.assert_array_equal(out["score_lidar"].to_numpy(), det["score"].to_numpy())
    # the final score ranks by the confirmed score's blend: Car's rule, with its threshold
    v = model.verifier
    q = with_confirmed(bare, cam, share=model.features["quantile_share"])["score"].to_numpy()
    b = v.fusion_b_["Car"]
    accepted = out["accepted"].to_numpy()
    kept = np.where(accepted, q ** (1 - b) * out["p_valid"].to_numpy() ** b, np.nan)
    np.testing.assert_allclose(out["score"].to_numpy()[accepted], kept[accepted], rtol=1e-12)
    assert (out["score"].to_numpy()[~accepted] < 0).all()  # demoted


def test_a_class_the_model_lacks_passes_through(kitti_val):
    frames = sorted(kitti_val.frames)[:300]
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["frame"].isin(frames)].reset_index(drop=True)
    det = det.assign(type=det["type"].astype(str).replace({"Cyclist": "Tram"}))
    cam = kitti_val.cameras["fpointnet"]
    with pytest.warns(ValidSklearnWarning, match=r"\d+ boxes of Tram pass through unchanged"):
        out = load_pretrained().rescore(det, {"rgb": cam}, kitti_val.image_sizes)
    assert len(out) == len(det) and (out["frame"].to_numpy() == det["frame"].to_numpy()).all()
    tram = (det["type"] == "Tram").to_numpy()
    assert tram.sum() > 0
    np.testing.assert_array_equal(out["score"].to_numpy()[tram], det["score"].to_numpy()[tram])
    assert out["p_valid"][tram].isna().all() and out["accepted"][tram].all()
    assert out["p_valid"][~tram].notna().all()
    with pytest.raises(ValueError, match=r"takes 1 camera\(s\) of any name; got 2"):
        load_pretrained().rescore(det, {"a": cam, "b": cam}, kitti_val.image_sizes)
    with pytest.raises(ValueError, match="ranks a detector's scores within its outputs"):
        FrameVerifier.from_saved(load_pretrained(), image_sizes=kitti_val.image_sizes)


def test_the_final_score_is_chosen_on_held_out_detectors(kitti_val):
    frames = sorted(kitti_val.frames)[::8][:450]
    lidars = {k: kitti_val.lidar[k] for k in ("pointgnn", "ted_s")}
    cameras = {"fpointnet": kitti_val.cameras["fpointnet"]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidSklearnWarning)
        model = fit_label_free(lidars, cameras, kitti_val.ground_truth, kitti_val.image_sizes,
                               frames, lidar_3d=True, scores="quantile", max_iter=20)  # fmt: skip
    v = model.verifier
    race = v.fusion_race_
    assert set(race["detector"]) == {"pointgnn", "ted_s"}
    races = {n: r.drop(columns="detector") for n, r in race.groupby("detector")}
    choice = race_choice_across(races, sigmas=UNSEEN_SIGMAS, tolerance=UNSEEN_TOLERANCE)
    choice = choice.set_index("class")["b"]
    assert v.fusion_b_["Car"] == (0.0 if np.isnan(choice["Car"]) else choice["Car"])
    assert model.features["scores"] == "quantile" and model.camera_names == ["camera"]
    with pytest.raises(ValueError, match="expected two or more"):
        fit_label_free({"pointgnn": lidars["pointgnn"]}, cameras, kitti_val.ground_truth,
                       kitti_val.image_sizes, frames)  # fmt: skip
    assert "lidar_range" in model.feature_names
    # without the LiDAR-side block: the paper's box, score and camera block only
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidSklearnWarning)
        plain = fit_label_free(lidars, cameras, kitti_val.ground_truth, kitti_val.image_sizes,
                               frames, lidar_3d=False, max_iter=20)  # fmt: skip
    assert plain.features["lidar_3d"] is False and plain.features["scores"] == "confirmed"
    assert not any(n.startswith("lidar_") and n.split("_", 1)[1] in
                   ("range", "h3d", "w3d", "l3d", "sin_ry", "cos_ry", "max_iou_other")
                   for n in plain.feature_names)  # fmt: skip
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["frame"].isin(frames) & (det["type"] == "Car")]  # the class it knows
    cam = cameras["fpointnet"]
    out = plain.rescore(det, {"front": cam[cam["frame"].isin(frames)]}, kitti_val.image_sizes)
    assert len(out) == len(det) and out["p_valid"].notna().all()


def test_verify_pretrained_on_the_command_line(tmp_path, capsys, shared):
    kitti = shared / "kitti"
    frames = tmp_path / "part.txt"
    half_b = read_frame_list(kitti / "splits" / "val_half_b.txt")
    frames.write_text("\n".join(half_b[:200]))
    lidar = ["--lidar", str(kitti / "lidar" / "pointrcnn_val.tar.gz"), "--frames", str(frames)]
    camera = ["--camera", f"front={kitti / 'camera' / 'yolo_2d.tar.gz'}"]
    out = tmp_path / "out"
    assert main(["verify", "--model", "pretrained:kitti", *lidar, *camera, "--out", str(out)]) == 0
    said = capsys.readouterr().out
    written = read_kitti_detections(out)
    given = read_kitti_detections(kitti / "lidar" / "pointrcnn_val.tar.gz", frames=frames)
    assert len(written) == len(given) and "final score per class: Car " in said
    assert main(["verify", "--model", "pretrained:nuscenes", *lidar, *camera, "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip
    assert "expected one of pretrained:kitti" in capsys.readouterr().err
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    assert "val half A only" in " ".join(capsys.readouterr().out.split())
    assert PRETRAINED["kitti"][1].startswith("KITTI val half A only")
    pd.testing.assert_index_equal(written.columns, given.columns)
