"""The final score chosen per class by KITTI AP on out-of-fold frames (``b='auto'``)."""

import warnings

import numpy as np
import pandas as pd
import pytest

from valid_sklearn import kitti_evaluate, label_detections, rescore_detections
from valid_sklearn.fusion import (
    BLEND_GRID,
    choose_blends,
    fuse_scores,
    race_blends,
    race_choice,
)
from valid_sklearn.metrics import kitti_evaluate_scorings
from valid_sklearn.metrics._matching import resampled_ap
from valid_sklearn.metrics.stages import evaluate_tables
from valid_sklearn.persistence import SavedModel
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.tables import ValidSklearnWarning


@pytest.fixture(scope="module")
def small(kitti_val):
    """PointRCNN's three classes on 600 val frames, with the Frustum-PointNets camera."""
    frames = sorted(kitti_val.frames)[::6][:600]
    det = kitti_val.lidar["pointrcnn"]
    det = det[det["frame"].isin(frames)].reset_index(drop=True)
    return det, label_detections(det, kitti_val.ground_truth)


@pytest.fixture(scope="module")
def fitted(kitti_val, small):
    det, y = small
    pipe = make_valid_pipeline(
        {"fpointnet": kitti_val.cameras["fpointnet"]},
        kitti_val.image_sizes,
        ground_truth=kitti_val.ground_truth,
        max_iter=30,
        random_state=0,
    )
    return pipe.fit(det, y)


def test_scorings_equal_one_evaluation_each(kitti_val):
    det, gt = kitti_val.lidar["pointrcnn"], kitti_val.ground_truth
    frames = sorted(kitti_val.frames)[:900]
    rng = np.random.default_rng(0)
    scorings = [det["score"].to_numpy(), rng.random(len(det)), np.zeros(len(det))]
    for max_boxes in (500_000, 2_000):  # pairs formed once; frame chunks one scoring at a time
        many = kitti_evaluate_scorings(
            det, gt, scorings, frames=frames, metrics=["3d", "2d", "aos"], max_boxes=max_boxes
        )
        for s, got in zip(scorings, many):
            want = kitti_evaluate(
                det.assign(score=s), gt, frames=frames, metrics=["3d", "2d", "aos"]
            )
            pd.testing.assert_frame_equal(
                got.drop(columns="precision"), want.drop(columns="precision")
            )
            # AOS similarity sums may differ in the last bits between chunkings
            np.testing.assert_allclose(
                np.stack(got["precision"]), np.stack(want["precision"]), rtol=0, atol=1e-12
            )
    with pytest.raises(ValueError, match=r"scorings\[1\]: expected .* finite scores"):
        kitti_evaluate_scorings(det, gt, [scorings[0], np.full(len(det), np.nan)])


def test_per_frame_counts_add_up_and_resample(kitti_val):
    det, gt = kitti_val.lidar["pointrcnn"], kitti_val.ground_truth
    frames = sorted(kitti_val.frames)[:900]
    for max_boxes in (500_000, 2_000):
        ((table, counts),) = evaluate_tables(
            det, gt, frames, None, ["3d", "bev", "2d", "aos"], False, max_boxes, by_frame=True
        )
        assert len(counts) == 36  # 3 classes x 4 metrics x 3 difficulties
        for (cls, metric, difficulty), c in counts.items():
            row = table[
                (table["class"] == cls)
                & (table["metric"] == metric)
                & (table["difficulty"] == difficulty)
            ].iloc[0]
            assert c["tp"].shape == (c["n_thresholds"] + 1, len(frames))
            assert c["tp"][-1].sum() == row["tp"] and c["fp"][-1].sum() == row["fp"]
            # weights of ones give the evaluation's AP (AOS's from the similarity sums); a
            # frame weighted twice counts twice
            assert ("sim" in c) == (metric == "aos")
            assert resampled_ap(c, np.ones(len(frames)))[0] == pytest.approx(
                row["ap_r40"], abs=1e-9
            )
    twice = frames + [f"9{f[1:]}" for f in frames[:50]]  # frames 0-49 again, renamed
    copy = det[det["frame"].isin(frames[:50])].assign(frame=lambda t: "9" + t["frame"].str[1:])
    gt_copy = gt[gt["frame"].isin(frames[:50])].assign(frame=lambda t: "9" + t["frame"].str[1:])
    dup = pd.concat([det.assign(frame=det["frame"].astype(str)), copy])
    gt_dup = pd.concat([gt.assign(frame=gt["frame"].astype(str)), gt_copy])
    ((_, counts),) = evaluate_tables(det, gt, frames, ["Car"], ["3d"], False, None, by_frame=True)
    ((table, _),) = evaluate_tables(
        dup, gt_dup, twice, ["Car"], ["3d"], False, None, by_frame=True
    )
    weights = np.r_[np.full(50, 2.0), np.ones(len(frames) - 50)]
    # the doubled table's own thresholds differ a little: the same counts, not the same AP
    c = counts[("Car", "3d", "moderate")]
    doubled = table.set_index("difficulty").loc["moderate"]
    assert (weights @ c["tp"][-1]) == doubled["tp"] and (weights @ c["fp"][-1]) == doubled["fp"]


