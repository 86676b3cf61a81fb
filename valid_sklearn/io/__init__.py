"""Files -> box tables: one module per format family, one box-table schema for all.

* :mod:`valid_sklearn.io._archive`: folders, ``.zip`` and ``.tar.gz`` read once, with
  bounds on what compressed data may unpack to;
* :mod:`valid_sklearn.io._text`: the one-buffer text parser behind the KITTI-format
  readers, frame ids and split files;
* :mod:`valid_sklearn.io._kitti`: KITTI label and result files, the one-list 2D format of
  Frustum-PointNets, image sizes, and the KITTI writer;
* :mod:`valid_sklearn.io._coco`: COCO-style detection results JSON (reader and writer);
* :mod:`valid_sklearn.io._yolo`: YOLO text results (normalised ``class cx cy w h conf``);
* :mod:`valid_sklearn.io._images`: image sizes from PNG / JPEG headers;
* :mod:`valid_sklearn.io._calib`: KITTI calibration files (``P2``, ``R0_rect``,
  ``Tr_velo_to_cam`` of every frame);
* :mod:`valid_sklearn.io._projection`: 3D boxes through them, for detectors that write 3D
  boxes only (public as :mod:`valid_sklearn.projection`);
* :mod:`valid_sklearn.io._openpcdet`: OpenPCDet / mmdetection3d KITTI result pickles,
  read with a restricted unpickler (:mod:`valid_sklearn.io._unpickle`) that admits only
  numpy arrays and plain containers.

:func:`read_detections` reads any of them by one name (``PATH`` or ``FORMAT:PATH``, as the
command line names its inputs).

Every reader returns the schema of :mod:`valid_sklearn.tables` and names the file, line or
record, and field of the first problem in a :class:`~valid_sklearn.tables.KittiFormatError`.
"""

from ..tables import KittiFormatError
from ._any import FORMATS, detection_format, read_detections, split_format
from ._calib import read_kitti_calibration
from ._coco import read_coco_detections, write_coco_detections
from ._images import read_image_folder_sizes
from ._kitti import (
    DEFAULT_CLASS_MAP,
    PLACEHOLDERS,
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
    write_kitti_detections,
)
from ._openpcdet import read_openpcdet_results, write_openpcdet_results
from ._text import read_frame_list
from ._yolo import read_yolo_detections

__all__ = [
    "DEFAULT_CLASS_MAP",
    "FORMATS",
    "KittiFormatError",
    "PLACEHOLDERS",
    "detection_format",
    "read_coco_detections",
    "read_detections",
    "read_frame_list",
    "read_frame_list_detections",
    "read_image_folder_sizes",
    "read_image_sizes",
    "read_kitti_calibration",
    "read_kitti_detections",
    "read_kitti_labels",
    "read_openpcdet_results",
    "read_yolo_detections",
    "split_format",
    "write_coco_detections",
    "write_kitti_detections",
    "write_openpcdet_results",
]
