import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from valid_sklearn import VaLIDVerifier


@parametrize_with_checks([VaLIDVerifier(max_epochs=20, lr=1e-2, random_state=0)])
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


def test_standardisation_lets_raw_scales_train():
    X, y = _data()
    params = dict(max_epochs=30, lr=1e-3, pos_weight=1.0, random_state=0)
    on = VaLIDVerifier(**params).fit(X, y)
    off = VaLIDVerifier(standardize=False, **params).fit(X, y)
    assert on.score(X, y) > 0.95 > off.score(X, y)
    np.testing.assert_allclose(on.mean_, X.mean(0))
    np.testing.assert_allclose(on.scale_, X.std(0))


def test_pos_weight_moves_the_decision():
    X, y = _data()
    heavy = VaLIDVerifier(max_epochs=30, random_state=0, pos_weight=10.0).fit(X, y)
    even = VaLIDVerifier(max_epochs=30, random_state=0, pos_weight=1.0).fit(X, y)
    # class weight 1:10 accepts more boxes, as the paper intends (keep true positives)
    assert heavy.predict(X).sum() > even.predict(X).sum()


def test_zero_weights_equal_dropping_rows():
    X, y = _data(200)
    w = np.ones(len(y))
    w[::4] = 0
    keep = w > 0
    # one full batch per epoch: the weighted mean loss is exactly the loss of the kept rows
    a = VaLIDVerifier(max_epochs=5, batch_size=1000, random_state=0).fit(X, y, sample_weight=w)
    b = VaLIDVerifier(max_epochs=5, batch_size=1000, random_state=0).fit(X[keep], y[keep])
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
