"""The VaLID verifier: a small MLP, trained with skorch, behind a scikit-learn classifier."""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
import torch
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.multiclass import check_classification_targets, type_of_target
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data
from skorch import NeuralNetBinaryClassifier
from skorch.callbacks import Callback

from ._progress import progress_bar

__all__ = ["VaLIDVerifier"]

_PREDICT_BATCH = 65536
# float64: cheap for a network this small, and weighted fits then equal repeated rows to
# the last digit, whatever the order rows are summed in
_DTYPE = torch.float64


class MLP(torch.nn.Module):
    """Three linear layers with ReLU between them, one logit out (sigmoid at predict time)."""

    def __init__(self, n_features: int, hidden_sizes: tuple[int, ...] = (64, 32)):
        super().__init__()
        sizes = [n_features, *hidden_sizes]
        layers: list[torch.nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
        layers.append(torch.nn.Linear(sizes[-1], 1))
        self.layers = torch.nn.Sequential(*layers).to(_DTYPE)

    def forward(self, X: torch.Tensor, sample_weight: torch.Tensor | None = None) -> torch.Tensor:
        return self.layers(X).squeeze(-1)


class _TensorBatches:
    """Mini-batches sliced from tensors already in memory.

    skorch's default DataLoader collates every batch row by row, which costs more than the
    step itself for a network this small.
    """

    def __init__(
        self,
        X: torch.Tensor,
        y: torch.Tensor | None,
        w: torch.Tensor | None,
        batch_size: int,
        generator: torch.Generator | None,
    ):
        self.X, self.y, self.w = X, y, w
        self.batch_size = batch_size
        self.generator = generator

    def __iter__(self):
        n = len(self.X)
        order = torch.randperm(n, generator=self.generator) if self.generator is not None else None
        for start in range(0, n, self.batch_size):
            idx = (
                slice(start, start + self.batch_size)
                if order is None
                else order[start : start + self.batch_size]
            )
            batch = {"X": self.X[idx]}
            if self.w is not None:
                batch["sample_weight"] = self.w[idx]
            yield batch, (self.y[idx] if self.y is not None else None)

    def __len__(self):
        return -(-len(self.X) // self.batch_size)


class _Net(NeuralNetBinaryClassifier):
    """skorch's binary classifier with pre-built batches and weighted BCE."""

    def __init__(self, *args, generator: torch.Generator | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.generator = generator

    def get_iterator(self, dataset, training=False):
        X, y = dataset.X, dataset.y
        w = X.get("sample_weight") if isinstance(X, dict) else None
        X = X["X"] if isinstance(X, dict) else X
        return _TensorBatches(
            torch.as_tensor(X),
            None if y is None else torch.as_tensor(y),
            None if w is None else torch.as_tensor(w),
            self.batch_size if training else _PREDICT_BATCH,
            self.generator if training else None,
        )

    def get_loss(self, y_pred, y_true, X=None, training=False):
        loss = super().get_loss(y_pred, y_true, X=X, training=training)  # per row
        if isinstance(X, dict) and "sample_weight" in X:
            w = X["sample_weight"].to(loss.dtype)
            return (loss * w).sum() / w.sum().clamp_min(torch.finfo(loss.dtype).tiny)
        return loss.mean()


class _EpochBar(Callback):
    """A tqdm bar over epochs; quiet when stderr is not a terminal."""

    def on_train_begin(self, net, **kwargs):
        self.bar_ = progress_bar(total=net.max_epochs, desc="VaLID training", leave=False)

    def on_epoch_end(self, net, **kwargs):
        self.bar_.update()

    def on_train_end(self, net, **kwargs):
        self.bar_.close()


class VaLIDVerifier(ClassifierMixin, BaseEstimator):
    """Says whether a LiDAR box is real, from its VaLID feature vector.

    A 3-layer ReLU MLP that outputs a logit, trained by skorch's
    :class:`~skorch.NeuralNetBinaryClassifier` with binary cross-entropy in which the
    positive class weighs ``pos_weight`` (the paper's class weight 1:10), Adam, ``lr=1e-4``,
    50 epochs. Inputs are standardised inside the estimator, so raw LiDAR scores (Point-GNN's
    run from 0.25 to 187) and normalised box coordinates train together.

    Parameters
    ----------
    hidden_sizes : tuple of int, default=(64, 32)
        Widths of the two hidden layers.
    lr : float, default=1e-4
        Adam learning rate.
    max_epochs : int, default=50
    batch_size : int, default=64
    pos_weight : float, default=10.0
        Weight of positives in the loss relative to negatives.
    threshold : float, default=0.5
        ``predict`` says "real" when ``p >= threshold``; rescoring drops the rest.
    standardize : bool, default=True
        Centre and scale every feature with the (weighted) training mean and deviation.
    random_state : int, RandomState instance or None, default=None
        Seeds weight initialisation and batch order: the same seed gives the same
        probabilities on the CPU.
    device : str, default='cpu'
        Torch device of the network.
    verbose : int, default=0
        1 shows skorch's epoch table.

    Attributes
    ----------
    classes_ : ndarray of shape (2,)
    net_ : skorch.NeuralNetBinaryClassifier
        The trained network; ``net_.history`` holds the training loss per epoch.
    mean_ : ndarray of shape (n_features,)
        Feature means removed before the network.
    scale_ : ndarray of shape (n_features,)
        Feature deviations divided out before the network.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Only when ``X`` had string column names.

    See Also
    --------
    FeatureBuilder : Makes the feature vectors.
    rescore_detections : Applies the fitted verifier to a detection table.

    Notes
    -----
    There is no internal validation split: a row-level split would leak frames. Use
    :class:`~sklearn.model_selection.GroupKFold` over frames to validate. A progress bar
    over epochs shows on a terminal; ``VALID_SKLEARN_PROGRESS=0`` silences it (``1`` forces
    it), as it does every bar of the package.

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn import VaLIDVerifier
    >>> rng = np.random.RandomState(0)
    >>> X = rng.normal(size=(400, 3))
    >>> y = (X[:, 0] + 0.3 * rng.normal(size=400) > 0).astype(int)
    >>> clf = VaLIDVerifier(lr=1e-2, max_epochs=20, pos_weight=1.0, random_state=0).fit(X, y)
    >>> clf.score(X, y) > 0.9
    True
    >>> clf.predict_proba(X[:2]).shape
    (2, 2)
    """

    _parameter_constraints: dict = {
        "hidden_sizes": [tuple, list],
        "lr": [Interval(Real, 0, None, closed="neither")],
        "max_epochs": [Interval(Integral, 1, None, closed="left")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "pos_weight": [Interval(Real, 0, None, closed="neither")],
        "threshold": [Interval(Real, 0, 1, closed="both")],
        "standardize": ["boolean"],
        "random_state": ["random_state"],
        "device": [StrOptions({"cpu", "cuda", "mps"}), str],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        hidden_sizes=(64, 32),
        lr=1e-4,
        max_epochs=50,
        batch_size=64,
        pos_weight=10.0,
        threshold=0.5,
        standardize=True,
        random_state=None,
        device="cpu",
        verbose=0,
    ):
        self.hidden_sizes = hidden_sizes
        self.lr = lr
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.pos_weight = pos_weight
        self.threshold = threshold
        self.standardize = standardize
        self.random_state = random_state
        self.device = device
        self.verbose = verbose

    def _build_net(self, n_features: int, seed: int) -> _Net:
        generator = torch.Generator().manual_seed(seed)
        return _Net(
            MLP,
            module__n_features=n_features,
            module__hidden_sizes=tuple(int(h) for h in self.hidden_sizes),
            criterion=torch.nn.BCEWithLogitsLoss,
            criterion__pos_weight=torch.tensor(float(self.pos_weight), dtype=_DTYPE),
            criterion__reduction="none",
            optimizer=torch.optim.Adam,
            lr=self.lr,
            max_epochs=self.max_epochs,
            batch_size=self.batch_size,
            train_split=None,
            device=self.device,
            verbose=self.verbose,
            callbacks=None if self.verbose else [("progress", _EpochBar())],
            generator=generator,
        )

    def _scaled(self, X: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((X - self.mean_) / self.scale_, dtype=_DTYPE)

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, sample_weight=None):
        """Train the network.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Feature vectors (from :class:`FeatureBuilder`).
        y : array-like of shape (n_samples,)
            Two classes; the larger label (e.g. 1) is the "real box" class.
        sample_weight : array-like of shape (n_samples,), default=None
            Per-row loss weights, e.g. 0 for boxes the evaluation ignores anyway.

        Returns
        -------
        self : VaLIDVerifier
        """
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        y_type = type_of_target(y, input_name="y", raise_unknown=True)
        if y_type != "binary":
            raise ValueError(
                "Only binary classification is supported. The type of the target is "
                f"{y_type}. VaLIDVerifier tells real boxes (the larger label) from false ones."
            )
        self.classes_, y_index = np.unique(y, return_inverse=True)
        if len(self.classes_) != 2:
            raise ValueError(
                f"VaLIDVerifier needs both classes in y to train; got only one class: "
                f"{self.classes_.tolist()}"
            )
        sw = _check_sample_weight(sample_weight, X, dtype=np.float64)
        if self.standardize:
            self.mean_ = np.average(X, axis=0, weights=sw)
            scale = np.sqrt(np.average((X - self.mean_) ** 2, axis=0, weights=sw))
            self.scale_ = np.where(scale > 0, scale, 1.0)
        else:
            self.mean_, self.scale_ = np.zeros(X.shape[1]), np.ones(X.shape[1])
        seed = int(check_random_state(self.random_state).randint(np.iinfo(np.int32).max))
        net = self._build_net(X.shape[1], seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            net.initialize()
            inputs = {"X": self._scaled(X)}
            if sample_weight is not None:
                inputs["sample_weight"] = torch.as_tensor(sw, dtype=_DTYPE)
            net.partial_fit(inputs, torch.as_tensor(y_index, dtype=_DTYPE))
        self.net_ = net
        return self

    def predict_proba(self, X) -> np.ndarray:
        """Probability of each class, ``[:, 1]`` being "real box".

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        proba : ndarray of shape (n_samples, 2)
        """
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        proba = self.net_.predict_proba({"X": self._scaled(X)})
        return np.asarray(proba, dtype=np.float64)

    def predict(self, X) -> np.ndarray:
        """``classes_[1]`` where ``p >= threshold``, else ``classes_[0]``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        y : ndarray of shape (n_samples,)
        """
        check_is_fitted(self)
        return self.classes_[(self.predict_proba(X)[:, 1] >= self.threshold).astype(int)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        tags.non_deterministic = self.device != "cpu"
        return tags
