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
    return {
        "lidar": lidar,
        "camera": camera,
        "verified": verified,
        "own_score": ~verified | guarded,
    }
