import numpy as np

from valid_sklearn import VaLIDVerifier, kitti_evaluate
from valid_sklearn._progress import ENV


def test_bars_follow_the_switch(monkeypatch, capsys, kitti_val):
    lidar, gt = kitti_val.lidar["pointgnn"], kitti_val.ground_truth
    X = np.random.RandomState(0).normal(size=(50, 2))
    y = (X[:, 0] > 0).astype(int)
    monkeypatch.setenv(ENV, "1")
    kitti_evaluate(lidar, gt, metrics=["2d"])
    VaLIDVerifier(max_epochs=2).fit(X, y)
    err = capsys.readouterr().err
    assert "KITTI evaluation" in err and "VaLID training" in err
    monkeypatch.setenv(ENV, "0")
    kitti_evaluate(lidar, gt, metrics=["2d"])
    VaLIDVerifier(max_epochs=2).fit(X, y)
    assert capsys.readouterr().err == ""
    # an explicit argument wins over the switch
    kitti_evaluate(lidar, gt, metrics=["2d"], progress=True)
    assert "KITTI evaluation" in capsys.readouterr().err
