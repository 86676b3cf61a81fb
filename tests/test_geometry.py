import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from valid_sklearn.geometry import bev_corners, bev_intersection, iou_2d, iou_3d, iou_bev

RNG = np.random.default_rng(0)


def _boxes(n, spread=3.0):
    return np.column_stack(
        [
            RNG.uniform(1, 2, n),
            RNG.uniform(0.5, 3, n),
            RNG.uniform(0.5, 5, n),
            RNG.uniform(-spread, spread, n),
            RNG.uniform(0, 2, n),
            RNG.uniform(-spread, spread, n),
            RNG.uniform(-np.pi, np.pi, n),
        ]
    )


def test_bev_and_3d_match_shapely():
    a, b = _boxes(3000), _boxes(3000)
    ca, cb = bev_corners(a), bev_corners(b)
    inter = np.array([Polygon(p).intersection(Polygon(q)).area for p, q in zip(ca, cb)])
    np.testing.assert_allclose(bev_intersection(ca, cb), inter, atol=1e-12)
    union = a[:, 1] * a[:, 2] + b[:, 1] * b[:, 2] - inter
    np.testing.assert_allclose(iou_bev(a, b), inter / union, atol=1e-12)
    dy = np.clip(
        np.minimum(a[:, 4], b[:, 4]) - np.maximum(a[:, 4] - a[:, 0], b[:, 4] - b[:, 0]), 0, None
    )
    vol = a[:, :3].prod(1) + b[:, :3].prod(1) - inter * dy
    np.testing.assert_allclose(iou_3d(a, b), inter * dy / vol, atol=1e-12)
    assert (iou_bev(a, b) > 0).mean() > 0.3  # the sample exercises real overlaps


def test_boxes_sharing_edge_lines():
    # a box and one shifted along its heading by a quarter of its size steps, of sizes from a
    # short list, turned by quarter turns: edges lie on one line, touch or nest, where float
    # noise decides inside or outside (shapely returns 0 for some of these). In the first
    # box's frame both are axis-aligned, so the overlap is a product of interval overlaps.
    n = 4000
    a = np.column_stack(
        [
            np.ones(n),
            RNG.choice([0.5, 1.0, 2.0], (n, 2)),
            RNG.choice([-1.0, 0.0, 10.25], n),
            np.ones(n),
            RNG.choice([0.0, 20.75], n),
            RNG.choice([0.0, 0.3, np.pi / 2, -2.5], n),
        ]
    )
    b = a.copy()
    b[:, 1:3] = RNG.choice([0.5, 1.0, 2.0], (n, 2))
    step = RNG.choice([0.0, 0.25, 0.5, 1.0, 1.5], n)
    b[:, 3] += step * np.cos(a[:, 6])  # along the length axis of bev_corners
    b[:, 5] -= step * np.sin(a[:, 6])
    quarter = RNG.integers(0, 4, n)
    b[:, 6] += quarter * np.pi / 2
    odd = quarter % 2 == 1
    b_len = np.where(odd, b[:, 1], b[:, 2])  # b's extent along a's length axis
    b_wid = np.where(odd, b[:, 2], b[:, 1])
    along = np.minimum(a[:, 2] / 2, step + b_len / 2) - np.maximum(-a[:, 2] / 2, step - b_len / 2)
    across = np.minimum(a[:, 1], b_wid) / 2 * 2
    expected = np.clip(along, 0, None) * across
    ca, cb = bev_corners(a), bev_corners(b)
    np.testing.assert_allclose(bev_intersection(ca, cb), expected, atol=1e-12)
    np.testing.assert_allclose(bev_intersection(cb, ca), expected, atol=1e-12)
    assert 0.05 < (expected == 0).mean() < 0.3  # touching and apart, but mostly overlapping


def test_identical_boxes_are_exactly_one():
    a = _boxes(5000, spread=80)
    assert np.abs(iou_bev(a, a) - 1).max() < 1e-12
    assert np.abs(iou_3d(a, a) - 1).max() < 1e-12
    box2d = np.column_stack([a[:, 3], a[:, 4], a[:, 3] + a[:, 1], a[:, 4] + a[:, 0]])
    assert np.abs(iou_2d(box2d, box2d) - 1).max() < 1e-12


