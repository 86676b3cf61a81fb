"""Real data shipped with the package (KITTI val, CC BY-NC-SA 3.0)."""

from ._kitti_val import YOLO_MIN_SCORE, load_kitti_image_sizes, load_kitti_val

__all__ = ["YOLO_MIN_SCORE", "load_kitti_image_sizes", "load_kitti_val"]
