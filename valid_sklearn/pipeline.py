"""FeatureBuilder -> verifier as one estimator on detection tables, frames kept together."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from sklearn.pipeline import Pipeline
from sklearn.utils.validation import has_fit_parameter

from ._defaults import DEFAULT_LIDAR_3D, DEFAULT_MAX_TP_LOSS, DEFAULT_VERIFIER
from ._sklearn_compat import _deprecate_positional_args
from .features import FeatureBuilder

__all__ = [
    "DEFAULT_MAX_TP_LOSS",
    "VERIFIERS",
    "VaLIDPipeline",
    "build_verifier",
    "make_valid_pipeline",
]


class VaLIDPipeline(Pipeline):
    """A :class:`~sklearn.pipeline.Pipeline` that tells its verifier each row's frame and class.

    The detection table holds the frame, class, score and box of every row, but the verifier
    only sees the feature matrix. ``fit`` passes ``groups=X['frame']``, ``classes=X['type']``,
    ``scores=X['score']``, ``heights=X['y2'] - X['y1']`` and the table itself
    (``detections=X``) to the final step when its ``fit`` accepts them, so that early
    stopping and the operating point hold out whole frames and pick one threshold and one
    final score per class (by KITTI AP of the training frames); ``predict`` passes the
    classes on. Everything else is scikit-learn's ``Pipeline``.

    Examples
    --------
    >>> from valid_sklearn.pipeline import make_valid_pipeline
    >>> pipe = make_valid_pipeline({}, verifier="mlp", lr=1e-3)
    >>> type(pipe).__name__, pipe.get_params()["verifier__lr"]
    ('VaLIDPipeline', 0.001)
    """

    #: what the verifier may ask ``fit`` / ``predict`` for -> how the table gives it
    _TABLE_VALUES = {
        "groups": lambda X: X["frame"].astype(str).to_numpy(),
        "classes": lambda X: X["type"].astype(str).to_numpy(),
        "scores": lambda X: X["score"].to_numpy(dtype=np.float64),
        "heights": lambda X: (X["y2"] - X["y1"]).to_numpy(dtype=np.float64),
        "detections": lambda X: X,
    }

    def _table_params(self, X, method: str, names: tuple[str, ...]) -> dict:
        final = self._final_estimator
        if not isinstance(X, pd.DataFrame) or final == "passthrough":
            return {}
        step = self.steps[-1][0]
        params = {}
        for name in names:
            accepts = (
                has_fit_parameter(final, name)
                if method == "fit"
                else name in getattr(final, method).__code__.co_varnames
            )
            try:
                value = self._TABLE_VALUES[name](X) if accepts else None
            except KeyError:  # the table lacks the column: the verifier does without
                value = None
            if value is not None:
                params[name if method != "fit" else f"{step}__{name}"] = value
        return params

    def fit(self, X, y=None, **params):
        """Fit the steps; the verifier gets the frames and classes of ``X``'s rows."""
        names = ("groups", "classes", "scores", "heights", "detections")
        params = {**self._table_params(X, "fit", names), **params}
        return super().fit(X, y, **params)

    def predict(self, X, **params):
        """The verdict of every row, with its class's threshold."""
        return super().predict(X, **{**self._table_params(X, "predict", ("classes",)), **params})


#: ``verifier=`` names of :func:`make_valid_pipeline` -> (module, class)
VERIFIERS = {
    "mlp": (".verifiers._mlp", "VaLIDVerifier"),
    "hgb": (".verifiers._hgb", "HGBVerifier"),
}


def build_verifier(name: str, **params):
    """The verifier called ``name`` (``'mlp'``, ``'hgb'``), built with ``params``.

    Examples
    --------
    >>> from valid_sklearn.pipeline import build_verifier
    >>> type(build_verifier("hgb", max_tp_loss=0.01)).__name__
    'HGBVerifier'
    >>> try:
    ...     build_verifier("hgb", max_epochs=50)
    ... except TypeError as err:
    ...     print(err)
    verifier='hgb' (HGBVerifier) has no parameter 'max_epochs'; it is a parameter of
    verifier='mlp' (VaLIDVerifier)
    """
    import importlib

    if name not in VERIFIERS:
        raise ValueError(f"verifier must be one of {sorted(VERIFIERS)}; got {name!r}")
    module, cls = VERIFIERS[name]  # torch only when the MLP is built
    estimator = getattr(importlib.import_module(module, __package__), cls)
    unknown = sorted(set(params) - set(estimator._get_param_names()))
    if unknown:
        elsewhere = {
            other: getattr(importlib.import_module(m, __package__), c)
            for other, (m, c) in VERIFIERS.items()
            if other != name
        }
        owners = [o for o, e in elsewhere.items() if unknown[0] in e._get_param_names()]
        hint = (
            f"; it is a parameter of verifier={owners[0]!r} ({elsewhere[owners[0]].__name__})"
            if owners
            else ""
        )
        raise TypeError(f"verifier={name!r} ({cls}) has no parameter {unknown[0]!r}{hint}")
    return estimator(**params)


