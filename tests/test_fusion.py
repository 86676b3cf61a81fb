"""Fusion rules and rejection modes: exact on small cases, no harm on the real TED-S data."""

import numpy as np
import pytest

from valid_sklearn import kitti_evaluate, label_detections
from valid_sklearn.experiment import split_frames
from valid_sklearn.fusion import choose_gamma, fuse_scores, label_ap
from valid_sklearn.tables import known_frames


def test_rules_on_a_small_case():
    s, p = np.array([0.9, 0.8, 0.3, 0.0]), np.array([0.25, 1.0, 0.04, 0.5])
    np.testing.assert_allclose(fuse_scores(s, p), s * p)
    np.testing.assert_allclose(fuse_scores(s, p, fusion="power", gamma=0.0), s)
    np.testing.assert_allclose(fuse_scores(s, p, fusion="power", gamma=1.0), s * p)
    np.testing.assert_allclose(fuse_scores(s, p, fusion="lidar"), s)
    accepted = np.array([True, True, False, False])
    demoted = fuse_scores(s, p, accepted, fusion="lidar", rejected="demote")
    # accepted boxes keep their scores, rejected ones fall below all of them, order kept
    np.testing.assert_allclose(demoted[:2], s[:2])
    assert demoted[2:].max() < 0 <= demoted[:2].min() and demoted[2] > demoted[3]
    np.testing.assert_allclose(demoted[2:], s[2:] / (1 + s[2:]) - 1)


def test_demotion_keeps_order_among_rejected_and_refuses_negative_scores():
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 200, 1000)  # Point-GNN's unnormalised range
    p = rng.uniform(size=1000)
    accepted = p >= 0.3
    fused = fuse_scores(s, p, accepted, "power", 0.5, "demote")
    raw = s * p**0.5
    out = ~accepted
    assert (np.argsort(fused[out], kind="stable") == np.argsort(raw[out], kind="stable")).all()
    assert fused[out].max() < fused[accepted].min()
    with pytest.raises(ValueError, match="row 1 has score -0.5"):
        fuse_scores(
            np.array([1.0, -0.5]), np.array([0.9, 0.1]), np.array([True, False]), rejected="demote"
        )
    with pytest.raises(ValueError, match="fusion must be one of"):
        fuse_scores(s, p, fusion="sum")


def test_label_ap_matches_scikit_learn():
    from sklearn.metrics import average_precision_score

    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 500)
    score = rng.normal(size=500) + y  # no ties: both definitions agree exactly
    assert label_ap(y, score) == pytest.approx(average_precision_score(y, score), abs=1e-12)
    assert label_ap(np.zeros(3), np.arange(3.0)) == 0.0


def test_choose_gamma_never_picks_one_that_lowers_the_lidar_ranking():
    # the LiDAR score ranks perfectly; p is noise: any gamma > 0 can only do harm
    rng = np.random.default_rng(2)
    y = np.r_[np.ones(50), np.zeros(50)].astype(int)
    score = np.r_[np.linspace(1, 0.6, 50), np.linspace(0.5, 0.1, 50)]
    p = rng.uniform(size=100)
    assert choose_gamma(score, p, y, np.ones(100, bool)) == {"": 0.0}
    # p ranks perfectly, the score does not: the largest gamma wins
    score = rng.uniform(size=100)
    p = np.r_[np.full(50, 0.99), np.full(50, 0.01)]
    assert choose_gamma(score, p, y, np.ones(100, bool), classes=np.full(100, "Car")) == {
        "Car": 1.0
    }


def test_demoting_rejected_true_positives_keeps_the_recall_tail(kitti_val):
    """On TED-S (the paper's detector), dropping boxes at the recall tail costs Hard AP;
    demoting the same boxes below every kept one costs nothing at any difficulty."""
    lidar, gt = kitti_val.lidar["ted_s"], kitti_val.ground_truth
    test = split_frames(known_frames(lidar), seed=1)[1]
    det = lidar[lidar["frame"].isin(test)]
    y = label_detections(det, gt)
    score = det["score"].to_numpy()
    # reject the lowest-scored 20% of the true positives and every false positive below them
    cut = np.quantile(score[y == 1], 0.2)
    accepted = score >= cut

    def ap(scores, keep):
        res = kitti_evaluate(
            det[keep].assign(score=scores[keep]),
            gt,
            frames=test,
            metrics=["3d"],
            progress=False,
        )
        return res.set_index("difficulty")["ap_r40"]

    base = ap(score, np.ones(len(det), bool))
    dropped = ap(score, accepted)
    demoted = ap(
        fuse_scores(score, np.ones(len(det)), accepted, "lidar", rejected="demote"),
        np.ones(len(det), bool),
    )
    assert dropped["hard"] < base["hard"] - 10  # lost recall points
    np.testing.assert_allclose(demoted.to_numpy(), base.to_numpy(), atol=1e-9)  # same ranking


def test_fused_scores_refuse_what_would_rank_wrongly():
    """NaN scores, a negative accepted score beside demoted boxes, exponents out of range;
    and huge scores demote without ties."""
    s, p, ok = np.array([0.9, 0.5]), np.array([0.5, 0.5]), np.array([True, False])
    with pytest.raises(ValueError, match="score: row 1 is NaN"):
        fuse_scores(np.array([0.9, np.nan]), p, ok, rejected="demote")
    with pytest.raises(ValueError, match="row 0 has score -0.5"):  # accepted, yet negative
        fuse_scores(np.array([-0.5, 0.2]), p, ok, fusion="lidar", rejected="demote")
    with pytest.raises(ValueError, match=r"gamma must be in \[0, inf\]"):
        fuse_scores(s, p, fusion="power", gamma=-1.0)
    with pytest.raises(ValueError, match=r"b must be in \[0, 1\]"):
        fuse_scores(s, p, fusion="blend", b=2.0)
    huge = np.array([1e17, 2e17, 1e300])
    demoted = fuse_scores(huge, np.ones(3), np.zeros(3, bool), "lidar", rejected="demote")
    assert (np.diff(demoted) > 0).all() and (demoted < 0).all()  # order kept, all below 0
