"""3D boxes as the camera sees them, through the frame's calibration: LiDAR-frame boxes into
KITTI's camera frame (:func:`lidar_to_camera`), a camera-frame box's 2D box in the image
(:func:`image_boxes`), and a table's missing 2D boxes filled (:func:`with_image_boxes`).

For a detector that writes 3D boxes only (OpenPCDet's ``boxes_lidar``, mmdetection3d's
``LiDARInstance3DBoxes``): the VaLID features need the LiDAR box's 2D box. The code lives
beside the readers that use it (:mod:`valid_sklearn.io._projection`).
"""

from .io._projection import (
    LIDAR_ORIGINS,
    NEAR_PLANE,
    image_boxes,
    lidar_to_camera,
    with_image_boxes,
)

__all__ = ["LIDAR_ORIGINS", "NEAR_PLANE", "image_boxes", "lidar_to_camera", "with_image_boxes"]
