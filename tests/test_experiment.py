"""The VaLID experiment on the real data, through the ``valid-sklearn demo`` command."""

import pandas as pd
import pytest

from valid_sklearn.cli import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--no-progress"]) == 0
    counts = pd.read_csv(out / "tp_fp_counts.csv", index_col="setting")
    ap = pd.read_csv(out / "ap_table.csv", header=[0, 1, 2], index_col=0)
    return out, counts, ap


def test_cascade_rcnn_removes_half_the_false_positives(demo):
    _, counts, _ = demo
    base = counts.loc["LiDAR only"]
    assert (base["tp"], base["fp"]) == (5075, 3073)  # test half, labels at 3D IoU >= 0.7
    for setting in ("VaLID Cascade R-CNN", "VaLID both cameras"):
        row = counts.loc[setting]
        assert row["fp_reduction"] >= 0.50, setting
        assert row["tp_loss"] <= 0.015, setting
        assert row["fp"] == pytest.approx(base["fp"] * (1 - row["fp_reduction"]))  # consistent
    assert counts.loc["VaLID Frustum-PointNets", "fp_reduction"] > 0.2


def test_fusion_lifts_3d_ap_and_controls_are_reported(demo):
    _, counts, ap = demo
    mod = ap[("3d", "moderate", "R40")]
    for setting in ("VaLID Frustum-PointNets", "VaLID Cascade R-CNN", "VaLID both cameras"):
        assert mod[setting] > mod["LiDAR only"], setting
        assert counts.loc[setting, "ap3d_gain"] == pytest.approx(mod[setting] - mod["LiDAR only"])
    # honest controls: a camera-free verifier and a score cut at equal TPs do less
    assert (
        counts.loc["VaLID no camera", "fp_reduction"]
        < counts.loc["VaLID both cameras", "fp_reduction"]
    )
    cut = counts.loc["LiDAR score cut, same TPs"]
    assert cut["tp"] == counts.loc["VaLID both cameras", "tp"]
    assert cut["fp"] > counts.loc["VaLID both cameras", "fp"]
    assert counts.loc["VaLID both cameras, rescore only", "fp_reduction"] == 0


def test_devkit_counts_per_difficulty(demo):
    out, _, _ = demo
    table = pd.read_csv(out / "tp_fp_by_difficulty.csv", index_col=[0, 1])
    base = table.loc["LiDAR only"]
    assert (base["tp"] + base["fn"] <= base["n_gt"]).all()
    both = table.loc["VaLID both cameras"]
    # the evaluation's own false positives fall too, at every difficulty
    assert (both["fp_reduction"] > 0.3).all() and (both["tp_loss"] < 0.01).all()
    assert (both["n_gt"] == base["n_gt"]).all()


def test_figures_written(demo):
    out, _, _ = demo
    for name in (
        "pr_curves.png",
        "confidence_bands.png",
        "fp_reduction.png",
        "confidence_bands.csv",
    ):
        assert (out / name).stat().st_size > 10_000 or name.endswith(".csv")
    bands = pd.read_csv(out / "confidence_bands.csv")
    assert bands.groupby("detector")[["tp", "fp"]].sum().loc["Point-GNN (LiDAR)"].sum() == 8148
