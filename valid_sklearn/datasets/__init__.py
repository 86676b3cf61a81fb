"""Real data shipped with the package (KITTI val, CC BY-NC-SA 3.0)."""

from ._kitti_val import CASCADE_MIN_SCORE, load_kitti_val

__all__ = ["CASCADE_MIN_SCORE", "load_kitti_val"]
