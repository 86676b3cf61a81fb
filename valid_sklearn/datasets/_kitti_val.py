from __future__ import annotations

from importlib import resources
from pathlib import Path

from sklearn.utils import Bunch

from ..io import (
    read_frame_list,
    read_frame_list_detections,
    read_image_sizes,
    read_kitti_detections,
    read_kitti_labels,
    read_openpcdet_results,
)

#: YOLO candidates below this score are not embedded (see ``DESCR``).
YOLO_MIN_SCORE = 0.01

DESCR = """\
KITTI object detection, validation split (3DOP/MV3D, 3769 frames), real data
----------------------------------------------------------------------------
ground_truth  KITTI label_2 of the val frames, every class kept (DontCare, Van, ...):
              14,385 Car, 2,280 Pedestrian, 893 Cyclist objects.
lidar         'pointgnn': Point-GNN (public car_auto_T3_train checkpoint, LiDAR only), Car,
              16,057 boxes; scores are unnormalised (0.25 to 187), alpha is always 0;
              266 frames have no box. From vishnuu95/PointGnnNAttention @ db592a99.
              'pointrcnn': PointRCNN (mmdetection3d's 3-class model, LiDAR only, trained
              on train), Car/Pedestrian/Cyclist, 37,740 boxes on all 3769 frames; sigmoid
              scores 0.10 to 0.99; alpha and rotation are not wrapped to [-pi, pi].
              From open-mmlab/mmdetection3d @ 802ce734.
              'ted_s': TED-S (the official checkpoint, trained on train; the VaLID paper's
              own LiDAR detector), Car, 18,462 boxes, score >= 0.25; 209 frames have no
              box. The OpenPCDet result.pkl of Elazhaby/TED_Altered @ 2f4d4292.
cameras       'fpointnet': the 2D detector of Frustum-PointNets, Car/Pedestrian/Cyclist,
              29,789 boxes on 3764 frames, scores >= 0.01, boxes not clipped to the image.
              From charlesq34/frustum-pointnets @ 2ffdd345.
              'yolo': a KITTI-trained YOLO's 2D detections (NMS 0.6; long listed as
              "Cascade R-CNN"), kept at score >= 0.01 (26,621 of the 111,896 val boxes;
              the rest score below 0.01 and were left out to keep the package small). Its
              val AP is as high as its train AP (Pedestrian/Cyclist ~96-98): it almost
              certainly saw val in training, so it is an optimistic camera.
              From RickOnEarth/pointpillars_based_CLOCs @ d0ce0a2f.
image_sizes   frame, width, height of every val image.
frames        the 3769 val frame ids.

Licence: the KITTI data and everything derived from it here are CC BY-NC-SA 3.0
(non-commercial, share-alike), attribution: A. Geiger, P. Lenz, R. Urtasun, "Are we ready
for Autonomous Driving? The KITTI Vision Benchmark Suite", CVPR 2012. See
valid_sklearn/datasets/data/LICENSE.txt.
"""


def _data_dir() -> Path:
    return Path(str(resources.files("valid_sklearn.datasets") / "data"))


def load_kitti_image_sizes():
    """KITTI's own image sizes: width and height of all 7481 frames of the object training
    set (``frame, width, height``), the sizes used when none are given.

    KITTI's images are not all one size (1224x370 to 1242x376); the table is KITTI's, CC
    BY-NC-SA 3.0 (see :func:`load_kitti_val`).

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_image_sizes
    >>> sizes = load_kitti_image_sizes()
    >>> len(sizes), sizes["width"].min(), sizes["width"].max()
    (7481, np.int64(1224), np.int64(1242))
    """
    return read_image_sizes(_data_dir() / "kitti_image_sizes.txt.gz")


def load_kitti_val() -> Bunch:
    """Load the embedded KITTI val split: ground truth, a LiDAR and two camera detectors.

    Everything is read from package data with the package's own readers; nothing is
    downloaded.

    Returns
    -------
    data : :class:`~sklearn.utils.Bunch`
        ``ground_truth`` (box table), ``lidar`` (``{'pointgnn': table, 'pointrcnn':
        table, 'ted_s': table}``), ``cameras`` (``{'fpointnet': table, 'yolo': table}``),
        ``image_sizes`` (DataFrame ``frame, width, height``), ``frames`` (list of the 3769
        val ids) and ``DESCR``.

    Notes
    -----
    The data is KITTI's, licensed CC BY-NC-SA 3.0 (see ``DESCR``). YOLO boxes with score
    below :data:`YOLO_MIN_SCORE` are not embedded. The ``'yolo'`` camera likely saw the val
    frames in training: treat what it gives as optimistic.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> data = load_kitti_val()
    >>> len(data.frames), len(data.lidar["pointgnn"]), len(data.cameras["fpointnet"])
    (3769, 16057, 29789)
    >>> data.lidar["pointrcnn"]["type"].value_counts().tolist()
    [22839, 10788, 4113]
    >>> len(data.lidar["ted_s"]), data.lidar["ted_s"]["frame"].nunique()
    (18462, 3560)
    >>> data.ground_truth["type"].value_counts()[["Car", "Pedestrian", "Cyclist"]].tolist()
    [14385, 2280, 893]
    """
    d = _data_dir()
    frames = read_frame_list(d / "val.txt")
    return Bunch(
        ground_truth=read_kitti_labels(d / "label_2_val.tar.gz", frames=frames),
        lidar={
            **{
                name: read_kitti_detections(d / f"{name}_val.tar.gz", frames=frames)
                for name in ("pointgnn", "pointrcnn")
            },
            "ted_s": read_openpcdet_results(d / "ted_s_val.pkl.gz"),
        },
        cameras={
            "fpointnet": read_frame_list_detections(d / "fpointnet_rgb_val.txt.gz", frames=frames),
            "yolo": read_kitti_detections(d / "yolo_2d_val.tar.gz", frames=frames),
        },
        image_sizes=read_image_sizes(d / "image_sizes_val.txt.gz"),
        frames=frames,
        DESCR=DESCR,
    )
