import numpy as np

from valid_sklearn import VaLIDVerifier, kitti_evaluate
from valid_sklearn._progress import ENV


def test_bars_follow_the_switch(monkeypatch, capsys, kitti_val):
    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    X = np.random.RandomState(0).normal(size=(50, 2))
    y = (X[:, 0] > 0).astype(int)
    monkeypatch.setenv(ENV, "1")
    kitti_evaluate(lidar, gt, metrics=["2d"], max_boxes=10_000)  # several chunks: a bar
    VaLIDVerifier(max_epochs=2).fit(X, y)
    err = capsys.readouterr().err
    assert "KITTI evaluation" in err and "VaLID training" in err
    kitti_evaluate(lidar, gt, metrics=["2d"])  # one chunk, a fraction of a second: no bar
    assert capsys.readouterr().err == ""
    monkeypatch.setenv(ENV, "0")
    kitti_evaluate(lidar, gt, metrics=["2d"], max_boxes=10_000)
    VaLIDVerifier(max_epochs=2).fit(X, y)
    assert capsys.readouterr().err == ""
    # an explicit argument wins over the switch
    kitti_evaluate(lidar, gt, metrics=["2d"], progress=True, max_boxes=10_000)
    assert "KITTI evaluation" in capsys.readouterr().err
