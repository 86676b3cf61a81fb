"""The vectorised matching against a plain loop over boxes, as ``evaluate_object.cpp`` runs.

Real detections rarely make two ground-truth boxes compete for one detection; these crowded
synthetic frames do (a quarter of the candidate pairs are shared), with tied scores, boxes
too small for a difficulty, neighbouring classes and DontCare regions. The loop below is
written from the devkit's semantics (``cleanData``, ``computeStatistics``,
``getThresholds``), box by box, frame by frame.
"""

import numpy as np
import pandas as pd
import pytest

from valid_sklearn.geometry import iou_2d, iou_bev
from valid_sklearn.metrics import kitti_evaluate
from valid_sklearn.metrics._devkit import (
    MAX_OCCLUSION,
    MAX_TRUNCATION,
    MIN_HEIGHT,
    MIN_OVERLAP,
    NEIGHBOUR_CLASS,
)
from valid_sklearn.metrics._matching import _thresholds

NO_DETECTION = -10_000_000.0


def _crowd(rng, n_frames=16, n_gt=14, n_noise=10):
    """Ground truth packed into a small image area, detections jittered from it."""
    rows = []
    kinds = ["Car", "Car", "Van", "Pedestrian", "Pedestrian", "Person_sitting", "DontCare"]
    for f in range(n_frames):
        for _ in range(n_gt):
            w, h = rng.choice([40.0, 60.0]), rng.choice([20.0, 30.0, 50.0])
            x, y = rng.uniform(100, 180), rng.uniform(100, 130)
            rows.append(
                dict(
                    frame=f"{f:06d}",
                    type=rng.choice(kinds),
                    truncated=rng.choice([0.0, 0.2, 0.4]),
                    occluded=float(rng.integers(0, 3)),
                    alpha=rng.uniform(-3, 3),
                    x1=x,
                    y1=y,
                    x2=x + w,
                    y2=y + h,
                    h=1.5,
                    w=rng.choice([1.6, 1.8]),
                    l=rng.choice([3.8, 4.2]),
                    x=rng.uniform(-2, 2),
                    y=1.6,
                    z=rng.uniform(15, 19),
                    ry=rng.choice([0.0, 0.1, 1.5]),
                )
            )
    gt = pd.DataFrame(rows)
    det = gt[gt["type"] != "DontCare"].sample(frac=0.9, random_state=1).copy()
    det["type"] = det["type"].replace({"Van": "Car", "Person_sitting": "Pedestrian"})
    det[["x1", "x2"]] += rng.normal(0, 4, (len(det), 1))
    det[["x", "z"]] += rng.normal(0, 0.3, (len(det), 2))
    noise = gt.sample(n_frames * n_noise, replace=True, random_state=2).copy()
    noise["type"] = rng.choice(["Car", "Pedestrian", "Cyclist"], len(noise))
    noise[["x1", "x2"]] += rng.normal(0, 15, (len(noise), 1))
    det = pd.concat([det, noise], ignore_index=True)
    det["score"] = rng.choice(np.round(rng.uniform(0, 1, 12), 2), len(det))  # ties
    det["alpha"] = rng.uniform(-3, 3, len(det))
    return det, gt


def _clean(gt, det, cls, d, gt_in=None):
    """The devkit's cleanData for one frame (ground truth outside a stratum: neutral)."""
    neighbour = NEIGHBOUR_CLASS.get(cls, "").lower()
    ignored_gt, n_gt = [], 0
    for k, g in enumerate(gt.itertuples()):
        t = g.type.lower()
        valid = 1 if t == cls.lower() else (0 if t == neighbour else -1)
        hard = g.occluded > MAX_OCCLUSION[d] or g.truncated > MAX_TRUNCATION[d]
        hard = hard or (g.y2 - g.y1) <= MIN_HEIGHT[d] or (gt_in is not None and not gt_in[k])
        if valid == 1 and not hard:
            ignored_gt.append(0)
            n_gt += 1
        elif valid == 0 or (hard and valid == 1):
            ignored_gt.append(1)
        else:
            ignored_gt.append(-1)
    ignored_det = []
    for b in det.itertuples():
        if int(abs(b.y1 - b.y2)) < MIN_HEIGHT[d]:
            ignored_det.append(1)
        else:
            ignored_det.append(0 if b.type.lower() == cls.lower() else -1)
    return ignored_gt, ignored_det, n_gt


