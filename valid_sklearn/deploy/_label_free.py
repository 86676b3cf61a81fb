"""A label-free model's part of the graph: a frame's scores ranked among the stored
reference's (a lookup, as :func:`~valid_sklearn.label_free.quantiles_against`), and the
boxes it leaves with their own scores (classes it or its reference lacks, classes its guard
keeps)."""

from __future__ import annotations

import numpy as np


def lookup(by_class: dict, vocabulary: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per class code (the vocabulary's, then one for any other class): its sorted reference
    scores padded with +inf (codes x longest), how many, and whether it has any."""
    width = max([len(v) for v in by_class.values()] + [1])
    scores = np.full((len(vocabulary) + 1, width), np.inf)
    counts = np.ones(len(vocabulary) + 1)
    has = np.zeros(len(vocabulary) + 1, dtype=np.int64)
    for i, name in enumerate(vocabulary):
        if name in by_class:
            v = np.asarray(by_class[name], dtype=np.float64)
            scores[i, : len(v)], counts[i], has[i] = v, len(v), 1
    return scores, counts, has


def quantiles(g, scores: str, codes: str, table, per_class) -> str:
    """``(#reference < s + #reference <= s) / (2 n)`` of every score among its class's
    reference scores: the same integers and the same one division as numpy's."""
    sorted_scores, counts, _ = table
    index = per_class(g, codes, np.arange(len(counts), dtype=np.int64))
    rows = g.op("Gather", g.const(sorted_scores), index, axis=0)  # (N, longest)
    s = g.unsqueeze(scores, 1)
    axis = g.const([1], np.int64)
    below = g.op("ReduceSum", g.op("Cast", g.op("Less", rows, s), to=11), axis, keepdims=0)
    upto = g.op("ReduceSum", g.op("Cast", g.op("LessOrEqual", rows, s), to=11), axis,
                keepdims=0)  # fmt: skip
    n = g.op("Gather", g.const(2.0 * counts), index, axis=0)
    return g.op("Div", g.op("Add", below, upto), n)


def curve_lookup(curves: dict, share: dict, vocabulary: list[str]) -> tuple[np.ndarray, ...]:
    """Per class code (last: any other class) its confirmation curve's knots padded with
    +inf (quantiles) and its last rate (rates), the index of its last knot, and its share of
    the quantile (0 for a class without a curve, passed through)."""
    width = max([len(c[0]) for c in curves.values()] + [1])
    knots = np.full((len(vocabulary) + 1, width), np.inf)
    knots[:, 0] = 0.0  # a class without a curve (passed through): one knot, kept finite
    rates = np.zeros((len(vocabulary) + 1, width))
    last = np.zeros(len(vocabulary) + 1, dtype=np.int64)
    shares = np.zeros(len(vocabulary) + 1)
    for i, name in enumerate(vocabulary):
        if name in curves and name in share:
            shares[i] = share[name]
            q, r = (np.asarray(v, dtype=np.float64) for v in curves[name])
            knots[i, : len(q)], rates[i, : len(q)], rates[i, len(q) :] = q, r, r[-1]
            last[i] = len(q) - 1
    return knots, rates, last, shares


def confirmed(g, q: str, codes: str, table, per_class) -> str:
    """``(1 - share) * rate + share * q`` with the class's share, the rate read off the
    class's curve between its knots as ``numpy.interp`` reads it (the end rates outside, the
    knot's own rate on it)."""
    knots, rates, last, share = table
    index = per_class(g, codes, np.arange(len(last), dtype=np.int64))
    xs = g.op("Gather", g.const(knots), index, axis=0)  # (N, longest)
    ys = g.op("Gather", g.const(rates), index, axis=0)
    qq = g.unsqueeze(q, 1)
    one = g.const([[1]], np.int64)
    upto = g.op("ReduceSum", g.op("Cast", g.op("LessOrEqual", xs, qq), to=7),
                g.const([1], np.int64), keepdims=1)  # fmt: skip
    j = g.op("Sub", upto, one)  # the knot at or below q: -1 below the first
    end = g.unsqueeze(g.op("Gather", g.const(last, np.int64), index, axis=0), 1)
    j0 = g.op("Max", g.op("Min", j, end), g.const([[0]], np.int64))
    j1 = g.op("Min", g.op("Add", j0, one), end)
    x0, y0 = (g.op("GatherElements", t, j0, axis=1) for t in (xs, ys))
    x1, y1 = (g.op("GatherElements", t, j1, axis=1) for t in (xs, ys))
    dx = g.op("Sub", x1, x0)  # 0 at the last knot: a branch not taken, kept finite
    dx = g.where(g.op("Greater", dx, g.const(0.0)), dx, g.const(1.0))
    slope = g.op("Div", g.op("Sub", y1, y0), dx)
    between = g.op("Add", g.op("Mul", slope, g.op("Sub", qq, x0)), y0)
    on_knot = g.op("Or", g.op("Equal", x0, qq), g.op("GreaterOrEqual", j, end))
    below = g.op("Less", j, g.const([[0]], np.int64))
    rate = g.where(g.op("Or", on_knot, below), y0, between)  # below: j0 = 0, the first rate
    rate = g.op("Squeeze", rate, g.const([1], np.int64))
    keep = g.op("Gather", g.const(1 - share), index, axis=0)  # 1 - share, as numpy's
    own = g.op("Gather", g.const(share), index, axis=0)
    return g.op("Add", g.op("Mul", keep, rate), g.op("Mul", own, q))


def flag(g, codes: str, values: np.ndarray, per_class) -> str:
    """A per-class 0/1 of ``values`` (last: any other class) as a bool per box."""
    return g.op("Equal", per_class(g, codes, np.asarray(values, dtype=np.int64)),
                g.const(1, np.int64))  # fmt: skip


def camera(g, k: int, tables: dict, per_class, no_class: int) -> dict:
    """Camera ``k``'s scores ranked among the reference's, and its class codes with the
    classes the reference's camera never wrote made a code that never matches."""
    code = f"camera{k}_classes"
    known = flag(g, code, tables["camera"][2], per_class)
    return {
        "cscore": quantiles(g, f"camera{k}_scores", code, tables["camera"], per_class),
        "ccode": g.where(known, code, g.const(no_class, np.int64)),
    }


def tables(parts: dict, vocabulary: list[str]) -> dict:
    """What the graph of a label-free model needs of its reference (the parts of
    :func:`~valid_sklearn.frame_reader.saved_reference`): the LiDAR and camera lookups, and
    which codes keep their own score."""
    reference = parts["reference"]
    lidar, camera = lookup(reference["lidar"], vocabulary), lookup(reference["camera"],
                                                                   vocabulary)  # fmt: skip
    verified = np.array([c in set(parts["known"]) for c in vocabulary] + [False])
    guarded = np.array([c in set(parts["guarded"]) for c in vocabulary] + [False])
    out = {
        "lidar": lidar,
        "camera": camera,
        "verified": verified,
        "own_score": ~verified | guarded,
    }
    if "confirmation" in reference:  # a model of confirmed scores
        out["confirmation"] = curve_lookup(reference["confirmation"], parts["share"], vocabulary)
    return out
