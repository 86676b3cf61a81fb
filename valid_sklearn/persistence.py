"""Saved models: a trained verifier and its feature layout in a file that cannot run code.

Files are written with skops and hold only plain containers, numbers, strings and numpy
arrays (the network's weights among them): loading one never unpickles an arbitrary object,
so a crafted file cannot execute anything.
"""

from __future__ import annotations

import platform
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from numbers import Integral
from pathlib import Path

import pandas as pd

from . import __version__
from ._atomic import atomic_file
from ._zip import check_inflation, reproducible
from .pipeline import VaLIDPipeline, make_valid_pipeline
from .rescoring import rescore_detections
from .tables import ValidSklearnWarning

__all__ = ["ModelVersionWarning", "SavedModel"]

FORMAT = "valid_sklearn.SavedModel"
FORMAT_VERSION = 4
#: Versions this release reads: 3 lacks the per-class blend of the final score.
_READABLE_VERSIONS = (3, 4)
#: The one type outside plain data a model file may hold: the tree ensemble's trees (arrays
#: of nodes, rebuilt by skops without running code from the file).
_TRUSTED_TYPES = ("sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",)
#: Libraries whose versions are recorded and compared on load.
_CHECKED = ("valid_sklearn", "scikit-learn", "torch", "skorch")
#: What a model reads as a box's score: the detector's own, or (label-free) its quantile
#: within the outputs given, or the share of them the camera confirms at that quantile.
SCORES = ("own", "quantile", "confirmed")


class ModelVersionWarning(ValidSklearnWarning):
    """A model file written with other library versions than the ones loading it."""


def _versions() -> dict[str, str]:
    import numpy
    import sklearn
    import skorch
    import torch

    return {
        "valid_sklearn": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "pandas": pd.__version__,
        "scikit-learn": sklearn.__version__,
        "torch": torch.__version__,
        "skorch": skorch.__version__,
    }


