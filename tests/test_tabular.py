"""The MLP's tabular options: numerical-feature embeddings and TabM's ensemble."""

import numpy as np
import pytest
import rtdl_num_embeddings
import torch
from sklearn.metrics import roc_auc_score

from conftest import tampered_model_file
from valid_sklearn import VaLIDVerifier
from valid_sklearn.labels import label_detections
from valid_sklearn.persistence import SavedModel
from valid_sklearn.pipeline import make_valid_pipeline
from valid_sklearn.training import fit_model
from valid_sklearn.verifiers._nn import _DTYPE
from valid_sklearn.verifiers._tabular import TabularMLP, feature_bins, unpad_bins

VARIANTS = [
    {"embedding": "piecewise"},
    {"embedding": "periodic"},
    {"ensemble_size": 4},
    {"embedding": "piecewise", "ensemble_size": 4},
]


@pytest.fixture(scope="module")
def halves(kitti_val):
    lidar = kitti_val.lidar["pointrcnn"]
    lidar = lidar[lidar["type"] == "Car"]
    frames = kitti_val.frames[:900]
    train = lidar[lidar["frame"].isin(frames[:600])]
    test = lidar[lidar["frame"].isin(frames[600:])]
    gt = kitti_val.ground_truth
    return train, label_detections(train, gt), test, label_detections(test, gt)


@pytest.mark.parametrize("params", VARIANTS, ids=lambda p: "+".join(map(str, p.values())))
def test_variants_rank_real_boxes_and_round_trip_bit_for_bit(tmp_path, kitti_val, halves, params):
    train, y_train, test, y_test = halves
    cams = {"rgb": kitti_val.cameras["fpointnet"]}

    def fitted():
        return make_valid_pipeline(
            cams,
            kitti_val.image_sizes,
            verifier="mlp",
            max_tp_loss=None,
            fusion="power",
            max_epochs=15,
            random_state=0,
            **params,
        ).fit(train, y_train)

    pipe = fitted()
    v = pipe.named_steps["verifier"]
    assert isinstance(v.net_.module_, TabularMLP)
    p = pipe.predict_proba(test)[:, 1]
    # the camera evidence ranks PointRCNN's cars better on frames the verifier never saw:
    # 0.939-0.942 against the LiDAR score's 0.920 when this was written
    assert roc_auc_score(y_test, p) > roc_auc_score(y_test, test["score"]) + 0.015
    if len(params) == 2:  # the same seed, the same probabilities (once: a fit is seconds)
        np.testing.assert_array_equal(fitted().predict_proba(test)[:, 1], p)
    path = tmp_path / "m.skops"
    SavedModel.from_pipeline(pipe).save(path)
    loaded = SavedModel.load(path)
    assert loaded.verifier.get_params()["embedding"] == params.get("embedding")
    np.testing.assert_array_equal(
        loaded.rescore(test, cams, kitti_val.image_sizes)["score"],
        SavedModel.from_pipeline(pipe).rescore(test, cams, kitti_val.image_sizes)["score"],
    )


def test_the_ensemble_predicts_its_members_mean_probability():
    torch.manual_seed(0)
    m = TabularMLP(5, (16, 16), ensemble_size=6)
    X = torch.randn(40, 5, dtype=_DTYPE)
    members = m.train()(X)
    assert members.shape == (40, 6)
    mean = torch.sigmoid(members).mean(1)
    torch.testing.assert_close(torch.sigmoid(m.eval()(X)), mean, rtol=0, atol=1e-12)


def test_each_member_learns_against_the_label():
    X = np.random.default_rng(0).normal(size=(64, 3))
    y = (X[:, 0] > 0).astype(int)
    v = VaLIDVerifier(ensemble_size=3, max_epochs=1, random_state=0).fit(X, y)
    net = v.net_
    z = torch.tensor([[2.0, -1.0, 0.5], [-3.0, 0.0, 1.0]], dtype=_DTYPE)
    t = torch.tensor([1.0, 0.0], dtype=_DTYPE)
    loss = net.get_loss(z, t)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(
        z, t[:, None].expand_as(z), pos_weight=torch.tensor(10.0, dtype=_DTYPE)
    )
    torch.testing.assert_close(loss, bce)


def test_bins_are_the_librarys_and_constant_columns_get_one():
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.normal(size=500), np.full(500, 3.0), rng.integers(0, 2, 500)])
    bins = feature_bins(X, n_bins=8)
    edges = unpad_bins(bins)
    with pytest.warns(UserWarning, match="two bin edges"):  # the 0/1 column: said once
        expected = rtdl_num_embeddings.compute_bins(torch.as_tensor(X[:, [0, 2]]), n_bins=8)
    np.testing.assert_array_equal(edges[0], expected[0].numpy())
    np.testing.assert_array_equal(edges[1], [3.0, 4.0])
    np.testing.assert_array_equal(edges[2], expected[1].numpy())
    assert len(edges[0]) == 9 and len(edges[2]) == 2 and bins.shape == (3, 9)


@pytest.fixture(scope="module")
def ple_model(kitti_val):
    lidar = kitti_val.lidar["pointgnn"]
    lidar = lidar[lidar["frame"].isin(kitti_val.frames[:200])]
    return fit_model(
        lidar,
        {"rgb": kitti_val.cameras["fpointnet"]},
        kitti_val.ground_truth,
        kitti_val.image_sizes,
        verifier="mlp",
        embedding="piecewise",
        ensemble_size=2,
        max_epochs=3,
        random_state=0,
    )


def _unsorted(v):
    v["fitted"]["bins_"] = v["fitted"]["bins_"][:, ::-1].copy()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda v: v["fitted"].pop("bins_"), "field 'bins_': missing"),
        (_unsorted, "field 'bins_': row 0 is not increasing edges"),
        (
            lambda v: v["fitted"].update(bins_=np.zeros((2, 5))),
            r"field 'bins_': got shape \(2, 5\)",
        ),
        (lambda v: v["params"].update(embedding=None), "field 'bins_': present"),
        (
            lambda v: v["params"].update(hidden_sizes=(12000, 12000)),
            "the layer sizes of the params need up to",
        ),
        (
            lambda v: v["params"].update(ensemble_size=3),
            r"weights, field 'tabm.backbone.blocks.0.0.r': got shape \(2, ",
        ),
        (lambda v: v["weights"].pop("tabm.output.bias"), "field 'tabm.output.bias': missing"),
    ],
)
def test_tampered_tabular_fields_are_refused_by_name(tmp_path, ple_model, change, message):
    path = tampered_model_file(tmp_path, ple_model, change)
    with pytest.raises(ValueError, match=message) as err:
        SavedModel.load(path)
    assert str(path) in str(err.value)


def test_without_the_extra_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "tabm", None)
    X = np.random.default_rng(0).normal(size=(64, 3))
    with pytest.raises(ImportError, match=r"pip install 'valid_sklearn\[tabular\]'"):
        VaLIDVerifier(ensemble_size=2, max_epochs=1).fit(X, (X[:, 0] > 0).astype(int))
