"""The experiment's mechanics through the ``valid-sklearn demo`` command, on a small
experiment (600 real val frames, every LiDAR, both cameras, the controls): every table
accounted for, counts against independent labels, tables a person reads."""

import numpy as np
import pandas as pd
import pytest

import valid_sklearn.datasets
from conftest import frames_subset
from valid_sklearn import kitti_evaluate, label_detections
from valid_sklearn.cli import main
from valid_sklearn.experiment import split_frames
from valid_sklearn.report._outcomes import OCCLUSION_LEVELS
from valid_sklearn.tables import known_frames

PAIRS = {
    ("PointRCNN", "Car"),
    ("PointRCNN", "Pedestrian"),
    ("PointRCNN", "Cyclist"),
    ("TED-S", "Car"),
}
KEYS = {"Point-GNN": "pointgnn", "PointRCNN": "pointrcnn", "TED-S": "ted_s"}


@pytest.fixture(scope="module")
def small(kitti_val):
    return frames_subset(kitti_val, sorted(kitti_val.frames)[::8][:400])


@pytest.fixture(scope="module")
def demo(small, tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(valid_sklearn.datasets, "load_kitti_val", lambda: small)
        argv = ["demo", "--out", str(out), "--controls", "--frame-views", "--no-progress"]
        argv += ["--lidars", "pointrcnn", "ted_s", "--jobs", "1"]  # 3 classes; the paper's tables
        assert main(argv) == 0
    return out, pd.read_csv(out / "splits.csv"), pd.read_csv(out / "summary.csv")


def _test_half(small, name):
    lidar = small.lidar[KEYS[name]]
    _, test = split_frames(known_frames(lidar), 0)
    held = lidar["frame"].isin(test).to_numpy()
    return lidar[held], label_detections(lidar[held], small.ground_truth), test


def test_every_lidar_class_and_method_is_reported(demo):
    _, rows, _ = demo
    assert set(zip(rows["lidar"], rows["class"])) == PAIRS
    for name in (
        "LiDAR only",
        "VaLID both cameras",
        "VaLID paper recipe both cameras",
        "CLOCs-style both cameras",
        "VaLID no camera",
        "LiDAR score cut, same TPs",
        "MatchVerifier both cameras",
        "VaLIDVerifier (MLP) both cameras",
        "VaLID both cameras, paper's features",
    ):
        got = rows[rows["setting"] == name]
        assert set(zip(got["lidar"], got["class"])) == PAIRS, name
    methods = rows["setting"].isin(
        ["VaLID both cameras", "VaLID paper recipe both cameras", "CLOCs-style both cameras"]
    )
    assert methods.sum() == 4 * 3 and (rows.loc[methods, "fit_s"] > 0).all()


def test_counts_match_independent_labels(demo, small):
    _, rows, _ = demo
    for name in ("PointRCNN", "TED-S"):
        det, y, _ = _test_half(small, name)
        base = rows[(rows["lidar"] == name) & (rows["setting"] == "LiDAR only")]
        assert base["tp"].sum() == (y == 1).sum()
        assert base["tp"].sum() + base["fp"].sum() == len(det)
    base = rows[rows["setting"] == "LiDAR only"].set_index(["lidar", "class"])
    valid = rows[rows["setting"] == "VaLID both cameras"].set_index(["lidar", "class"])
    # on 200 training frames the race keeps TED-S's ranking (nothing rejected) for want of
    # evidence; PointRCNN's classes it verifies
    assert (valid["fp"] <= base["fp"]).all() and (valid["tp_loss"] <= 0.05).all()
    assert (valid.loc["PointRCNN", "fp"] < base.loc["PointRCNN", "fp"]).all()
    assert (valid["fp_reduction"] == 1 - valid["fp"] / base["fp"]).all()
    # the TED-S rows are the package's evaluator on the test half, computed here apart
    det, _, test = _test_half(small, "TED-S")
    want = kitti_evaluate(det, small.ground_truth, frames=test, metrics=["3d"])
    got = base.loc[("TED-S", "Car"), ["ap3d_easy", "ap3d_moderate", "ap3d_hard"]]
    np.testing.assert_allclose(got.to_numpy(float), want["ap_r40"].to_numpy(), atol=1e-9)


def test_controls_are_reported_and_honest(demo):
    _, rows, _ = demo
    pg = rows[(rows["lidar"] == "PointRCNN") & (rows["class"] == "Car")].set_index("setting")
    cut = pg.loc["LiDAR score cut, same TPs"]
    assert cut["tp"] == pg.loc["VaLID both cameras", "tp"]
    assert cut["fp"] > pg.loc["VaLID both cameras", "fp"]
    assert pg.loc["VaLID both cameras, rescore only", "fp_reduction"] == 0


def test_the_final_score_each_fit_chose(demo):
    out, rows, _ = demo
    finals = pd.read_csv(out / "final_scores.csv").set_index(["lidar", "class", "setting"])
    valid = rows[rows["setting"] == "VaLID both cameras"].set_index(["lidar", "class"])
    for lidar, cls in PAIRS:
        b = float(finals.loc[(lidar, cls, "VaLID both cameras"), "b per split"])
        assert b == valid.loc[(lidar, cls), "final_b"] and 0 <= b <= 1
    # the paper's recipe keeps its product: no blend recorded
    assert rows.loc[rows["setting"] == "VaLID paper recipe both cameras", "final_b"].isna().all()


def test_tables_a_person_reads(demo, capsys):
    out, _, summary = demo
    for name in ("table1.csv", "methods.csv", "ted_s_tables.csv"):
        assert "nan" not in (out / name).read_text().lower(), name
        cells = pd.read_csv(out / name, dtype=str, keep_default_na=False)
        counts = [c for c in cells if c.startswith(("TP ", "FP ")) and "%" not in c]
        assert not cells[counts].apply(lambda c: c.str.contains(".", regex=False)).any().any()
    table = pd.read_csv(out / "table1.csv")
    assert {"lidar", "class", "setting", "TP easy", "FP hard", "AP moderate"} <= set(table)
    assert table["TP easy"].dtype.kind == "i"  # counts are whole numbers
    ted = pd.read_csv(out / "ted_s_tables.csv", keep_default_na=False)
    paper = ted.set_index(["source", "setting"]).loc[("paper", "TED-S (paper, Table II)")]
    assert paper["AP moderate"] == "87.98" and paper["TP easy"] == ""  # blank, not NaN
    methods = pd.read_csv(out / "methods.csv")
    assert set(methods["method"]) == {"LiDAR only", "VaLID", "VaLID paper recipe", "CLOCs-style"}
    own = methods[methods["method"] == "LiDAR only"]
    assert own["gain mod"].isna().all() and own["FP removed %"].isna().all()  # no +0.00
    assert methods.loc[methods["method"] == "VaLID", "gain mod"].notna().all()
    rows = table.set_index(["lidar", "class"]).index
    assert all(rows[i] == rows[i + 1] for i in range(0, len(rows) - 1, 2))  # before, after
    # tidy machine tables keep every digit; one split: summary says so
    assert (summary["n_splits"] == 1).all()
    gain = summary[(summary["measure"] == "gain_moderate") & (summary["setting"] == "LiDAR only")]
    assert (gain["mean"] == 0).all()


def test_figures_and_frame_views_written(demo, small):
    out, _, _ = demo
    for name in ("pr_curves.png", "confidence_bands.png", "fp_reduction.png"):
        assert (out / name).stat().st_size > 10_000
    views = sorted(out.glob("frame_*.png"))
    assert 1 <= len(views) <= 4 and all(v.stat().st_size > 10_000 for v in views)
    bands = pd.read_csv(out / "confidence_bands.csv")
    det, _, _ = _test_half(small, "TED-S")
    pg = bands[bands["detector"] == "TED-S"]
    assert pg[["tp", "fp"]].to_numpy().sum() == (det["type"] == "Car").sum()
    curves = pd.read_csv(out / "pr_curves.csv")
    assert np.allclose(curves.groupby(["lidar", "setting", "class", "difficulty"]).size(), 41)


def test_demo_refuses_a_non_empty_folder_and_unknown_settings(demo, capsys):
    out, _, _ = demo
    assert main(["demo", "--out", str(out)]) == 2
    assert "folder is not empty" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--settings", "lidar-only"])


def test_where_the_camera_helps(demo, small):
    """AP by distance band and occlusion level for every setting, and the gains table."""
    out, rows, _ = demo
    strata = pd.read_csv(out / "strata.csv")
    assert set(strata["by"]) == {"distance", "occlusion"}
    assert set(strata["setting"]) == set(rows["setting"])
    # the bands of every setting add up to its whole: one band each ground truth
    base = strata[(strata["setting"] == "LiDAR only") & (strata["by"] == "distance")]
    det, _, test = _test_half(small, "TED-S")
    want = kitti_evaluate(det, small.ground_truth, frames=test, metrics=["3d"])
    got = base[base["lidar"] == "TED-S"].groupby("difficulty")["tp"].sum()
    assert got.to_dict() == want.set_index("difficulty")["tp"].to_dict()
    gains = pd.read_csv(out / "distance_gains.csv")
    assert {"n_gt", "LiDAR only AP", "VaLID gain", "CLOCs-style gain"} <= set(gains)
    assert set(gains["stratum"]) == {"0-20 m", "20-40 m", "40+ m"}
    assert (out / "ap_by_distance.png").stat().st_size > 10_000
    occlusion = pd.read_csv(out / "occlusion_gains.csv")
    assert set(occlusion["stratum"]) <= set(OCCLUSION_LEVELS.values())  # KITTI's levels, named
    assert occlusion.loc[occlusion["n_gt"] == 0, "LiDAR only AP"].isna().all()  # no labels