def _statistics(gt, det, dontcare, ig, idt, cls, overlap, compute_fp, thresh, metric, det_in=None):
    """The devkit's computeStatistics for one frame: tp, fp, fn, similarity, TP scores
    (false positives only among the detections of a stratum)."""
    n = len(det)
    det_in = [True] * n if det_in is None else det_in
    score, alpha_d, alpha_g = det["score"].to_numpy(), det["alpha"].to_numpy(), gt["alpha"]
    assigned = [False] * n
    below = [compute_fp and score[j] < thresh for j in range(n)]
    tp = fp = fn = 0
    tp_scores, delta = [], []
    for i in range(len(gt)):
        if ig[i] == -1:
            continue
        det_idx, valid, max_ov, took_ignored = -1, NO_DETECTION, 0.0, False
        for j in range(n):
            if idt[j] == -1 or assigned[j] or below[j]:
                continue
            ov = overlap[j, i]
            if not compute_fp and ov > MIN_OVERLAP[cls] and score[j] > valid:
                det_idx, valid = j, score[j]
            elif (
                compute_fp
                and ov > MIN_OVERLAP[cls]
                and (ov > max_ov or took_ignored)
                and idt[j] == 0
            ):
                max_ov, det_idx, valid, took_ignored = ov, j, 1.0, False
            elif compute_fp and ov > MIN_OVERLAP[cls] and valid == NO_DETECTION and idt[j] == 1:
                det_idx, valid, took_ignored = j, 1.0, True
        if valid == NO_DETECTION and ig[i] == 0:
            fn += 1
        elif valid != NO_DETECTION and (ig[i] == 1 or idt[det_idx] == 1):
            assigned[det_idx] = True
        elif valid != NO_DETECTION:
            tp += 1
            tp_scores.append(score[det_idx])
            delta.append(alpha_g.iloc[i] - alpha_d[det_idx])
            assigned[det_idx] = True
    if compute_fp:
        for j in range(n):
            if not (assigned[j] or idt[j] != 0 or below[j]) and det_in[j]:
                fp += 1
        if metric == "2d":
            for k in range(dontcare.shape[1]):
                for j in range(n):
                    if assigned[j] or idt[j] != 0 or below[j] or not det_in[j]:
                        continue
                    if dontcare[j, k] > MIN_OVERLAP[cls]:
                        assigned[j] = True
                        fp -= 1
    sim = sum((1.0 + np.cos(x)) / 2.0 for x in delta)
    return tp, fp, fn, sim, tp_scores


def _devkit_curves(det, gt, cls, metric, d, stratum=None):
    """Precision (and AOS) at the 41 thresholds, and the counts with every box kept; with
    ``stratum`` (a function of a frame's table: in it or not), of that stratum only."""
    frames = []
    for f in sorted(set(gt["frame"])):
        g = gt[gt["frame"] == f].reset_index(drop=True)
        b = det[det["frame"] == f].reset_index(drop=True)
        box = ["x1", "y1", "x2", "y2"]
        if metric == "2d":
            ov = iou_2d(b[box].to_numpy()[:, None], g[box].to_numpy()[None])
        else:
            cols = ["h", "w", "l", "x", "y", "z", "ry"]
            ov = iou_bev(b[cols].to_numpy()[:, None], g[cols].to_numpy()[None])
            ov[:, (g["type"] == "DontCare").to_numpy()] = 0.0  # no 3D extent
        dc = g[g["type"] == "DontCare"]
        dco = iou_2d(b[box].to_numpy()[:, None], dc[box].to_numpy()[None], criterion="a")
        gt_in = None if stratum is None else stratum(g)
        di = None if stratum is None else stratum(b)
        ig, idt, n_gt = _clean(g, b, cls, d, gt_in)
        frames.append((g, b, dco, ig, idt, n_gt, np.nan_to_num(ov), di))
    scores, n_gt = [], 0
    for g, b, dco, ig, idt, n, ov, di in frames:
        scores += _statistics(g, b, dco, ig, idt, cls, ov, False, 0.0, metric, di)[4]
        n_gt += n
    out = []
    for t in list(_thresholds(np.array(scores), n_gt)) + [-np.inf]:
        s = [
            _statistics(g, b, dco, ig, idt, cls, ov, True, t, metric, di)[:4]
            for g, b, dco, ig, idt, _, ov, di in frames
        ]
        out.append(np.sum(s, axis=0))
    return np.array(out), n_gt


