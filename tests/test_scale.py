"""Dask: the same numbers as in memory, on a LocalCluster; chunked evaluation; lean import."""

import subprocess
import sys

import dask.dataframe as dd  # noqa: E402  (the [dev] extra installs Dask)
import distributed  # noqa: E402
import numpy as np
import pandas as pd
import pytest

from valid_sklearn import KittiAPScorer, kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.experiment import split_frames
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.scale import by_frame, kitti_evaluate_dask, rescore_detections_dask

# from_pandas tables and estimators holding camera tables make graphs of a few MB here:
# distributed's advice about loading data with Dask is right for fleets, not for these tests
pytestmark = pytest.mark.filterwarnings("ignore:Sending large graph:UserWarning")


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        memory_limit="3GiB",
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": ":0"},
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def _same_results(a: pd.DataFrame, b: pd.DataFrame) -> None:
    key = ["class", "metric", "difficulty"]
    a, b = a.sort_values(key).reset_index(drop=True), b.sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(
        a[key + ["n_gt", "tp", "fp", "fn"]], b[key + ["n_gt", "tp", "fp", "fn"]]
    )
    exact = (a["metric"] != "aos").to_numpy()
    pa, pb = np.stack(a["precision"]), np.stack(b["precision"])
    np.testing.assert_array_equal(pa[exact], pb[exact])  # integer counts: the last digit
    np.testing.assert_allclose(pa[~exact], pb[~exact], rtol=0, atol=1e-12)  # float sums
    np.testing.assert_array_equal(a.loc[exact, "ap_r40"], b.loc[exact, "ap_r40"])


@pytest.mark.parametrize("lidar", ["pointgnn", "pointrcnn"])
def test_dask_evaluation_equals_in_memory(client, kitti_val, lidar):
    det = dd.from_pandas(kitti_val.lidar[lidar], npartitions=7)
    gt = dd.from_pandas(kitti_val.ground_truth, npartitions=3)
    got = kitti_evaluate_dask(det, gt, npartitions=6)
    want = kitti_evaluate(kitti_val.lidar[lidar], kitti_val.ground_truth)
    assert len(want) == (12 if lidar == "pointgnn" else 36)
    _same_results(got, want)


def test_chunked_evaluation_equals_one_piece(kitti_val):
    det, gt = kitti_val.lidar["pointrcnn"], kitti_val.ground_truth
    _same_results(kitti_evaluate(det, gt, max_boxes=4000), kitti_evaluate(det, gt, max_boxes=None))


def test_one_huge_frame_in_blocks_equals_one_piece(kitti_val):
    # 200 real frames made one: 2.6 million box pairs, formed 20,000 at a time
    frames = kitti_val.frames[:200]
    det, gt = kitti_val.lidar["pointrcnn"], kitti_val.ground_truth
    det = det[det["frame"].isin(frames)].assign(frame="000000")
    gt = gt[gt["frame"].isin(frames)].assign(frame="000000")
    assert len(det) * len(gt) > 2_500_000
    blocks = kitti_evaluate(det, gt, max_boxes=20_000)
    _same_results(blocks, kitti_evaluate(det, gt, max_boxes=None))
    assert blocks["tp"].sum() > 0


def test_dask_evaluation_frames_and_errors(client, kitti_val):
    frames = kitti_val.frames[:500]
    det = kitti_val.lidar["pointgnn"]
    _same_results(
        kitti_evaluate_dask(det, kitti_val.ground_truth, frames=frames, npartitions=3),
        kitti_evaluate(det, kitti_val.ground_truth, frames=frames),
    )
    from valid_sklearn.tables import KittiFormatError

    with pytest.raises(KittiFormatError, match="frame 999999 .* has no ground truth"):
        kitti_evaluate_dask(det, kitti_val.ground_truth, frames=["999999"])
    with pytest.raises(KittiFormatError, match="missing column"):
        kitti_evaluate_dask(det, kitti_val.ground_truth.drop(columns="occluded"))


