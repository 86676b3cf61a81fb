"""The official devkit's vocabulary, defined once: classes, metrics, difficulty limits,
overlaps, neighbouring classes, recall positions, and the checks of a request against them."""

from __future__ import annotations

from collections.abc import Iterable

from ..tables import KittiFormatError

__all__ = [
    "CLASSES",
    "DIFFICULTIES",
    "MAX_OCCLUSION",
    "MAX_TRUNCATION",
    "METRICS",
    "MIN_HEIGHT",
    "MIN_OVERLAP",
    "N_SAMPLE_PTS",
    "NEIGHBOUR_CLASS",
    "check_frames",
    "check_gt_columns",
    "check_request",
]

CLASSES: tuple[str, ...] = ("Car", "Pedestrian", "Cyclist")
METRICS: tuple[str, ...] = ("2d", "bev", "3d", "aos")
DIFFICULTIES: tuple[str, ...] = ("easy", "moderate", "hard")
#: Minimum 2D box height in pixels, maximum occlusion level and truncation per difficulty.
MIN_HEIGHT: tuple[int, ...] = (40, 25, 25)
MAX_OCCLUSION: tuple[int, ...] = (0, 1, 2)
MAX_TRUNCATION: tuple[float, ...] = (0.15, 0.3, 0.5)
#: Overlap a match must exceed (strictly), per class, the same for 2D, BEV and 3D.
MIN_OVERLAP: dict[str, float] = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}
#: Ground-truth classes that neither count nor penalise a detection of the key class.
NEIGHBOUR_CLASS: dict[str, str] = {"Car": "Van", "Pedestrian": "Person_sitting"}
#: Ground-truth columns the difficulties are read from.
_GT_DIFFICULTY = ("truncated", "occluded")
N_SAMPLE_PTS = 41
R40 = slice(1, N_SAMPLE_PTS)
R11 = slice(0, N_SAMPLE_PTS, 4)
RESULT_COLUMNS = [
    "class",
    "metric",
    "difficulty",
    "ap_r11",
    "ap_r40",
    "n_gt",
    "tp",
    "fp",
    "fn",
    "precision",
]


def check_gt_columns(columns) -> None:
    """Ground truth must say how truncated and occluded objects are."""
    missing = [c for c in _GT_DIFFICULTY if c not in columns]
    if missing:  # without them every object would count as easy
        raise KittiFormatError(
            f"ground_truth: missing column(s) {', '.join(map(repr, missing))}; expected KITTI "
            "labels with truncation and occlusion (they set the difficulty of each object)"
        )


def check_frames(frames: Iterable[str] | None, gt_frames: Iterable[str]) -> set[str]:
    """The evaluated frames: all the ground truth knows, or those asked for (all known)."""
    known = set(gt_frames)
    if frames is None:
        return known
    asked = {str(f) for f in frames}
    unknown = sorted(asked - known)
    if unknown:
        raise KittiFormatError(
            f"frames: frame {unknown[0]} ({len(unknown)} in all) has no ground truth; "
            "expected frames the ground-truth table knows"
        )
    return asked


def check_request(classes, metrics) -> tuple[list[str], list[str]]:
    """Classes and metrics as lists, each among the devkit's."""
    classes = list(CLASSES if classes is None else classes)
    metrics = list(metrics)
    for cls in classes:
        if cls not in CLASSES:
            raise KittiFormatError(f"classes: got {cls!r}; expected one of {', '.join(CLASSES)}")
    for m in metrics:
        if m not in METRICS:
            raise KittiFormatError(f"metrics: got {m!r}; expected one of {', '.join(METRICS)}")
    return classes, metrics
