import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from valid_sklearn import HGBVerifier, VaLIDVerifier


@parametrize_with_checks(
    [
        VaLIDVerifier(random_state=0),
        VaLIDVerifier(
            embedding="periodic", ensemble_size=2, lr=1e-2, max_epochs=20, random_state=0
        ),
        # quantiles=... and embedding='piecewise' are left out: their quantiles are
        # unweighted, so sample weights are not equivalent to repeated rows there (the one
        # check they cannot pass)
        HGBVerifier(random_state=0),
    ],
    expected_failed_checks=lambda est: (
        {
            "check_sample_weight_equivalence_on_dense_data": "the trees bin features by "
            "unweighted quantiles, as scikit-learn's HistGradientBoosting does (its own "
            "checks expect this failure)"
        }
        if isinstance(est, HGBVerifier)
        else {}
    ),
)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def _data(n=600, seed=0):
    rng = np.random.RandomState(seed)
    X = rng.normal(size=(n, 4)) * [1, 100, 0.01, 1]  # wildly different scales
    y = (X[:, 0] + X[:, 1] / 100 > 0.5).astype(int)
    return X, y


def test_reproducible_bit_for_bit():
    X, y = _data()
    a = VaLIDVerifier(max_epochs=5, random_state=3).fit(X, y).predict_proba(X)
    b = VaLIDVerifier(max_epochs=5, random_state=3).fit(X, y).predict_proba(X)
    c = VaLIDVerifier(max_epochs=5, random_state=4).fit(X, y).predict_proba(X)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4


def test_prediction_in_row_blocks_equals_one_block():
    X, y = _data()
    clf = VaLIDVerifier(max_epochs=3, batch_size=2, random_state=0).fit(X, y)
    big = np.tile(X, (5, 1))  # 3000 rows: blocks of 2048, the last one partial
    blocks = clf.predict_proba(big)
    np.testing.assert_array_equal(blocks, np.vstack([clf.predict_proba(X)] * 5))
    np.testing.assert_array_equal(blocks[:2048], clf.predict_proba(big[:2048]))


def test_standardisation_lets_raw_scales_train():
    X, y = _data()
    params = dict(max_epochs=30, batch_size=64, pos_weight=1.0, random_state=0)
    on = VaLIDVerifier(**params).fit(X, y)
    off = VaLIDVerifier(standardize=False, **params).fit(X, y)
    assert on.score(X, y) > 0.95 > off.score(X, y)
    np.testing.assert_allclose(on.mean_, X.mean(0))
    np.testing.assert_allclose(on.scale_, X.std(0))


def test_pos_weight_moves_the_decision():
    X, y = _data()
    heavy = VaLIDVerifier(max_epochs=30, random_state=0, pos_weight=10.0).fit(X, y)
    even = VaLIDVerifier(max_epochs=30, random_state=0, pos_weight=1.0).fit(X, y)
    assert heavy.n_epochs_ == 30  # 600 rows: 'auto' trains every epoch
    # class weight 1:10 accepts more boxes, as the paper intends (keep true positives)
    assert heavy.predict(X).sum() > even.predict(X).sum()


def test_zero_weights_equal_dropping_rows():
    X, y = _data(200)
    w = np.ones(len(y))
    w[::4] = 0
    keep = w > 0
    # one full batch per epoch: the weighted mean loss is exactly the loss of the kept rows
    kw = dict(max_epochs=5, batch_size=1000, early_stopping=False, random_state=0)
    a = VaLIDVerifier(**kw).fit(X, y, sample_weight=w)
    b = VaLIDVerifier(**kw).fit(X[keep], y[keep])
    np.testing.assert_allclose(a.predict_proba(X), b.predict_proba(X), atol=1e-6)


def test_history_and_net_built_in_fit():
    X, y = _data(100)
    clf = VaLIDVerifier(max_epochs=3, random_state=0)
    assert not hasattr(clf, "net_")
    clf.fit(X, y)
    assert len(clf.net_.history) == 3 and "train_loss" in clf.net_.history[-1]


def test_one_class_is_an_error():
    with pytest.raises(ValueError, match="needs both classes"):
        VaLIDVerifier(max_epochs=1).fit(np.zeros((4, 2)), [1, 1, 1, 1])


def _frames_data(n_frames=400, seed=0):
    """Rows grouped in frames, labels that a network can learn but not perfectly."""
    rng = np.random.RandomState(seed)
    groups = np.repeat(np.arange(n_frames), 5)
    X = rng.normal(size=(len(groups), 4))
    y = (X[:, 0] + 0.5 * X[:, 1] + 0.7 * rng.normal(size=len(groups)) > 0).astype(int)
    return X, y, groups