@_deprecate_positional_args(version="0.7")
def make_valid_pipeline(
    cameras: Mapping[str, pd.DataFrame],
    image_sizes=None,
    *,
    iou_threshold=0.5,
    matched_flag: bool = False,
    verifier=None,
    class_feature: bool = True,
    lidar_3d: bool = DEFAULT_LIDAR_3D,
    max_tp_loss: float | None = DEFAULT_MAX_TP_LOSS,
    ground_truth: pd.DataFrame | None = None,
    **verifier_params,
) -> VaLIDPipeline:
    """``VaLIDPipeline([('features', FeatureBuilder(...)), ('verifier', VaLIDVerifier(...))])``.

    The step names make grids read ``verifier__lr``, ``features__iou_threshold``.

    Parameters
    ----------
    cameras, image_sizes, iou_threshold, matched_flag, class_feature
        :class:`~valid_sklearn.FeatureBuilder` parameters.
    lidar_3d : bool, default=True
        FeatureBuilder's LiDAR-side block (range, 3D size, yaw, crowding), on here: with
        the final score chosen by KITTI AP it gained on every shared pair
        (``benchmarks/README.md``). ``False`` is the paper's feature vector.
    verifier : classifier, 'hgb' or 'mlp', default=None
        The final step. ``None`` or ``'hgb'`` builds
        :class:`~valid_sklearn.HGBVerifier` (a gradient-boosted tree ensemble)
        with ``max_tp_loss=max_tp_loss, **verifier_params``; ``'mlp'`` builds
        :class:`~valid_sklearn.VaLIDVerifier` (the paper's MLP) the same way. The ensemble is
        the default: it was ahead of the MLP on every shared LiDAR x camera pair, class and
        difficulty (``benchmarks/README.md``).
    max_tp_loss : float or None, default=DEFAULT_MAX_TP_LOSS
        The verifier's operating point: reject at most this share of the real boxes of each
        class, chosen from out-of-fold predictions on whole frames. ``None``: the fixed
        ``threshold`` (``VaLIDVerifier``'s own default, as ``PAPER_RECIPE`` has it).
    ground_truth : DataFrame or None, default=None
        KITTI labels of the training frames (more frames may be given: each ``fit`` uses
        those of the frames it is fitted on). With them the verifier chooses the final
        score of every class by KITTI AP on out-of-fold frames (``b='auto'``); without,
        the final score is the safe ``score * p**gamma``, and fitting says so.
    **verifier_params
        Parameters of the verifier it builds.

    Examples
    --------
    >>> from valid_sklearn.pipeline import make_valid_pipeline
    >>> pipe = make_valid_pipeline({}, max_tp_loss=0.01)
    >>> pipe.named_steps["verifier"].max_tp_loss
    0.01
    >>> make_valid_pipeline({}).named_steps["verifier"].max_tp_loss  # the default
    0.0025
    """
    if verifier is None or isinstance(verifier, str):
        verifier = build_verifier(
            DEFAULT_VERIFIER if verifier is None else verifier,
            max_tp_loss=max_tp_loss,
            ground_truth=ground_truth,
            **verifier_params,
        )
    elif ground_truth is not None:
        raise TypeError(
            "make_valid_pipeline: ground_truth applies to a verifier it builds (verifier=None, "
            "'mlp' or 'hgb'); set it on the given one (its ground_truth parameter)"
        )
    elif verifier_params:
        raise TypeError(
            f"make_valid_pipeline: verifier parameters {sorted(verifier_params)} apply to a "
            "verifier it builds (verifier=None, 'mlp' or 'hgb'); set them on the given one"
        )
    features = FeatureBuilder(
        dict(cameras),
        image_sizes=image_sizes,
        iou_threshold=iou_threshold,
        matched_flag=matched_flag,
        class_feature=class_feature,
        lidar_3d=lidar_3d,
    )
    return VaLIDPipeline([("features", features), ("verifier", verifier)])
