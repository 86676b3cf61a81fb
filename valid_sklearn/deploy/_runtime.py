"""An exported graph run by onnxruntime behind :class:`~valid_sklearn.FrameVerifier`'s
``verify``: the same inputs, checks and columns, the arithmetic in the graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..frame_columns import frame_columns
from ..frame_reader import FrameReader
from ..rescoring import match_columns
from ..tables import BOX_2D, KittiFormatError, format_problem

__all__ = ["FORMAT", "OnnxFrameVerifier", "read_metadata"]

#: The ``format`` metadata of the graphs :func:`~valid_sklearn.deploy.to_onnx` writes.
FORMAT = "valid_sklearn.frame/1"
_LIDAR_3D = ("h", "w", "l", "x", "y", "z", "ry")
_OUTPUTS = ["p_valid", "accepted", "score", "evidence"]
_ALREADY_A_GRAPH = "OnnxFrameVerifier: already a graph; copy its file"


class OnnxFrameVerifier(FrameReader):
    """:class:`~valid_sklearn.FrameVerifier` over a graph of
    :func:`~valid_sklearn.deploy.to_onnx`, computed by onnxruntime.

    Made by :meth:`FrameVerifier.load <valid_sklearn.FrameVerifier.load>` of an ``.onnx``
    file. :meth:`verify` takes and checks the same inputs and returns the same columns; its
    ``p_valid`` and ``score`` agree with the Python path's to a few units in the last place
    (the runtime's ``exp`` and ``pow`` are not the C library's), ``accepted`` is the same.

    Parameters
    ----------
    path : str or Path
        The graph (protocol buffers: loading it executes nothing).
    image_sizes : DataFrame or dict, default=None
        As FrameVerifier's; ``None``: every call gives ``image_size=`` (for a model whose
        features are normalised by the image size).
    drop_rejected : bool, default=None
        ``None``: the model's rule (its ``rejected`` metadata).
    calibration : DataFrame, default=None
        As FrameVerifier's.
    threads : int, default=1
        onnxruntime's intra-op threads (one frame's work is too small to share).

    Notes
    -----
    The session runs the graph as written (``ORT_DISABLE_ALL``): its nodes are already the
    Python path's formulas, and onnxruntime's default rewrites made a frame 1.08-1.35x
    slower here, with the same outputs bit for bit (every val frame of the shipped
    LiDARs). A C++ caller may keep either setting.

    Attributes
    ----------
    metadata : dict
        The graph's metadata (classes, cameras, feature layout, training summary).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import FrameVerifier, label_detections, make_valid_pipeline
    >>> data = load_kitti_val()
    >>> lidar, cam = data.lidar["ted_s"], data.cameras["yolo"]
    >>> train = lidar[lidar["frame"].isin(data.frames[:150])]
    >>> pipe = make_valid_pipeline({"yolo": cam}, data.image_sizes, max_iter=10,
    ...                            metrics=("3d",), ground_truth=data.ground_truth)
    >>> pipe = pipe.fit(train, label_detections(train, data.ground_truth))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "ted_s.onnx"
    >>> _ = FrameVerifier(pipe).to_onnx(path)
    >>> verifier = FrameVerifier.load(path, image_sizes=data.image_sizes)
    >>> type(verifier).__name__, verifier.camera_names, verifier.metadata["verifier"]
    ('OnnxFrameVerifier', ['yolo'], 'HGBVerifier')
    >>> frame = data.frames[2000]
    >>> boxes = lidar[lidar["frame"] == frame]
    >>> inputs = verifier.inputs(boxes, {"yolo": cam[cam["frame"] == frame]})
    >>> sorted(inputs)[:4], inputs["lidar_boxes"].shape == (len(boxes), 4)
    (['camera0_boxes', 'camera0_classes', 'camera0_scores', 'image_size'], True)
    """

    def __init__(self, path, *, image_sizes=None, drop_rejected=None, calibration=None,
                 threads: int = 1):  # fmt: skip
        import onnx
        import onnxruntime

        path = Path(path)
        try:
            graph = onnx.load_model(path, load_external_data=False)
        except Exception as exc:  # noqa: BLE001 - protobuf's errors have no common type
            raise ValueError(f"{path}: not an ONNX model ({exc})") from None
        meta = read_metadata(graph)
        if meta.get("format") != FORMAT:
            raise ValueError(
                f"{path}, metadata 'format': got {meta.get('format')!r}; expected {FORMAT!r} "
                "(a graph of valid_sklearn.deploy.to_onnx)"
            )
        if drop_rejected is not None and not isinstance(drop_rejected, bool | np.bool_):
            raise TypeError(f"OnnxFrameVerifier: drop_rejected={drop_rejected!r}; expected "
                            "True, False or None (the model's own rule)")  # fmt: skip
        self.metadata = meta
        self.estimator, self.threshold = None, None
        self.drop_rejected = (
            meta["rejected"] == "drop" if drop_rejected is None else bool(drop_rejected)
        )
        self._vocabulary = list(meta["classes"])
        self._code_of = {str(c): k for k, c in enumerate(self._vocabulary)}
        # a label-free model passes other classes through: no class is refused
        label_free = meta.get("training", {}).get("label_free")
        self._label_free = label_free
        classes = np.asarray(self._vocabulary, dtype=str)
        self._classes = classes if meta["class_feature"] and not label_free else None
        self._normalised = meta["normalised"]
        self._cameras = list(meta["cameras"])
        # a label-free model's final score reads ranks, never the detector's own scale
        self._nonnegative = not label_free and (
            meta["fusion"] == "blend" or meta["rejected"] == "demote"
        )
        self._warned: set = set()
        if label_free and label_free["guarded"]:
            _say_guarded(path, label_free)
        if image_sizes is None and self._normalised:
            image_sizes = {}  # no table: every call names its frame's size
        self._read_sizes(image_sizes, calibration)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = int(threads), 1
        # as written: each node is the Python room's formula already, and the runtime's
        # rewrites (layout changes, fusions) only cost a frame's few boxes time
        options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_DISABLE_ALL
        self._session = onnxruntime.InferenceSession(
            graph.SerializeToString(), options, providers=["CPUExecutionProvider"]
        )

    @property
    def classes(self) -> list[str] | None:
        return None if self._classes is None else [str(c) for c in self._classes]

    verify = FrameReader.verify  # the API pages list a class's own members

    def to_onnx(self, path=None):
        raise TypeError(_ALREADY_A_GRAPH)

    def _export_parts(self):
        raise TypeError(_ALREADY_A_GRAPH)

    def _codes(self, types: np.ndarray, cams: list, frame: str) -> list[np.ndarray]:
        """Every LiDAR and camera box's class code: its position in the graph's classes, a
        code past them shared by the boxes of each other class (in sorted order)."""
        lists = [types.tolist(), *(t.tolist() for _, t in cams)]
        code = self._code_of  # a frame's few names: a look-up each beats numpy's calls
        other = {n for names in lists for n in names if n not in code}
        if other:
            if self._classes is not None:
                for pos, name in enumerate(lists[0]):
                    if name in other:
                        raise KittiFormatError(format_problem(
                            f"frame {frame}, lidar row {pos}", "type", types[pos],
                            f"a class seen in fit ({', '.join(self._vocabulary)})"))  # fmt: skip
            first = len(self._vocabulary)
            code = {**code, **{n: first + k for k, n in enumerate(sorted(other))}}
        return [np.array([code[n] for n in names], dtype=np.int64) for names in lists]

    def inputs(self, lidar, cameras=None, *, frame=None, image_size=None) -> dict:
        """The graph's inputs for one frame, as :meth:`verify` gives them to onnxruntime:
        what a C++ caller hands over (see the user guide, "Deploying VaLID").

        Parameters
        ----------
        lidar, cameras, frame, image_size
            As :meth:`verify`'s.

        Returns
        -------
        inputs : dict of str to ndarray
        """
        frame = self._frame(lidar, frame)
        if self._calibration is not None:
            lidar = self._placed(lidar, frame, image_size)
        columns, types = frame_columns(lidar, frame, "lidar")
        cams = self._camera_columns(cameras, frame)
        return self._graph_inputs(columns, types, cams, frame, image_size)

    def _graph_inputs(self, columns, types, cams, frame, image_size) -> dict:
        n = len(types)
        score = columns["score"]
        if self._nonnegative and (score < 0).any():
            pos = int(np.flatnonzero(score < 0)[0])
            raise ValueError(
                f"frame {frame}, lidar row {pos}: score {float(score[pos])!r}; the model's "
                "final score needs non-negative LiDAR scores"
            )
        codes = self._codes(types, cams, frame)
        size = self._image_size(frame, image_size) if self._normalised else np.ones(2)
        feeds = {
            "lidar_boxes": _stack(columns, BOX_2D, n),
            "lidar_scores": np.ascontiguousarray(score, dtype=np.float64),
            "lidar_classes": codes[0],
            "lidar_3d": _stack(columns, _LIDAR_3D, n),
            "image_size": np.asarray(size, dtype=np.float64),
        }
        for k, ((cols, _), code) in enumerate(zip(cams, codes[1:])):
            feeds[f"camera{k}_boxes"] = _stack(cols, BOX_2D, len(code))
            feeds[f"camera{k}_scores"] = np.ascontiguousarray(cols["score"], dtype=np.float64)
            feeds[f"camera{k}_classes"] = code
        return feeds

    def _rescore(self, columns: dict, types: np.ndarray, cams: list, frame: str, image_size):
        if self._label_free:
            from ..label_free import say_passed_once

            say_passed_once(types, self._label_free["verified"], self._warned, stacklevel=4)
        feeds = self._graph_inputs(columns, types, cams, frame, image_size)
        p, accepted, fused, evidence = self._session.run(_OUTPUTS, feeds)
        out = {
            "score_lidar": columns["score"],
            "p_valid": p,
            "accepted": accepted,
            "score": fused,
            "distance": np.hypot(columns["x"], columns["z"]),
        }
        if self.metadata.get("evidence", True):  # the CLOCs-style peer's graph has none
            out.update(match_columns(self._cameras, evidence, len(types)))
        return out


def read_metadata(graph) -> dict:
    """The metadata of a graph :func:`to_onnx` wrote, decoded (JSON values as Python).

    Parameters
    ----------
    graph : onnx.ModelProto
        E.g. ``onnx.load("model.onnx")``.

    Returns
    -------
    metadata : dict
        See the user guide, "Deploying VaLID".

    Examples
    --------
    >>> import onnx
    >>> from valid_sklearn.deploy import read_metadata
    >>> graph = onnx.helper.make_model(onnx.helper.make_graph([], "g", [], []))
    >>> onnx.helper.set_model_props(graph, {"format": "valid_sklearn.frame/1",
    ...                                     "classes": '["Car", "Pedestrian"]'})
    >>> read_metadata(graph)
    {'format': 'valid_sklearn.frame/1', 'classes': ['Car', 'Pedestrian']}
    """
    out = {}
    for prop in graph.metadata_props:
        try:
            out[prop.key] = json.loads(prop.value)
        except ValueError:
            out[prop.key] = prop.value
    return out


def _say_guarded(path, label_free: dict) -> None:
    import warnings

    from ..tables import ValidSklearnWarning

    density = label_free["boxes_per_frame"]
    said = ", ".join(f"{c} ({density[c]:.1f} boxes a frame)" for c in label_free["guarded"])
    warnings.warn(
        f"{path}: the label-free model's guard keeps the detector's scores of {said}: its "
        "reference lies outside what the model was trained on",
        ValidSklearnWarning,
        stacklevel=4,
    )


def _stack(columns: dict, names, n: int) -> np.ndarray:
    if not n:
        return np.zeros((0, len(names)))
    return np.array([columns[c] for c in names], dtype=np.float64).T.copy()