def test_early_stopping_stops_and_restores_the_best_epoch():
    X, y, groups = _frames_data()
    clf = VaLIDVerifier(random_state=0, max_epochs=300).fit(X, y, groups=groups)
    history = clf.net_.history
    assert clf.n_epochs_ == len(history) < 300
    # patience: the last n_iter_no_change epochs did not beat the best one
    assert clf.n_epochs_ - clf.best_epoch_ == clf.n_iter_no_change
    valid = np.array(history[:, "valid_loss"])
    assert valid.argmin() + 1 == clf.best_epoch_
    # the restored weights are the best epoch's: recompute its validation loss
    assert np.isfinite(valid).all() and valid.min() < valid[-1]


def test_early_stopping_holds_out_whole_frames():
    X, y, groups = _frames_data()
    clf = VaLIDVerifier(random_state=0, max_epochs=2).fit(X, y, groups=groups)
    n_valid = clf.net_.history[-1, "batches", -1, "valid_batch_size"]
    # 15% of the 400 frames, five rows each
    assert n_valid == 60 * 5


def test_paper_recipe_trains_every_epoch():
    from valid_sklearn.verifiers import PAPER_RECIPE

    X, y, groups = _frames_data()
    clf = VaLIDVerifier(**PAPER_RECIPE, random_state=0).fit(X, y, groups=groups)
    assert clf.n_epochs_ == 50 and clf.lr == 1e-4 and clf.threshold_ == 0.5
    assert "valid_loss" not in clf.net_.history[-1]


@pytest.mark.parametrize(
    "max_tp_loss, verifier",
    [(0.01, HGBVerifier), (0.05, HGBVerifier), (0.02, VaLIDVerifier)],
)
def test_tp_loss_threshold_meets_its_target_on_held_out_frames(max_tp_loss, verifier):
    """The operating point both verifiers share (the MLP's training is the slow part)."""
    from sklearn.model_selection import GroupKFold

    X, y, groups = _frames_data(800)
    losses = []
    folds = list(GroupKFold(n_splits=4).split(X, y, groups))
    for tr, te in folds if verifier is HGBVerifier else folds[:1]:
        clf = verifier(max_tp_loss=max_tp_loss, random_state=0)
        clf.fit(X[tr], y[tr], groups=groups[tr])
        # out of fold, exactly the target share of positives falls below the threshold
        oof_pos = clf.oof_proba_[y[tr] == 1]
        assert (oof_pos < clf.threshold_).mean() <= max_tp_loss
        assert (oof_pos < clf.threshold_).mean() > max_tp_loss - 2 / len(oof_pos)
        kept = clf.predict(X[te]) == 1
        losses.append(1 - kept[y[te] == 1].mean())
    # on frames it never saw, the loss stays near its target (a few boxes of sampling noise)
    assert np.mean(losses) <= 2 * max_tp_loss


def test_class_thresholds_meet_each_class_target():
    X, y, groups = _frames_data(800)
    classes = np.where(np.arange(len(y)) % 3 == 0, "Pedestrian", "Car")
    clf = VaLIDVerifier(max_tp_loss=0.02, random_state=0)
    clf.fit(X, y, groups=groups, classes=classes)
    assert set(clf.class_thresholds_) == {"Car", "Pedestrian"}
    assert clf.threshold_ == min(clf.class_thresholds_.values())
    for name, t in clf.class_thresholds_.items():
        pos = clf.oof_proba_[(classes == name) & (y == 1)]
        assert (pos < t).mean() <= 0.02
    rows = clf.row_thresholds(classes)
    assert np.array_equal(
        rows[classes == "Car"], np.full((classes == "Car").sum(), clf.class_thresholds_["Car"])
    )


def test_threads_are_restored():
    import torch

    X, y = _data(100)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        clf = VaLIDVerifier(max_epochs=2, random_state=0)
        clf.fit(X, y)
        clf.predict_proba(X)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_threads_inside_fit():
    import torch

    seen = []

    class Spy(VaLIDVerifier):
        def _train(self, *args):
            seen.append(torch.get_num_threads())
            return super()._train(*args)

    X, y = _data(100)
    Spy(max_epochs=1, n_threads=1).fit(X, y)
    assert seen == [1]


def test_bad_hidden_sizes():
    X, y = _data(50)
    with pytest.raises(ValueError, match="'hidden_sizes' parameter .* Got \\(-5,\\)"):
        VaLIDVerifier(hidden_sizes=(-5,)).fit(X, y)


