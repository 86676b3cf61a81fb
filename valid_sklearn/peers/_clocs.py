"""Late fusion from LiDAR-camera box pairs, following CLOCs, as a scikit-learn estimator.

CLOCs (Pang, Morris and Radha, "CLOCs: Camera-LiDAR Object Candidates Fusion for 3D
Object Detection", IROS 2020) scores every pair of a LiDAR box and a camera box of the same
class and frame that overlap in the image, runs a small network over the pairs and
max-pools its logits over the camera boxes of each LiDAR box: the pooled logit *replaces*
the LiDAR score. :class:`PairFusion` does this on the package's detection tables, for any
detector and any number of cameras, trained with skorch.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
import pandas as pd
import torch
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import GroupShuffleSplit
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from skorch.callbacks import LRScheduler

from .._pairs import same_key_pair_blocks
from .._sklearn_compat import _check_sample_weight, _fit_context
from ..tables import validate_table
from ..verifiers._constraints import Number
from ..verifiers._nn import (
    frame_early_stopping,
    torch_threads,
)
from ._pair_features import box_distance, pair_features, pair_matrix
from ._pair_net import _DTYPE, _Boxes, _PairModule, _PairNet

__all__ = ["PairFusion"]


class PairFusion(ClassifierMixin, BaseEstimator):
    """A new score for every LiDAR box from its pairs with camera boxes, following CLOCs.

    For each LiDAR box the pairs with every overlapping camera box of its class
    (:func:`pair_features`) go through a small network (CLOCs' 1x1 convolutions, 18, 36,
    36 wide, ReLU); the largest pair logit is the box's fused logit and ``sigmoid`` of it
    its new score, which *replaces* the LiDAR score (nothing is dropped unless
    ``threshold`` asks for it). Training follows CLOCs: sigmoid focal loss (gamma 2, alpha
    0.25) normalised by the positives, AdamW with a one-cycle schedule (max lr 3e-3, weight
    decay 0.01). Unlike CLOCs it takes any detector's saved boxes and any number of
    cameras (their pairs pooled together, a one-hot per camera), one network for every
    class (a one-hot per class), the LiDAR score standardised (detectors' score scales
    differ), and early stopping on held-out *frames*.

    Parameters
    ----------
    cameras : dict of str to DataFrame
        Camera box tables covering the frames to score.
    hidden_sizes : tuple of int, default=(18, 36, 36)
    lr : float, default=3e-3
        The one-cycle schedule's peak learning rate.
    weight_decay : float, default=0.01
    max_epochs : int, default=30
    batch_size : int, default=256
        LiDAR boxes per step (with all their pairs).
    focal_gamma : float, default=2.0
    focal_alpha : float, default=0.25
    early_stopping : bool, default=True
        Hold out ``validation_fraction`` of the frames and keep the best epoch.
    validation_fraction : float, default=0.15
    n_iter_no_change : int, default=5
    threshold : float, default=0.0
        Boxes whose new score is below it are rejected (0: none).
    random_state : int, RandomState instance or None, default=None
    n_threads : int or None, default=1

    Attributes
    ----------
    classes_ : ndarray of shape (2,)
    class_names_ : list of str
        Object classes with a one-hot column.
    camera_names_ : list of str
    score_mean_, score_scale_ : float
        Standardisation of the LiDAR score.
    net_ : skorch.NeuralNet
    n_epochs_, best_epoch_ : int
    threshold_ : float
    n_features_in_ : int
        Columns of a pair row.

    See Also
    --------
    VaLIDVerifier : VaLID's verifier, which keeps the LiDAR score and rejects boxes.

    Examples
    --------
    >>> from valid_sklearn.datasets import load_kitti_val
    >>> from valid_sklearn import label_detections
    >>> from valid_sklearn.peers import PairFusion
    >>> data = load_kitti_val()
    >>> lidar = data.lidar["pointgnn"]
    >>> part = lidar[lidar["frame"].isin(data.frames[:300])]
    >>> fusion = PairFusion({"rgb": data.cameras["fpointnet"]}, max_epochs=3, random_state=0)
    >>> p = fusion.fit(part, label_detections(part, data.ground_truth)).predict_proba(part)
    >>> p.shape, fusion.n_features_in_
    ((1261, 2), 6)
    """

    _parameter_constraints: dict = {
        "cameras": [dict],
        "hidden_sizes": [tuple, list],
        "lr": [Number(Real, 0, None, closed="neither")],
        "weight_decay": [Number(Real, 0, None, closed="left")],
        "max_epochs": [Number(Integral, 1, None, closed="left")],
        "batch_size": [Number(Integral, 1, None, closed="left")],
        "focal_gamma": [Number(Real, 0, None, closed="left")],
        "focal_alpha": [Number(Real, 0, 1, closed="both")],
        "early_stopping": ["boolean"],
        "validation_fraction": [Number(Real, 0, 1, closed="neither")],
        "n_iter_no_change": [Number(Integral, 1, None, closed="left")],
        "threshold": [Number(Real, 0, 1, closed="both")],
        "random_state": ["random_state"],
        "n_threads": [Number(Integral, 1, None, closed="left"), None],
    }
    #: what :func:`~valid_sklearn.rescore_detections` does with boxes below ``threshold``
    rejected = "drop"

    def __init__(
        self,
        cameras,
        hidden_sizes=(18, 36, 36),
        lr=3e-3,
        weight_decay=0.01,
        max_epochs=30,
        batch_size=256,
        focal_gamma=2.0,
        focal_alpha=0.25,
        early_stopping=True,
        validation_fraction=0.15,
        n_iter_no_change=5,
        threshold=0.0,
        random_state=None,
        n_threads=1,
    ):
        self.cameras = cameras
        self.hidden_sizes = hidden_sizes
        self.lr = lr
        self.weight_decay = weight_decay
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.focal_gamma = focal_gamma
        self.focal_alpha = focal_alpha
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.threshold = threshold
        self.random_state = random_state
        self.n_threads = n_threads

    def _pairs(self, X: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        pairs, owner = pair_features(X, self.cameras)
        return self._network_rows(pairs, owner, X["type"].astype(str).to_numpy()), owner

    def _network_rows(self, pairs: np.ndarray, owner: np.ndarray, types: np.ndarray):
        """Pair features -> the network's rows: the LiDAR score standardised, the class of
        the pair's LiDAR box one-hot."""
        pairs[:, 1] = (pairs[:, 1] - self.score_mean_) / self.score_scale_
        onehot = types[owner][:, None] == np.asarray(self.class_names_)[None, :]
        return np.hstack([pairs, onehot.astype(float)])

    def _build_net(self, n_features: int, n_steps: int, seed: int, valid) -> _PairNet:
        from skorch.helper import predefined_split

        callbacks = [
            (
                "one_cycle",
                LRScheduler(
                    policy=torch.optim.lr_scheduler.OneCycleLR,
                    max_lr=self.lr,
                    total_steps=max(n_steps, 1),
                    step_every="batch",
                ),
            )
        ]
        if valid is not None:
            callbacks.append(frame_early_stopping(self.n_iter_no_change))
        return _PairNet(
            _PairModule,
            module__n_features=n_features,
            module__hidden_sizes=tuple(int(h) for h in self.hidden_sizes),
            criterion=torch.nn.Identity,  # the focal loss lives in get_loss
            optimizer=torch.optim.AdamW,
            optimizer__weight_decay=self.weight_decay,
            lr=self.lr,
            max_epochs=self.max_epochs,
            batch_size=self.batch_size,
            train_split=None if valid is None else predefined_split(valid),
            callbacks=callbacks,
            verbose=0,
            generator=torch.Generator().manual_seed(seed),
            focal_gamma=self.focal_gamma,
            focal_alpha=self.focal_alpha,
        )

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X: pd.DataFrame, y, sample_weight=None, groups=None):
        """Train the pair network on a LiDAR box table.

        Parameters
        ----------
        X : DataFrame
            LiDAR box table.
        y : array-like of shape (n_boxes,)
            1 for real boxes (e.g. :func:`~valid_sklearn.label_detections`).
        sample_weight : array-like of shape (n_boxes,), default=None
            E.g. :func:`pair_fusion_weights` (CLOCs ignores boxes between its negative and
            positive overlaps).
        groups : array-like of shape (n_boxes,), default=None
            Frames of the rows, for early stopping (``X['frame']`` when None).

        Returns
        -------
        self : PairFusion
        """
        X = validate_table(X, require_score=True, name="X")
        y = np.asarray(y)
        if y.shape != (len(X),):
            raise ValueError(f"PairFusion.fit: y has shape {y.shape}; expected ({len(X)},)")
        self.classes_, y = np.unique(y, return_inverse=True)
        if len(self.classes_) != 2:
            raise ValueError(
                f"PairFusion needs both classes in y to train; got {self.classes_.tolist()}"
            )
        w = _check_sample_weight(sample_weight, np.zeros((len(X), 1)), dtype=np.float64)
        groups = X["frame"].astype(str).to_numpy() if groups is None else np.asarray(groups)
        self.camera_names_ = list(self.cameras)
        self.class_names_ = sorted(map(str, pd.unique(X["type"])))
        score = X["score"].to_numpy()
        self.score_mean_ = float(score.mean())
        self.score_scale_ = float(score.std()) or 1.0
        pairs, owner = self._pairs(X)
        self.n_features_in_ = pairs.shape[1]
        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max - 64))
        fit_rows, valid = np.arange(len(X)), None
        if self.early_stopping and len(np.unique(groups)) >= 2:
            split = GroupShuffleSplit(1, test_size=self.validation_fraction, random_state=seed)
            fit_rows, val_rows = next(split.split(X, y, groups))
            valid = self._dataset(pairs, owner, y, w, val_rows)
        train = self._dataset(pairs, owner, y, w, fit_rows)
        n_steps = self.max_epochs * -(-len(fit_rows) // self.batch_size)
        with torch_threads(self.n_threads), torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net_ = self._build_net(pairs.shape[1], n_steps, seed, valid)
            self.net_.initialize()
            self.net_.partial_fit(train, None)
        history = self.net_.history
        self.n_epochs_ = len(history)
        best = [h["epoch"] for h in history if h.get("valid_loss_best")]
        self.best_epoch_ = int(best[-1]) if best else self.n_epochs_
        self.threshold_ = float(self.threshold)
        return self

    @staticmethod
    def _dataset(pairs, owner, y, w, rows) -> _Boxes:
        """The boxes ``rows`` with their pairs (owners renumbered)."""
        renumber = np.full(len(y), -1)
        renumber[rows] = np.arange(len(rows))
        mine = renumber[owner] >= 0
        return _Boxes(pairs[mine], renumber[owner[mine]], y[rows], w[rows])

    def decision_function(self, X: pd.DataFrame) -> np.ndarray:
        """The fused logit of every LiDAR box."""
        check_is_fitted(self)
        X = validate_table(X, require_score=True, name="X")
        if list(self.cameras) != list(self.camera_names_):
            raise ValueError(
                f"PairFusion was fitted with cameras {list(self.camera_names_)}; got "
                f"{list(self.cameras)} (the same cameras, in that order, are expected)"
            )
        self._check_classes(pd.unique(X["type"]), "X, column 'type'")
        if not len(X):
            return np.zeros(0)
        pairs, owner = pair_features(X, self.cameras)
        return self._pooled_logits(pairs, owner, X["type"].astype(str).to_numpy())

    def _check_classes(self, types, where: str) -> None:
        """Refuse boxes of a class the network has no one-hot column for."""
        unknown = sorted(set(map(str, types)) - set(self.class_names_))
        if unknown:
            raise ValueError(
                f"{where}: class {unknown[0]!r} ({len(unknown)} in all) was not among "
                f"the fitted classes {list(self.class_names_)}; expected boxes of those"
            )

    def _pooled_logits(self, pairs: np.ndarray, owner: np.ndarray, types: np.ndarray):
        """The fused logit of every box from its pair features (shared with the per-frame
        path)."""
        rows = self._network_rows(pairs, owner, types)
        with torch_threads(self.n_threads):
            return self.net_.module_.predict_logits(rows, owner, len(types))

    def _array_scores(self, lidar: dict, types: np.ndarray, cameras: list, key, where):
        """The new score of every box from plain arrays (the per-frame path): ``lidar``'s
        ``box``, ``score``, ``x`` and ``z``, every box's class and (frame, class) integer
        ``key``; per camera ``(box, score, key)`` in the same coding; ``where``: row
        position -> how an error names that row."""
        known = np.isin(types, self.class_names_)
        if not known.all():
            self._check_classes(np.unique(types), f"{where(int(np.argmin(known)))}, field 'type'")
        if not len(types):
            return np.zeros(0)
        blocks = []
        for box, score, camera_key in cameras:
            pairs = list(same_key_pair_blocks(key, camera_key, None))
            i, j = pairs[0] if pairs else (np.zeros(0, np.int64), np.zeros(0, np.int64))
            blocks.append((box, score, i, j))
        dist = box_distance(lidar["x"], lidar["z"])
        pairs, owner = pair_matrix(lidar["box"], lidar["score"], dist, blocks)
        return self.new_score(self._pooled_logits(pairs, owner, types))

    @staticmethod
    def new_score(logit: np.ndarray) -> np.ndarray:
        """``sigmoid(fused logit)``: the box's new score."""
        return 1.0 / (1.0 + np.exp(-logit))

    def predict_proba(self, X: pd.DataFrame) -> np.ndarray:
        """``[1 - s, s]`` with ``s = sigmoid(fused logit)``, the box's new score."""
        s = self.new_score(self.decision_function(X))
        return np.column_stack([1 - s, s])

    def predict(self, X: pd.DataFrame) -> np.ndarray:
        """``classes_[1]`` where the new score reaches ``threshold_``."""
        return self.classes_[(self.predict_proba(X)[:, 1] >= self.threshold_).astype(int)]

    def fuse(self, scores, p, classes=None, accepted=None) -> np.ndarray:
        """The new score replaces the LiDAR score (CLOCs)."""
        return np.asarray(p, dtype=np.float64)

    # --------------------------------------------------------------- model files
    _KIND = "pair_fusion"
    _FITTED = (
        "classes_",
        "class_names_",
        "camera_names_",
        "score_mean_",
        "score_scale_",
        "n_features_in_",
        "n_epochs_",
        "best_epoch_",
        "threshold_",
    )

    def _to_arrays(self) -> dict:
        """The fitted state as plain types and arrays (the cameras are not kept)."""
        check_is_fitted(self)
        params = {k: v for k, v in self.get_params().items() if k != "cameras"}
        params["hidden_sizes"] = [int(h) for h in self.hidden_sizes]
        state = self.net_.module_.state_dict()
        return {
            "kind": self._KIND,
            "params": params,
            "fitted": {name: getattr(self, name) for name in self._FITTED},
            "weights": {k: v.detach().cpu().numpy() for k, v in state.items()},
        }

    @classmethod
    def _from_arrays(cls, arrays, where: str = "verifier", format_version: int = 4) -> PairFusion:
        """Rebuild a fitted fusion from :meth:`_to_arrays`, every field checked first."""
        from .. import _schema

        arrays = _schema.fields(
            arrays, where, ("kind", "params", "fitted", "weights"), ("params", "fitted", "weights")
        )
        names = [n for n in cls._get_param_names() if n != "cameras"]
        params = _schema.fields(arrays["params"], f"{where} params", names)
        params = _schema.machine_threads(params)
        if "hidden_sizes" in params:
            params["hidden_sizes"] = tuple(params["hidden_sizes"])
        self = cls(cameras={}, **params)
        try:
            self._validate_params()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where} params: {exc}") from exc
        f = _schema.fields(arrays["fitted"], f"{where} fitted", cls._FITTED, cls._FITTED)
        at = f"{where} fitted, field"
        for name in ("class_names_", "camera_names_"):
            value = f[name]
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ValueError(f"{at} '{name}': got {value!r}; expected a list of names")
            setattr(self, name, list(value))
        self.classes_ = np.asarray(f["classes_"])
        if self.classes_.shape != (2,):
            raise ValueError(f"{at} 'classes_': expected the two class labels")
        self.score_mean_ = _schema.number(f["score_mean_"], f"{at} 'score_mean_'", -1e12, 1e12)
        self.score_scale_ = _schema.number(f["score_scale_"], f"{at} 'score_scale_'", 1e-12, 1e12)
        n = 4 + len(self.camera_names_) + len(self.class_names_)
        if _schema.count(f["n_features_in_"], f"{at} 'n_features_in_'") != n:
            raise ValueError(f"{at} 'n_features_in_': got {f['n_features_in_']!r}; expected {n}")
        self.n_features_in_ = n
        for name in ("n_epochs_", "best_epoch_"):
            setattr(self, name, _schema.count(f[name], f"{at} '{name}'", 0, 10**9))
        self.threshold_ = _schema.number(f["threshold_"], f"{at} 'threshold_'", 0.0, 1.0)
        sizes = [n, *(int(h) for h in self.hidden_sizes), 1]
        arrays_ = _schema.layer_weights(arrays["weights"], f"{where} weights", sizes)
        tensors = {k: torch.as_tensor(v, dtype=_DTYPE) for k, v in arrays_.items()}
        self.net_ = self._build_net(n, 1, 0, None)
        self.net_.initialize()
        self.net_.module_.load_state_dict(tensors, strict=True)
        return self

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False  # a box table, not a numeric matrix
        tags.input_tags.string = True
        tags.input_tags.categorical = True
        tags.classifier_tags.multi_class = False
        return tags