def test_every_candidate_is_monotone_in_p_and_in_the_score():
    rng = np.random.default_rng(3)
    s = rng.uniform(0, 200, 2000)  # Point-GNN's unnormalised scores
    p = rng.uniform(size=2000)
    accepted = p >= 0.2
    for b in BLEND_GRID:
        fused = fuse_scores(s, p, accepted, "blend", rejected="demote", b=b)
        up_p = fuse_scores(s, p + 0.01 * (1 - p), accepted, "blend", rejected="demote", b=b)
        up_s = fuse_scores(s * 1.01, p, accepted, "blend", rejected="demote", b=b)
        assert (up_p >= fused).all() and (up_s >= fused).all()
        assert fused[~accepted].max() < fused[accepted].min()  # demoted below every kept box
    with pytest.raises(ValueError, match="row 0 has score -1.0"):
        fuse_scores(np.array([-1.0]), np.array([0.5]), fusion="blend")


def test_the_criterion_is_kitti_ap_of_the_out_of_fold_rescored_boxes(kitti_val, small, fitted):
    """Every metric raced (the default guards all four) is the evaluator's AP of the
    out-of-fold rescored boxes, with the thresholds and image weight each class raced with."""
    det, _ = small
    v = fitted.named_steps["verifier"]
    race = v.fusion_race_
    metrics = ["2d", "bev", "3d", "aos"]
    assert sorted(race["class"].unique()) == ["Car", "Cyclist", "Pedestrian"]
    assert sorted(race["b"].unique()) == list(BLEND_GRID)
    assert sorted(race["metric"].unique()) == sorted(metrics)
    assert (race["weight_2d"] == v.weight_2d_).all()
    classes = det["type"].astype(str).to_numpy()
    thresholds = race.groupby("class")["threshold"].first()
    accepted = v.oof_proba_ >= thresholds.reindex(classes).to_numpy()
    frames = sorted(det["frame"].astype(str).unique())
    keys = ["class", "metric", "difficulty"]
    lidar = kitti_evaluate(det, kitti_val.ground_truth, frames=frames, metrics=metrics)
    lidar = lidar.set_index(keys)["ap_r40"]
    for b in (0.0, 0.3, 1.0):
        fused = fuse_scores(
            det["score"].to_numpy(), v.oof_proba_, accepted, "blend", rejected="demote", b=b
        )
        want = kitti_evaluate(
            det.assign(score=fused), kitti_val.ground_truth, frames=frames, metrics=metrics
        ).set_index(keys)["ap_r40"]
        got = race[race["b"] == b].set_index(keys)
        np.testing.assert_allclose(got["ap"], want.loc[got.index], atol=1e-12)
        np.testing.assert_allclose(got["lidar_ap"], lidar.loc[got.index], atol=1e-12)
    assert (race["gain_se"] > 0).all()  # resampled frames move every candidate's gain
    # the choice is the race's, and the rescored table follows it
    choice = race_choice(race).set_index("class")["b"]
    for cls in ("Car", "Cyclist", "Pedestrian"):
        lidar_kept = np.isnan(choice[cls])
        assert v.fusion_b_[cls] == (0.0 if lidar_kept else choice[cls])
        assert (v.class_thresholds_[cls] == 0.0) == lidar_kept or thresholds[cls] == 0.0
    r = rescore_detections(fitted, det)
    for cls in ("Car", "Pedestrian"):
        own = (r["type"] == cls).to_numpy()
        want = fuse_scores(
            r["score_lidar"].to_numpy()[own],
            r["p_valid"].to_numpy()[own],
            r["accepted"].to_numpy()[own],
            "blend",
            rejected="demote",
            b=v.fusion_b_[cls],
        )
        np.testing.assert_array_equal(r["score"].to_numpy()[own], want)


