"""One frame as a picture: image plane and bird's-eye view, with what VaLID did to it."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ..geometry import bev_corners, iou_2d
from ..tables import BOX_2D, BOX_3D

__all__ = ["FrameDisplay"]

#: Ground-truth classes drawn (others, Van or Misc, are drawn as "other labels").
_EVALUATED = ("Car", "Pedestrian", "Cyclist")
_STYLE = {
    "gt": {"color": "tab:green", "lw": 2.0, "ls": "-"},
    "other": {"color": "0.6", "lw": 1.0, "ls": "-"},
    "kept": {"color": "tab:blue", "lw": 1.6, "ls": "-"},
    "rejected": {"color": "tab:red", "lw": 1.6, "ls": "--"},
    "camera": {"color": "tab:orange", "lw": 1.2, "ls": ":"},
}
_LABELS = {
    "gt": "ground truth",
    "other": "other labels (Van, DontCare, ...)",
    "kept": "LiDAR box kept (p)",
    "rejected": "LiDAR box rejected (p)",
    "camera": "matched camera box",
}


class FrameDisplay:
    """One frame in the image plane and in bird's-eye view (the verifier's verdicts on it).

    The left panel draws the 2D boxes on the frame's image size: ground truth, the LiDAR
    boxes the verifier kept and those it rejected, each with its ``p``, and the camera boxes
    that match a LiDAR box (same class, 2D IoU >= ``iou_threshold``). The right panel draws
    the same LiDAR boxes and the ground truth as rotated footprints seen from above (camera
    x to the right, z forward).

    Parameters
    ----------
    frame : str
    rescored : DataFrame
        :func:`~valid_sklearn.rescore_detections` output with ``drop_rejected=False``
        (``p_valid`` and ``accepted`` columns), any frames.
    ground_truth : DataFrame
    cameras : dict of str to DataFrame, default=None
    image_size : tuple of (width, height), default=(1242, 375)
    iou_threshold : float, default=0.5

    Attributes
    ----------
    axes_ : ndarray of two matplotlib Axes
    figure_ : matplotlib Figure

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import pandas as pd
    >>> from valid_sklearn.report import FrameDisplay
    >>> box = {"frame": "000001", "type": "Car", "x1": 100.0, "y1": 150.0, "x2": 200.0,
    ...        "y2": 220.0, "h": 1.5, "w": 1.6, "l": 3.9, "x": 1.0, "y": 1.7, "z": 15.0,
    ...        "ry": 0.2}
    >>> gt = pd.DataFrame([box])
    >>> det = pd.DataFrame([{**box, "score": 0.9, "p_valid": 0.8, "accepted": True}])
    >>> disp = FrameDisplay("000001", det, gt).plot()
    >>> [t.get_text() for t in disp.axes_[0].texts]
    ['0.80']
    """

    def __init__(
        self,
        frame: str,
        rescored: pd.DataFrame,
        ground_truth: pd.DataFrame,
        cameras: Mapping[str, pd.DataFrame] | None = None,
        image_size: tuple[float, float] = (1242, 375),
        iou_threshold: float = 0.5,
    ):
        self.frame = frame
        self.rescored = rescored
        self.ground_truth = ground_truth
        self.cameras = cameras
        self.image_size = image_size
        self.iou_threshold = iou_threshold

    @classmethod
    def from_detections(
        cls,
        rescored,
        ground_truth,
        frame: str,
        cameras=None,
        image_sizes: pd.DataFrame | None = None,
        axes=None,
    ):
        """Look up the frame's image size and plot (see the class parameters)."""
        size = (1242, 375)
        if image_sizes is not None:
            row = image_sizes[image_sizes["frame"].astype(str) == str(frame)]
            if len(row):
                size = (float(row["width"].iloc[0]), float(row["height"].iloc[0]))
        return cls(frame, rescored, ground_truth, cameras, size).plot(axes=axes)

    def _of_frame(self, table: pd.DataFrame) -> pd.DataFrame:
        return table[(table["frame"].astype(str) == str(self.frame)).to_numpy()]

    def _matched_camera_boxes(self, det: pd.DataFrame) -> pd.DataFrame:
        parts = []
        for name, cam in (self.cameras or {}).items():
            cam = self._of_frame(cam)
            if not len(cam) or not len(det):
                continue
            iou = iou_2d(cam[list(BOX_2D)].to_numpy()[:, None], det[list(BOX_2D)].to_numpy()[None])
            same = cam["type"].to_numpy()[:, None] == det["type"].to_numpy()[None]
            hit = ((iou >= self.iou_threshold) & same).any(axis=1)
            parts.append(cam[hit].assign(camera=name))
        return pd.concat(parts) if parts else pd.DataFrame(columns=[*BOX_2D, "camera"])

    def plot(self, axes=None):
        """Draw on two ``axes`` (a new figure when None); returns self."""
        import matplotlib.pyplot as plt
        from matplotlib.lines import Line2D
        from matplotlib.patches import Polygon, Rectangle

        if axes is None:
            _, axes = plt.subplots(1, 2, figsize=(15, 4.6), width_ratios=[2.2, 1])
        img, bev = np.asarray(axes).ravel()[:2]
        det = self._of_frame(self.rescored)
        gt = self._of_frame(self.ground_truth)
        own = gt["type"].isin(_EVALUATED).to_numpy()
        kinds = [("other", gt[~own]), ("gt", gt[own]), ("camera", self._matched_camera_boxes(det))]
        kinds += [("kept", det[det["accepted"].to_numpy()])]
        kinds += [("rejected", det[~det["accepted"].to_numpy()])]
        for kind, rows in kinds:
            st = _STYLE[kind]
            for x1, y1, x2, y2 in rows[list(BOX_2D)].to_numpy():
                img.add_patch(
                    Rectangle(
                        (x1, y1),
                        x2 - x1,
                        y2 - y1,
                        fill=False,
                        ec=st["color"],
                        lw=st["lw"],
                        ls=st["ls"],
                    )
                )
            if kind in ("kept", "rejected"):
                for (x1, y1, *_), p in zip(rows[list(BOX_2D)].to_numpy(), rows["p_valid"]):
                    img.text(x1, y1 - 2, f"{p:.2f}", color=st["color"], fontsize=7, va="bottom")
            if kind == "camera":
                continue
            boxes = rows[list(BOX_3D)].to_numpy(dtype=float)
            boxes = boxes[np.isfinite(boxes).all(axis=1)]
            for corners in bev_corners(boxes) if len(boxes) else []:
                bev.add_patch(
                    Polygon(
                        corners, closed=True, fill=False, ec=st["color"], lw=st["lw"], ls=st["ls"]
                    )
                )
            if kind in ("kept", "rejected"):
                ok = np.isfinite(rows[list(BOX_3D)].to_numpy(dtype=float)).all(axis=1)
                for (x, z), p in zip(rows.loc[ok, ["x", "z"]].to_numpy(), rows.loc[ok, "p_valid"]):
                    bev.text(x, z, f"{p:.2f}", color=st["color"], fontsize=7, ha="center")
        w, h = self.image_size
        img.set(xlim=(0, w), ylim=(h, 0), title=f"frame {self.frame}: image plane", aspect="equal")
        img.set_xlabel("x (px)")
        bev.set(
            xlabel="x (m), camera right",
            ylabel="z (m), forward",
            aspect="equal",
            title="bird's-eye view",
        )
        bev.autoscale_view()
        xs = np.r_[det["x"].dropna(), gt.loc[own, "x"].dropna(), -10, 10]
        zs = np.r_[det["z"].dropna(), gt.loc[own, "z"].dropna(), 0, 20]
        bev.set(xlim=(xs.min() - 3, xs.max() + 3), ylim=(min(0, zs.min()) - 2, zs.max() + 4))
        bev.grid(alpha=0.3)
        handles = [
            Line2D(
                [],
                [],
                color=_STYLE[k]["color"],
                lw=_STYLE[k]["lw"],
                ls=_STYLE[k]["ls"],
                label=_LABELS[k],
            )
            for k in _STYLE
        ]
        img.legend(handles=handles, fontsize="x-small", loc="lower right", ncols=2, framealpha=0.8)
        self.axes_, self.figure_ = np.array([img, bev]), img.figure
        return self
