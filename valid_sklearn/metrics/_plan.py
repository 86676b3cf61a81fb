"""What one evaluation computes: the (class, metric, difficulty, stratum) rows asked for,
the matchings behind them, and what the detections allow (the devkit evaluates only what was
detected)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ._devkit import DIFFICULTIES
from ._frames import _type_codes


@dataclass
class _Plan:
    """What one evaluation computes: the requested rows and the matchings behind them.

    A unit ``(class, metric, difficulty, aos, stratum)`` is one count of one matching; AOS
    matches exactly as 2D does, so a 2D unit with ``aos`` gives both curves. ``stratum`` is
    an index into ``strata`` (``None`` without strata).
    """

    classes: list[str]
    jobs: list[tuple[str, str, int, int | None]]
    units: list[tuple[str, str, int, bool, int | None]]
    geometric: list[str]
    strata: list[str] | None = None


def detection_flags(det: pd.DataFrame, classes: Sequence[str]) -> dict:
    """What the detections allow: per class and metric, and whether AOS is defined."""
    return {
        "wanted": _evaluated_classes(det, classes),
        "alpha_finite": bool(np.isfinite(det["alpha"].to_numpy()).all()),
        "n_det": len(det),
    }


def merge_flags(parts: Sequence[dict]) -> dict:
    """Flags of a whole table from those of its chunks."""
    first = parts[0]["wanted"]
    wanted = {
        cls: {m: any(p["wanted"][cls][m] for p in parts) for m in first[cls]} for cls in first
    }
    return {
        "wanted": wanted,
        "alpha_finite": all(p["alpha_finite"] for p in parts),
        "n_det": sum(p["n_det"] for p in parts),
    }


def make_plan(
    flags: dict, classes: Sequence[str], metrics: Sequence[str], strata: list[str] | None = None
) -> _Plan:
    """What is computed: the (class, metric, difficulty, stratum) rows the detections allow
    (``flags``: :func:`detection_flags`, merged over chunks), and the units that compute them
    (2D and AOS share one)."""
    compute_aos = flags["alpha_finite"] and flags["n_det"] > 0
    levels = [None] if strata is None else list(range(len(strata)))
    jobs = []
    for cls in classes:
        for m in metrics:
            wanted = flags["wanted"][cls]
            if (wanted["2d"] and compute_aos) if m == "aos" else wanted[m]:
                jobs.extend((cls, m, d, s) for d in range(len(DIFFICULTIES)) for s in levels)
    asked = set(jobs)
    units = []
    for cls, m, d, s in jobs:
        both = (cls, "2d", d, s) in asked and (cls, "aos", d, s) in asked
        if m == "aos" and both:
            continue  # computed with 2D
        units.append((cls, m, d, m == "aos" or (m == "2d" and both), s))
    geometric = [m for m in ("bev", "3d") if any(j[1] == m for j in jobs)]
    return _Plan(list(classes), jobs, units, geometric, strata)


def _evaluated_classes(det: pd.DataFrame, classes: Sequence[str]) -> dict[str, dict[str, bool]]:
    """Which metrics each class gets: the devkit evaluates only what was detected."""
    (typ,), names = _type_codes(det["type"])
    x, y, z = (det[c].to_numpy() for c in ("x", "y", "z"))
    h, w, l = (det[c].to_numpy() for c in ("h", "w", "l"))
    ground = np.isfinite(x) & np.isfinite(z) & (w > 0) & (l > 0)
    box3d = ground & np.isfinite(y) & (h > 0)
    out = {}
    for cls in classes:
        mine = typ == names.get(cls.lower(), -1)
        out[cls] = {
            "2d": bool((mine & (det["x1"].to_numpy() >= 0)).any()),
            "bev": bool((mine & ground).any()),
            "3d": bool((mine & box3d).any()),
        }
    return out