def test_each_fit_races_on_the_frames_it_is_given(kitti_val, small):
    """Ground truth of other frames is there, but only the fitted frames' labels count."""
    det, y = small
    half = det["frame"].isin(sorted(det["frame"].astype(str).unique())[:300]).to_numpy()
    pipe = make_valid_pipeline(
        {}, kitti_val.image_sizes, ground_truth=kitti_val.ground_truth, max_iter=20
    )
    pipe.fit(det[half], y[half])
    race = pipe.named_steps["verifier"].fusion_race_
    frames = sorted(det.loc[half, "frame"].astype(str).unique())
    want = kitti_evaluate(det[half], kitti_val.ground_truth, frames=frames, metrics=["3d"])
    want = want.set_index(["class", "difficulty"])["ap_r40"]
    got = race[(race["b"] == 0.0) & (race["metric"] == "3d")]
    got = got.set_index(["class", "difficulty"])["lidar_ap"]
    np.testing.assert_allclose(got, want.loc[got.index], atol=1e-12)
    gt = kitti_val.ground_truth.astype({"frame": str})  # a plain column knows its rows only
    with pytest.raises(ValueError, match=r"ground_truth: no labels for frame \d{6} \(300 of"):
        race_blends(det, np.ones(len(det)), np.ones(len(det), bool), gt[~gt["frame"].isin(frames)])


def test_a_dropping_rule_is_raced_on_the_boxes_it_keeps(kitti_val, small):
    det, y = small
    gt = kitti_val.ground_truth
    p = np.where(y == 1, 0.9, 0.3)
    accepted = det["score"].to_numpy() > 0.3
    race = race_blends(det, p, accepted, gt, grid=(0.5,), rejected="drop", n_resamples=20)
    kept = det[accepted].assign(score=(det["score"] * p)[accepted] ** 0.5)
    frames = sorted(det["frame"].astype(str).unique())
    want = kitti_evaluate(kept, gt, frames=frames, metrics=["3d"])
    got = race.set_index(["class", "difficulty"])["ap"]
    np.testing.assert_allclose(
        got, want.set_index(["class", "difficulty"])["ap_r40"].loc[got.index], atol=1e-12
    )


def test_choose_blends_discounts_noise_and_keeps_the_lidar_ranking_when_all_harm():
    def race(gains, ses):
        rows = [
            {"class": "Car", "b": b, "difficulty": d, "gain": g, "gain_se": s}
            for b, per_b, se_b in zip((0.0, 0.5, 1.0), gains, ses)
            for d, g, s in zip(("easy", "moderate", "hard"), per_b, se_b)
        ]
        return pd.DataFrame(rows)

    calm = [[0.0] * 3, [0.5, 1.0, 1.0], [0.4, 2.0, 2.0]]
    assert choose_blends(race(calm, [[0.0] * 3, [0.1] * 3, [0.1] * 3])) == {"Car": 1.0}
    # p alone gains most, with a noisy Easy gain: no loss there, so the harm admission takes
    # it; the strict one (0.5.0) refuses it for want of a proof that Easy gains
    noisy = race(calm, [[0.0] * 3, [0.1] * 3, [0.6, 0.1, 0.1]])
    assert choose_blends(noisy) == {"Car": 1.0}
    assert choose_blends(noisy, admission="strict") == {"Car": 0.5}
    harm = [[-0.5, 0.0, 0.0], [-0.5, 1.0, 1.0], [-1.0, 2.0, 2.0]]
    assert choose_blends(race(harm, [[0.0] * 3] * 3)) == {"Car": 0.0}
    # a small loss the frames show (its upper bound below a tenth of the gain) refuses ...
    shown = [[0.0] * 3, [-0.08, 0.5, 1.0], [0.0] * 3]
    assert choose_blends(race(shown, [[0.0] * 3, [0.01, 0.1, 0.1], [0.0] * 3])) == {"Car": 0.0}
    # ... and the same loss within its noise does not; nor does one a large gain dwarfs
    noise = [[0.0] * 3, [0.05, 0.1, 0.1], [0.0] * 3]
    assert choose_blends(race(shown, noise)) == {"Car": 0.5}
    trade = [[0.0] * 3, [-0.4, 8.0, 9.0], [0.0] * 3]
    assert choose_blends(race(trade, [[0.0] * 3, [0.05, 0.5, 0.5], [0.0] * 3])) == {"Car": 0.5}
    assert choose_blends(race(trade, [[0.0] * 3] * 3), admission="strict") == {"Car": 0.0}
    tie = [[0.0] * 3, [1.0] * 3, [1.0] * 3]
    assert choose_blends(race(tie, [[0.0] * 3] * 3)) == {"Car": 0.5}  # the smaller b