@dataclass
class SavedModel:
    """A trained verifier and the feature layout it expects, without the training data.

    Attributes
    ----------
    verifier : fitted VaLIDVerifier or HGBVerifier
    camera_names : list of str
        The cameras, in feature-block order.
    feature_names : list of str
    features : dict
        The :class:`~valid_sklearn.FeatureBuilder` settings: ``iou_threshold``,
        ``matched_flag``, ``class_feature``, ``lidar_3d``, ``classes`` and ``normalised``
        (whether image sizes are needed).
    versions : dict of str to str
        Library and dependency versions at training time.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn.persistence import SavedModel
    >>> from valid_sklearn.training import fit_model
    >>> data = load_kitti_val()
    >>> part = data.lidar["pointgnn"]
    >>> part = part[part["frame"].isin(data.frames[:200])]
    >>> model = fit_model(part, {"rgb": data.cameras["fpointnet"]}, data.ground_truth,
    ...                   data.image_sizes, max_iter=20, random_state=0, metrics=("3d",))
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "model.skops"
    >>> model.save(path)
    >>> loaded = SavedModel.load(path)
    >>> loaded.camera_names, loaded.feature_names[-2], type(loaded.verifier).__name__
    (['rgb'], 'rgb_iou', 'HGBVerifier')
    >>> loaded.fusion  # the blend the race chose on the 200 frames
    'Car score**0.5 * p**0.5; rejected demoted'
    >>> 0 < loaded.class_thresholds["Car"] < 0.5  # 0.25% TP loss, out of fold
    True
    >>> loaded.rescore(part, {"yolo": data.cameras["yolo"]}, data.image_sizes)
    Traceback (most recent call last):
    ...
    ValueError: the model was trained with cameras ['rgb'] (in that order); got ['yolo']
    """

    verifier: object
    camera_names: list[str]
    feature_names: list[str]
    features: dict = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=_versions)

    @classmethod
    def from_pipeline(cls, pipe) -> SavedModel:
        """Keep what a fitted :func:`~valid_sklearn.pipeline.make_valid_pipeline` (or a
        fitted :class:`~valid_sklearn.peers.PairFusion`) needs."""
        if not hasattr(pipe, "named_steps"):  # PairFusion reads the tables itself
            return cls(pipe, list(pipe.camera_names_), [], {"classes": list(pipe.class_names_)})
        fb = pipe.named_steps["features"]
        return cls(
            pipe.named_steps["verifier"],
            list(fb.camera_names_),
            [str(n) for n in fb.get_feature_names_out()],
            {
                "iou_threshold": fb.iou_threshold,
                "matched_flag": bool(fb.matched_flag),
                "class_feature": bool(fb.class_feature),
                "lidar_3d": bool(fb.lidar_3d),
                "classes": [str(c) for c in fb.classes_],
                "normalised": fb.image_sizes is not None,
            },
        )

    def with_reference(self, lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame]):
        """This label-free model with a reference of the detector's unlabelled outputs, so
        that it ranks one frame's scores (:class:`~valid_sklearn.FrameVerifier`) as it
        ranks a result set's: :func:`~valid_sklearn.label_free.with_reference`."""
        from .label_free import with_reference

        return with_reference(self, lidar, cameras)

    @property
    def label_free(self) -> bool:
        """Whether the model reads scores ranked within the outputs it is given (``features
        ['scores']`` ``'quantile'`` or ``'confirmed'``, :func:`~valid_sklearn.fit_label_free`)
        rather than the detector's own."""
        return self.features.get("scores", "own") != "own"

    @property
    def threshold(self) -> float:
        """The verifier's threshold (the smallest class threshold when there are several)."""
        return float(self.verifier.threshold_)

    @property
    def fusion(self) -> str:
        """The final-score rule in words, e.g. ``'Car p, Pedestrian score**0.2 * p**0.8;
        rejected demoted'``, with how the image model enters ``p`` where it does (``'; p =
        max(p_3d, 0.85 * p_2d)'``)."""
        v = self.verifier
        if not hasattr(v, "final_scores"):
            return "the pair network's score replaces the LiDAR score"
        rules = v.final_scores()
        named = {c: r for c, r in rules.items() if c}
        if named and set(named) >= set(self.features.get("classes", named)):
            rules = named  # every class the model sees has its own rule
        rule = ", ".join(
            f"{c or 'other classes'} {r}" if len(rules) > 1 or c else r for c, r in rules.items()
        )
        done = {"drop": "dropped", "demote": "demoted", "keep": "kept"}[v.rejected]
        a, k = getattr(v, "weight_2d_", 0.0), getattr(v, "floor_2d_", 0.0)
        p = f"p_3d**{1 - a:g} * p_2d**{a:g}" if a > 0 else "p_3d"
        image = f"; p = max({p}, {k:g} * p_2d)" if k > 0 else (f"; p = {p}" if a > 0 else "")
        return f"{rule}; rejected {done}{image}"

    @property
    def class_thresholds(self) -> dict[str, float]:
        """Threshold per class chosen for a TP-loss target (empty otherwise)."""
        return dict(getattr(self.verifier, "class_thresholds_", {}))

    def pipeline(
        self, lidar: pd.DataFrame, cameras: Mapping[str, pd.DataFrame], image_sizes=None
    ) -> VaLIDPipeline:
        """The fitted pipeline for new camera tables, after checking they fit the model."""
        if list(cameras) != self.camera_names:
            raise ValueError(
                f"the model was trained with cameras {self.camera_names} (in that "
                f"order); got {list(cameras)}"
            )
        if not hasattr(self.verifier, "fuse") or not hasattr(self.verifier, "row_thresholds"):
            return self.verifier.set_params(cameras=dict(cameras))  # PairFusion: fitted as is
        f = self.features
        if f["normalised"] and image_sizes is None:
            raise ValueError(
                "the model was trained on features normalised by image size; expected image sizes"
            )
        pipe = make_valid_pipeline(
            cameras,
            image_sizes,
            iou_threshold=f["iou_threshold"],
            matched_flag=f["matched_flag"],
            verifier=self.verifier,
            class_feature=f["class_feature"],
            lidar_3d=f["lidar_3d"],
        )
        pipe.named_steps["features"].set_params(classes=list(f["classes"])).fit(lidar)
        # its verifier reads scores within a result set: FrameVerifier refuses it (no reference)
        pipe._label_free = self.label_free
        return pipe

    def rescore(
        self, lidar, cameras, image_sizes=None, drop_rejected=None, *, guard=True
    ) -> pd.DataFrame:
        """:func:`~valid_sklearn.rescore_detections` with this model (a label-free model's
        by :func:`~valid_sklearn.label_free.rescore_label_free`, with its ``guard``)."""
        if self.label_free:
            from .label_free import rescore_label_free

            return rescore_label_free(self, lidar, cameras, image_sizes, drop_rejected, guard)
        return rescore_detections(
            self.pipeline(lidar, cameras, image_sizes), lidar, drop_rejected=drop_rejected
        )

    def _payload(self) -> dict:
        arrays = self.verifier._to_arrays()
        rs = arrays["params"].get("random_state")
        if rs is not None and not isinstance(rs, Integral):
            arrays["params"]["random_state"] = None  # a RandomState object is not plain data
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "versions": dict(self.versions),
            "camera_names": list(self.camera_names),
            "feature_names": list(self.feature_names),
            "features": dict(self.features),
            "verifier": arrays,
        }

    def save(self, path) -> None:
        """Write the model (skops format, plain data only), atomically."""
        from skops.io import dumps

        data = reproducible(dumps(self._payload()))
        with atomic_file(path, "wb") as f:
            f.write(data)

    @classmethod
    def load(cls, path) -> SavedModel:
        """Load a model written by :meth:`save`; nothing in the file is executed.

        Only plain containers, numbers, strings and numpy arrays are accepted; any other
        type in the file is refused by name. A model written with other versions of
        valid_sklearn, scikit-learn, torch or skorch loads with a
        :class:`ModelVersionWarning`.
        """
        from skops.io import get_untrusted_types, loads

        from .peers import PairFusion
        from .pipeline import VERIFIERS, build_verifier
        from .verifiers import ClassPartsVerifier

        path = Path(path)
        try:
            _check_regular_file(path)
            if not path.stat().st_size:
                raise ValueError(
                    f"{path}: empty file; expected a model written by 'valid-sklearn fit'"
                )
            check_inflation(path)  # from the declared sizes, before a byte is read whole
            data = path.read_bytes()
            untrusted = [t for t in get_untrusted_types(data=data) if t not in _TRUSTED_TYPES]
            if untrusted:
                raise ValueError(
                    f"{path}: refused, the file holds types that could run code on load "
                    f"({', '.join(untrusted[:3])}); expected a model written by "
                    "'valid-sklearn fit'"
                )
            payload = loads(data, trusted=list(_TRUSTED_TYPES))
        except ValueError:
            raise
        except OSError:
            raise
        except Exception as exc:  # skops raises many kinds for a file that is not its own
            raise ValueError(
                f"{path}: not a valid_sklearn model ({type(exc).__name__}: {exc}); expected a "
                "file written by 'valid-sklearn fit'"
            ) from exc
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            raise ValueError(
                f"{path}: not a valid_sklearn model; expected a file written by "
                "'valid-sklearn fit'"
            )
        version = payload.get("format_version")
        if isinstance(version, int) and not isinstance(version, bool) and version > FORMAT_VERSION:
            raise ValueError(
                f"{path}: model format {version}, written by a newer valid_sklearn release "
                f"(this one reads formats {list(_READABLE_VERSIONS)}); expected the release "
                "that wrote it, or a newer one (pip install -U valid_sklearn)"
            )
        if isinstance(version, bool) or version not in _READABLE_VERSIONS:
            raise ValueError(
                f"{path}: model format {version!r}; expected one of "
                f"{list(_READABLE_VERSIONS)} (retrain with this version)"
            )
        _check_payload_fields(path, payload)
        _check_class_lists(path, payload)
        now, then = _versions(), payload["versions"]
        differ = [f"{k} {then.get(k)} (now {now[k]})" for k in _CHECKED if then.get(k) != now[k]]
        if differ:
            warnings.warn(
                f"{path}: written with {', '.join(differ)}; results may differ",
                ModelVersionWarning,
                stacklevel=2,
            )
        arrays = payload.get("verifier")
        kind = arrays.get("kind", "mlp") if isinstance(arrays, dict) else None
        built = {PairFusion._KIND: PairFusion, ClassPartsVerifier._KIND: ClassPartsVerifier}
        kinds = {**{k: k for k in VERIFIERS}, **built}
        if not isinstance(kind, str) or kind not in kinds:
            raise ValueError(
                f"{path}: field 'verifier.kind': got {kind!r}; expected one of {sorted(kinds)}"
            )
        cls_ = built[kind] if kind in built else type(build_verifier(kind))
        try:
            verifier = cls_._from_arrays(arrays, f"{path}: verifier", format_version=version)
        except (KeyError, TypeError, RuntimeError) as exc:
            raise ValueError(f"{path}: the model's verifier is incomplete ({exc})") from exc
        return cls(
            verifier,
            list(payload["camera_names"]),
            list(payload["feature_names"]),
            dict(payload["features"]),
            dict(then),
        )