def _interpolate(values):
    curve = np.zeros(41)
    curve[: len(values)] = values
    return np.maximum.accumulate(curve[::-1])[::-1]


@pytest.mark.parametrize("seed", [0, 1])
def test_matching_equals_a_loop_over_boxes(seed):
    det, gt = _crowd(np.random.default_rng(seed))
    res = kitti_evaluate(det, gt, classes=["Car", "Pedestrian"], metrics=["2d", "bev", "aos"])
    checked = 0
    for row in res.itertuples():
        metric = "2d" if row.metric == "aos" else row.metric
        d = ["easy", "moderate", "hard"].index(row.difficulty)
        stats, n_gt = _devkit_curves(det, gt, row._1, metric, d)
        tp, fp, fn, sim = stats[:-1].T
        with np.errstate(invalid="ignore"):
            want = (sim if row.metric == "aos" else tp) / (tp + fp)
        np.testing.assert_allclose(
            row.precision, _interpolate(np.nan_to_num(want)), rtol=0, atol=1e-12
        )
        assert (row.n_gt, row.tp, row.fp, row.fn) == (n_gt, *stats[-1, :3].astype(int))
        checked += row.tp > 0
    assert checked >= 12  # every row found something to match


def test_strata_equal_a_loop_over_boxes():
    """Distance bands whose edge runs through the crowd (most pairs near it): every
    stratum's curve and counts equal the box-by-box loop with ground truth outside the band
    neutral and false positives counted in a detection's own band."""
    det, gt = _crowd(np.random.default_rng(2))
    edges = (0.0, 16.8, 17.2, np.inf)
    res = kitti_evaluate(
        det, gt, classes=["Car"], metrics=["2d", "bev"], by="distance", bands=edges
    )
    assert list(res["stratum"].cat.categories) == ["0-16.8 m", "16.8-17.2 m", "17.2+ m"]
    crossing = 0
    for row in res.itertuples():
        d = ["easy", "moderate", "hard"].index(row.difficulty)
        k = list(res["stratum"].cat.categories).index(row.stratum)

        def band(t, k=k):
            code = np.searchsorted(edges, np.hypot(t["x"], t["z"]).to_numpy(), side="right") - 1
            return list(code == k)

        stats, n_gt = _devkit_curves(det, gt, "Car", row.metric, d, band)
        tp, fp = stats[:-1, 0], stats[:-1, 1]
        with np.errstate(invalid="ignore"):
            want = _interpolate(np.nan_to_num(tp / (tp + fp)))
        np.testing.assert_allclose(row.precision, want, rtol=0, atol=1e-12)
        assert (row.n_gt, row.tp, row.fp, row.fn) == (n_gt, *stats[-1, :3].astype(int))
        crossing += row.tp > 0
    assert crossing >= 6
    whole = kitti_evaluate(det, gt, classes=["Car"], metrics=["2d", "bev"])
    sums = res.groupby(["metric", "difficulty"], observed=True)[["n_gt", "tp", "fp", "fn"]].sum()
    pd.testing.assert_frame_equal(
        sums, whole.set_index(["metric", "difficulty"])[["n_gt", "tp", "fp", "fn"]].sort_index()
    )