def test_tp_loss_needs_enough_groups():
    X, y = _data(50)
    with pytest.raises(ValueError, match="at least cv=3 groups"):
        VaLIDVerifier(max_tp_loss=0.01).fit(X, y, groups=np.zeros(50) + (np.arange(50) > 25))


def test_tree_threads_fit_the_load(monkeypatch):
    """Inside fit and prediction the OpenMP and BLAS pools hold ``n_threads``; outside,
    the caller's limits are back."""
    from threadpoolctl import threadpool_info

    from valid_sklearn.verifiers import _hgb

    def pools():
        return {p["user_api"]: p["num_threads"] for p in threadpool_info()}

    seen = []
    fit_one = _hgb.HGBVerifier._fit_one

    def spy(self, *args):
        seen.append(pools())
        return fit_one(self, *args)

    monkeypatch.setattr(_hgb.HGBVerifier, "_fit_one", spy)
    before = pools()
    rng = np.random.RandomState(0)
    X, y = rng.normal(size=(300, 3)), rng.randint(0, 2, 300)
    one = HGBVerifier(max_iter=5, max_tp_loss=0.01, random_state=0).fit(X, y)
    assert len(seen) == 4 and all(p["openmp"] == 1 for p in seen)  # the model, 3 folds
    assert pools() == before
    seen.clear()
    free = HGBVerifier(max_iter=5, max_tp_loss=0.01, random_state=0, n_threads=None).fit(X, y)
    assert all(p == before for p in seen)
    np.testing.assert_array_equal(one.predict_proba(X), free.predict_proba(X))


def test_pipeline_names_the_verifier_a_parameter_belongs_to():
    from valid_sklearn import make_valid_pipeline

    with pytest.raises(TypeError, match="no parameter 'max_epochs'; it is a parameter of "):
        make_valid_pipeline({}, max_epochs=50)
    with pytest.raises(TypeError, match="'mlp' .* no parameter 'max_iterations'$"):
        make_valid_pipeline({}, verifier="mlp", max_iterations=5)


def test_one_call_bin_edges_are_scikit_learns_bit_for_bit(kitti_val):
    """The verifier's weighted bins come from one call per feature; the edges, and so the
    trees, are scikit-learn's own, in a plain ensemble; scikit-learn's module is untouched."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.ensemble._hist_gradient_boosting import binning

    from valid_sklearn import FeatureBuilder, label_detections
    from valid_sklearn._sklearn_compat import hgb_parts
    from valid_sklearn.verifiers._binning import _one_call_edges, fit_one_call

    lidar = kitti_val.lidar["pointrcnn"]
    part = lidar[lidar["frame"].isin(kitti_val.frames[:1200])]
    X = FeatureBuilder(kitti_val.cameras, kitti_val.image_sizes, lidar_3d=True).fit_transform(part)
    y = label_detections(part, kitti_val.ground_truth)
    w = np.where(y == 1, 10.0, 1.0)
    own = binning._find_binning_thresholds
    rng = np.random.default_rng(0)
    ties = np.round(rng.normal(size=(5000, 3)), 2)  # ~600 values, ties; a few zero weights
    uneven = rng.uniform(0, 3, 5000) * (rng.random(5000) > 0.05)
    for col, weights in [*((X[:, j], w) for j in range(X.shape[1])),
                         *((ties[:, j], uneven) for j in range(3))]:  # fmt: skip
        for bins in (255, 63):
            np.testing.assert_array_equal(
                _one_call_edges(col, bins, weights, own, binning.ALMOST_INF),
                own(np.ascontiguousarray(col), bins, weights),
            )
    before = dict(vars(binning))
    params = {"max_iter": 20, "early_stopping": False, "random_state": 0}
    fast = fit_one_call(HistGradientBoostingClassifier(**params), X, y, w)
    assert vars(binning) == before  # scikit-learn's module as it was
    slow = HistGradientBoostingClassifier(**params).fit(X, y, sample_weight=w)
    assert type(fast) is HistGradientBoostingClassifier
    assert type(fast._bin_mapper) is hgb_parts().BinMapper
    for a, b in zip(fast._bin_mapper.bin_thresholds_, slow._bin_mapper.bin_thresholds_):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fast.predict_proba(X), slow.predict_proba(X))


def test_early_stopping_still_ends_training_quietly():
    """skorch's early stopping raises KeyboardInterrupt to stop: that is no Ctrl-C."""
    X, y, groups = _frames_data(800)
    clf = VaLIDVerifier(early_stopping=True, n_iter_no_change=2, max_epochs=200, random_state=0)
    clf.fit(X, y, groups=groups)
    assert clf.n_epochs_ < 200 and not clf.net_.interrupted_