def _check_regular_file(path: Path) -> None:
    """A model is a regular file: a FIFO would block forever, a device never end."""
    import os
    import stat

    mode = os.stat(path).st_mode  # OSError (missing) is the caller's one-line message
    if not stat.S_ISREG(mode):
        raise ValueError(
            f"{path}: not a regular file (a pipe, device or folder); expected a model written "
            "by 'valid-sklearn fit'"
        )


def _check_payload_fields(path: Path, payload: dict) -> None:
    """The file's own fields, typed before anything reads them."""
    versions = payload.get("versions")
    if not isinstance(versions, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in versions.items()
    ):
        raise ValueError(
            f"{path}: field 'versions': got a {type(versions).__name__}; expected a dict of "
            "library names to version strings"
        )
    for name in ("camera_names", "feature_names"):
        value = payload.get(name)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"{path}: field '{name}': expected a list of strings")
    if not isinstance(payload.get("features"), dict):
        raise ValueError(f"{path}: field 'features': expected a dict of feature settings")
    scores = payload["features"].get("scores", "own")
    if scores not in SCORES:
        raise ValueError(
            f"{path}: field 'features.scores': got {scores!r}; expected one of "
            f"{', '.join(map(repr, SCORES))}"
        )
    from .label_free._reference import check_reference

    check_reference(path, payload["features"].get("reference"), scores)
    share = payload["features"].get("quantile_share")
    if (scores == "confirmed") != (share is not None) or not (
        share is None
        or (
            isinstance(share, dict)
            and all(
                isinstance(c, str) and isinstance(s, float) and 0 < s <= 1
                for c, s in share.items()
            )
        )
    ):
        raise ValueError(
            f"{path}: field 'features.quantile_share': got {share!r}; expected a dict of class "
            "names to numbers in (0, 1] for a model of confirmed scores, none otherwise"
        )
    limits = payload["features"].get("density_limits", {})
    if not isinstance(limits, dict) or not all(
        isinstance(c, str)
        and isinstance(v, list)
        and len(v) == 2
        and all(isinstance(x, float) and x >= 0 for x in v)
        and v[0] <= v[1]
        for c, v in limits.items()
    ):
        raise ValueError(
            f"{path}: field 'features.density_limits': expected a dict of class names to "
            "[low, high] boxes a frame (0 <= low <= high)"
        )


