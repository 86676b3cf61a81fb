import numpy as np
import pytest

from valid_sklearn import kitti_evaluate, label_detections


def test_point_gnn_true_positives(pointgnn, gt_val):
    y = label_detections(pointgnn, gt_val)
    # 9,979 of 16,057 Point-GNN boxes reach 3D IoU 0.7 with a val car
    assert y.dtype.kind == "i" and len(y) == 16057 and int(y.sum()) == 9979
    assert int(label_detections(pointgnn, gt_val, metric="bev").sum()) > int(y.sum())
    loose = label_detections(pointgnn, gt_val, iou_thresholds={"Car": 0.5})
    assert int(loose.sum()) > int(y.sum())


def test_labels_agree_with_the_devkit_matching(pointgnn, gt_val):
    """Each positive is a true positive of the evaluator and each negative is not."""
    y = label_detections(pointgnn, gt_val)
    pos = kitti_evaluate(pointgnn[y == 1], gt_val, metrics=["3d"])
    neg = kitti_evaluate(pointgnn[y == 0], gt_val, metrics=["3d"])
    for curve in pos["precision"]:
        reached = curve[curve > 0]
        np.testing.assert_allclose(reached, 1.0)  # no positive is ever a false positive
    np.testing.assert_array_equal(neg["ap_r40"], 0.0)  # no negative is ever a true positive
    # the positives alone recover all the AP the detector can reach on the hard set
    assert pos["ap_r40"].iloc[2] > 80


def test_ignored_boxes(pointgnn, gt_val):
    y, ignored = label_detections(pointgnn, gt_val, return_ignored=True)
    height = (pointgnn["y2"] - pointgnn["y1"]).to_numpy()
    assert ignored[height < 25].all()
    assert ignored.sum() == 3239 and (ignored & (y == 0)).sum() == 2566


def test_other_classes_and_bad_metric(pointgnn, gt_val):
    peds = pointgnn.head(5).assign(type="Tram")
    assert label_detections(peds, gt_val).sum() == 0  # no threshold for Tram: label 0
    with pytest.raises(ValueError, match="'metric' parameter of label_detections"):
        label_detections(pointgnn, gt_val, metric="iou")