def test_hand_computed_cases():
    car = np.array([1.5, 2.0, 4.0, 0.0, 1.0, 10.0, 0.0])  # footprint x in [-2, 2], z in [9, 11]
    shifted = car + [0, 0, 0, 1.0, 0, 0, 0]  # overlap 3 x 2 of 8 + 8 - 6
    assert iou_bev(car, shifted) == pytest.approx(6 / 10, abs=1e-15)
    touching = car + [0, 0, 0, 4.0, 0, 0, 0]
    assert iou_bev(car, touching) == 0 and iou_3d(car, touching) == 0
    above = car + [0, 0, 0, 0, -1.5, 0, 0]  # y down: spans [-2, -0.5] against [-0.5, 1]
    assert iou_bev(car, above) == pytest.approx(1.0) and iou_3d(car, above) == 0
    inner = np.array([0.75, 1.0, 2.0, 0.0, 1.0, 10.0, 0.0])  # a quarter footprint, half height
    assert iou_3d(inner, car) == pytest.approx(1 / 8)
    assert iou_3d(inner, car, criterion="a") == pytest.approx(1.0)
    turned = car.copy()
    turned[6] = np.pi / 2  # a 2 x 4 cross over a 4 x 2: 2 x 2 overlap
    assert iou_bev(car, turned) == pytest.approx(4 / 12)
    # the devkit's polygon: l along the heading at ry = 0 means along x
    assert np.ptp(bev_corners(car)[:, 0]) == pytest.approx(4.0)


def test_2d_matrix_and_dontcare_criterion():
    a = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float)
    b = np.array([[5, 5, 15, 15], [0, 0, 10, 10], [10, 0, 20, 10]], float)
    m = iou_2d(a[:, None], b[None])
    assert m.shape == (2, 3)
    np.testing.assert_allclose(m[0], [25 / 175, 1.0, 0.0])
    assert iou_2d(b[0], a[0], criterion="a") == pytest.approx(0.25)
    assert np.isnan(iou_2d(a[0], [np.nan, 0, 1, 1]))


finite = st.floats(-50, 50, allow_nan=False)
size = st.floats(0.2, 6, allow_nan=False)
box = st.tuples(size, size, size, finite, st.floats(-2, 2), finite, st.floats(-4, 4))


@settings(max_examples=300, deadline=None)
@given(box, box, st.floats(-20, 20), st.floats(-20, 20))
@example((1.0, 1.0, 2.0, 17.0, 0.0, 0.0, 0.0), (1.0, 1.0, 0.5, 16.0, 0.0, 0.0, 1e-12), 0.0, 0.0)
def test_properties(a, b, tx, tz):
    a, b = np.array(a), np.array(b)
    for fn in (iou_bev, iou_3d):
        v = fn(a, b)
        assert 0 <= v <= 1 + 1e-12
        assert v == pytest.approx(fn(b, a), abs=1e-12)  # symmetric
        moved = [0, 0, 0, tx, 0, tz, 0]
        assert fn(a + moved, b + moved) == pytest.approx(v, abs=1e-9)  # translation
        assert fn(a, a) == pytest.approx(1.0, abs=1e-12)
    far = b + [0, 0, 0, 200.0, 0, 0, 0]
    assert iou_bev(a, far) == 0


def test_edges_along_each_other_close_the_boundary_once():
    """Boxes on a quarter-metre grid whose edges run along each other's, one turned by
    1e-16 to 1e-6 rad: the overlap is the same both ways round and the untilted one's to
    within the turn (0.5's clipping left a gap at such corners: up to 0.27 off)."""
    rng = np.random.default_rng(0)
    n = 4000

    def grid():
        return rng.integers(-8, 9, n) * 0.25

    def sides():
        return rng.integers(1, 9, n) * 0.25

    a = np.column_stack([np.ones(n), sides(), sides(), grid() + 16, np.zeros(n), grid(),
                         np.zeros(n)])  # fmt: skip
    turn = 10.0 ** rng.uniform(-16, -6, n) * rng.choice([-1, 1], n)
    b = np.column_stack([np.ones(n), sides(), sides(), grid() + 16, np.zeros(n), grid(), turn])
    untilted = iou_bev(a, b * [1, 1, 1, 1, 1, 1, 0])
    there, back = iou_bev(a, b), iou_bev(b, a)
    np.testing.assert_allclose(there, back, rtol=0, atol=1e-12)
    np.testing.assert_allclose(there, untilted, rtol=0, atol=1e-6)
    assert (untilted > 0).mean() > 0.15  # the overlaps are there to be measured