def _check_class_lists(path: Path, payload: dict) -> None:
    """The classes as ``fit`` writes them: sorted, each once, and the one-hot columns of
    ``feature_names`` those classes in that order (a reordered list would give a box another
    class's one-hot)."""
    features = payload["features"]
    classes = features.get("classes")
    arrays = payload.get("verifier")
    fitted = arrays.get("fitted") if isinstance(arrays, dict) else None
    where = "features.classes"
    if isinstance(fitted, dict) and "class_names_" in fitted:  # the CLOCs-style peer's
        classes, where = fitted["class_names_"], "verifier.fitted.class_names_"
    if classes is None:
        return
    if not isinstance(classes, list) or not all(isinstance(c, str) for c in classes):
        raise ValueError(f"{path}: field '{where}': expected a list of class names")
    if classes != sorted(set(classes)):
        raise ValueError(
            f"{path}: field '{where}': got {classes}; expected the classes sorted, each once, "
            "as 'valid-sklearn fit' writes them"
        )
    one_hot = [
        n.removeprefix("class_") for n in payload["feature_names"] if n.startswith("class_")
    ]
    if features.get("class_feature") and one_hot != classes:
        raise ValueError(
            f"{path}: field 'feature_names': one-hot columns for {one_hot}, but "
            f"'features.classes' is {classes}; expected the same classes in the same order"
        )