def test_without_ground_truth_the_safe_default_and_a_warning(kitti_val, small):
    det, y = small
    cams = {"fpointnet": kitti_val.cameras["fpointnet"]}
    pipe = make_valid_pipeline(cams, kitti_val.image_sizes, max_iter=20, random_state=0)
    with pytest.warns(ValidSklearnWarning, match=r"no ground_truth, so .* score \* p\*\*0.25"):
        pipe.fit(det, y)
    v = pipe.named_steps["verifier"]
    assert (
        v.fusion_ == "power" and v.fusion_gamma_ == {"": 0.25} and not hasattr(v, "fusion_race_")
    )
    power = make_valid_pipeline(
        cams, kitti_val.image_sizes, max_iter=20, random_state=0, fusion="power"
    ).fit(det, y)
    np.testing.assert_array_equal(
        rescore_detections(pipe, det)["score"], rescore_detections(power, det)["score"]
    )
    # a bare feature matrix has no table to race on: the same default, silently
    X = pipe.named_steps["features"].transform(det)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bare = type(v)(max_iter=20, random_state=0).fit(X, y)
    assert bare.fusion_ == "power"


def test_the_choice_round_trips_and_is_checked_in_model_files(tmp_path, fitted):
    v = fitted.named_steps["verifier"]
    model = SavedModel.from_pipeline(fitted)
    path = tmp_path / "m.skops"
    model.save(path)
    loaded = SavedModel.load(path)
    assert loaded.verifier.fusion_ == "blend" and loaded.verifier.fusion_b_ == v.fusion_b_
    assert loaded.verifier.get_params()["ground_truth"] is None  # not stored
    assert loaded.fusion.startswith("Car ")
    image = {
        (0.0, 0.0): "",
        (0.5, 0.0): "; p = p_3d**0.5 * p_2d**0.5",
        (0.0, 0.5): "; p = max(p_3d, 0.5 * p_2d)",
        (0.0, 0.85): "; p = max(p_3d, 0.85 * p_2d)",
    }
    assert loaded.fusion.endswith("; rejected demoted" + image[v.weight_2d_, v.floor_2d_])
    rng = np.random.default_rng(0)
    s, p = rng.uniform(size=50), rng.uniform(size=50)
    names = np.array(["Car", "Pedestrian", "Cyclist", "Van", "Car"] * 10)
    np.testing.assert_array_equal(loaded.verifier.fuse(s, p, names), v.fuse(s, p, names))
    payload = model._payload()
    for field, value, match in (
        ("fusion_b_", {"": 0.2, "Car": 1.5}, r"'fusion_b_'\['Car'\]: got 1.5"),
        ("fusion_b_", {"Car": 0.5}, "expected an entry for ''"),
        ("fusion_", "sum", "'fusion_': got 'sum'"),
    ):
        bad = {**payload["verifier"], "fitted": {**payload["verifier"]["fitted"], field: value}}
        with pytest.raises(ValueError, match=match):
            type(v)._from_arrays(bad, "m.skops: verifier")