def test_dask_verification_equals_in_memory(client, kitti_val):
    lidar = kitti_val.lidar["pointrcnn"]
    train, _ = split_frames(kitti_val.frames, seed=0)
    part = lidar[lidar["frame"].isin(train[:400])]
    lidar = lidar[lidar["frame"].isin(kitti_val.frames[:1200])]  # verified on Dask and here
    pipe = make_valid_pipeline(
        kitti_val.cameras,
        kitti_val.image_sizes,
        lidar_3d=True,
        ground_truth=kitti_val.ground_truth,
        max_iter=30,
        random_state=0,
    ).fit(part, label_detections(part, kitti_val.ground_truth))
    want = rescore_detections(pipe, lidar, drop_rejected=False)
    got = rescore_detections_dask(pipe, dd.from_pandas(lidar, npartitions=8), drop_rejected=False)
    got = got.compute().sort_index()
    assert list(got.columns) == list(want.columns) and got.index.equals(want.index)
    pd.testing.assert_frame_equal(got, want.astype({"frame": object}), check_dtype=False)
    kept = rescore_detections_dask(pipe, lidar, drop_rejected=True).compute().sort_index()
    assert kept.index.equals(want.index[want["accepted"].to_numpy()])
    # the default (rejected boxes demoted) drops nothing, as in memory
    every = rescore_detections_dask(pipe, lidar).compute().sort_index()
    assert (
        every.index.equals(want.index) and (every["score"] < 0).sum() == (~want["accepted"]).sum()
    )
    # fleet-size cameras: each partition joined with the camera rows of its own frames
    cams = {k: dd.from_pandas(v, npartitions=5) for k, v in kitti_val.cameras.items()}
    joined = rescore_detections_dask(
        pipe, dd.from_pandas(lidar, npartitions=8), drop_rejected=False, cameras=cams
    )
    got = joined.compute().sort_index()
    pd.testing.assert_frame_equal(got, want.astype({"frame": object}), check_dtype=False)
    # cameras are matched by name: the same tables given in the other order give the same
    swapped = dict(reversed(list(cams.items())))
    again = rescore_detections_dask(pipe, lidar, drop_rejected=False, cameras=swapped)
    pd.testing.assert_frame_equal(again.compute().sort_index(), got)
    with pytest.raises(ValueError, match=r"cameras: got \['other'\]; expected the cameras"):
        rescore_detections_dask(pipe, lidar, cameras={"other": cams["yolo"]})


def test_every_frame_in_one_partition(kitti_val):
    parts = by_frame(dd.from_pandas(kitti_val.lidar["pointrcnn"], npartitions=5), 4)
    frames = [set(p.compute()["frame"]) for p in parts.to_delayed()]
    assert sum(map(len, frames)) == 3769 and len(set().union(*frames)) == 3769


def test_grid_search_on_a_cluster_matches_one_process(client, kitti_val):
    import joblib
    from dask.sizeof import sizeof
    from sklearn.model_selection import GridSearchCV, GroupKFold

    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    part = lidar[lidar["frame"].isin(kitti_val.frames[:500])]
    y = label_detections(part, gt)
    scorer = KittiAPScorer(gt)
    # the scorer reports its ground truth, so joblib's Dask backend scatters it once
    assert sizeof(scorer) > gt.memory_usage(deep=True).sum() > 1e6
    pipe = make_valid_pipeline(
        {"yolo": kitti_val.cameras["yolo"]},
        kitti_val.image_sizes,
        max_iter=15,
        ground_truth=gt,
        metrics=("3d",),  # the race on 3D alone: the search, not the guard, is tested here
        random_state=0,
    )
    grid = {"verifier__learning_rate": [0.05, 0.3], "features__iou_threshold": [0.5, 0.7]}
    groups = part["frame"].astype(str)

    def search(n_jobs):
        s = GridSearchCV(pipe, grid, scoring=scorer, cv=GroupKFold(2), n_jobs=n_jobs)
        return s.fit(part, y, groups=groups)

    local = search(1)
    with joblib.parallel_config(backend="dask"):
        remote = search(-1)
    assert remote.best_params_ == local.best_params_
    np.testing.assert_allclose(
        remote.cv_results_["mean_test_score"], local.cv_results_["mean_test_score"], atol=1e-9
    )


def test_import_and_evaluate_stay_lean():
    code = (
        "import sys, valid_sklearn, valid_sklearn.cli;"
        "valid_sklearn.cli.build_parser();"
        "from valid_sklearn import kitti_evaluate;"
        "from valid_sklearn.io import read_kitti_labels;"
        "print(sorted(m for m in ('torch', 'skorch', 'sklearn', 'dask') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    code = "import sys, valid_sklearn; valid_sklearn.VaLIDVerifier; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"  # the verifier loads torch when it is first used


def test_cli_scheduler(tmp_path, capsys, kitti_val):
    from conftest import KITTI
    from valid_sklearn.cli import main

    argv = ["evaluate", "--gt", str(KITTI / "label_2.tar.gz")]
    argv += ["--det", str(KITTI / "lidar" / "pointgnn_val.tar.gz")]
    argv += ["--frames", str(KITTI / "splits" / "val.txt"), "--classes", "Car"]
    assert main([*argv, "--output", str(tmp_path / "a.csv")]) == 0
    assert main([*argv, "--output", str(tmp_path / "b.csv"), "--scheduler", "local:2"]) == 0
    a, b = pd.read_csv(tmp_path / "a.csv"), pd.read_csv(tmp_path / "b.csv")
    pd.testing.assert_frame_equal(a, b, check_exact=False, atol=1e-9)
    capsys.readouterr()
    assert main([*argv, "--scheduler", "local:x"]) == 2
    assert "expected local:N" in capsys.readouterr().err


def test_chunked_verification_equals_one_piece(kitti_val):
    lidar = kitti_val.lidar["pointrcnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:300])]
    pipe = make_valid_pipeline(
        kitti_val.cameras,
        kitti_val.image_sizes,
        lidar_3d=True,
        ground_truth=kitti_val.ground_truth,
        max_iter=20,
        random_state=0,
    ).fit(part, label_detections(part, kitti_val.ground_truth))
    whole = rescore_detections(pipe, lidar, drop_rejected=False, max_boxes=None)
    chunked = rescore_detections(pipe, lidar, drop_rejected=False, max_boxes=3000)
    pd.testing.assert_frame_equal(whole, chunked)  # whole frames: the crowding feature agrees


def test_verify_on_dask_writes_the_same_bytes_as_in_memory(tmp_path, shared, val_frames):
    from conftest import KITTI
    from valid_sklearn.cli import main

    lidar = str(KITTI / "lidar" / "pointgnn_val.tar.gz")
    camera = f"rgb={KITTI / 'camera' / 'fpointnet_rgb_val.txt.gz'}"
    frames = tmp_path / "frames.txt"
    frames.write_text("\n".join(val_frames[:300]) + "\n")
    common = ["--lidar", lidar, "--camera", camera, "--frames", str(frames)]
    fit = ["fit", *common, "--gt", str(KITTI / "label_2.tar.gz"), "--verifier", "mlp"]
    assert main([*fit, "--epochs", "3", "--model", str(tmp_path / "m.skops")]) == 0
    verify = ["verify", "--model", str(tmp_path / "m.skops"), *common]
    assert main([*verify, "--out", str(tmp_path / "memory")]) == 0
    assert main([*verify, "--out", str(tmp_path / "dask"), "--scheduler", "local:1"]) == 0
    for f in sorted((tmp_path / "memory").iterdir()):  # the MLP's scores too, byte for byte
        assert f.read_bytes() == (tmp_path / "dask" / f.name).read_bytes(), f.name
