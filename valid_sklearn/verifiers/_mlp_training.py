"""How :class:`~valid_sklearn.VaLIDVerifier` trains and runs its network: the inputs
through their quantiles and standardised, skorch's net built from the parameters, early
stopping on held-out frames, predictions in blocks of one shape."""

from __future__ import annotations

import numpy as np
import torch
from scipy.special import expit
from sklearn.model_selection import GroupShuffleSplit
from skorch.dataset import Dataset
from skorch.helper import predefined_split

from ._nn import (
    _DTYPE,
    MLP,
    PREDICT_BLOCK,
    _EpochBar,
    _Net,
    block_forward,
    exact_forward,
    frame_early_stopping,
    plain_layers,
)
from ._tabular import TabularMLP

__all__ = ["MLPTraining"]

#: ``early_stopping='auto'`` holds out frames from this many rows on.
_AUTO_EARLY_STOPPING = 1000


class MLPTraining:
    """The network's training and prediction, for :class:`~valid_sklearn.VaLIDVerifier`
    (whose parameters and fitted scaling these methods read)."""

    def _build_net(self, n_features: int, seed: int, valid: Dataset | None) -> _Net:
        callbacks = [] if self.verbose else [("progress", _EpochBar())]
        if valid is not None:
            callbacks.append(frame_early_stopping(self.n_iter_no_change))
        tabular = {}
        if self._tabular():
            tabular = {
                "module__embedding": self.embedding,
                "module__bins": self.bins_,
                "module__ensemble_size": self.ensemble_size,
            }
        return _Net(
            TabularMLP if tabular else MLP,
            module__n_features=n_features,
            module__hidden_sizes=self._check_hidden_sizes(),
            **tabular,
            criterion=torch.nn.BCEWithLogitsLoss,
            criterion__pos_weight=torch.tensor(float(self.pos_weight), dtype=_DTYPE),
            criterion__reduction="none",
            optimizer=torch.optim.Adam,
            lr=self.lr,
            max_epochs=self.max_epochs,
            batch_size=self.batch_size,
            train_split=None if valid is None else predefined_split(valid),
            device=self.device,
            verbose=self.verbose,
            callbacks=callbacks,
            generator=torch.Generator().manual_seed(seed),
        )

    def _ranked(self, X: np.ndarray) -> np.ndarray:
        """Features through their training quantiles to [0, 1] (ties to their mid-rank,
        as scikit-learn's QuantileTransformer does); unchanged without ``quantiles``."""
        q = getattr(self, "quantiles_", None)
        if q is None:
            return X
        ref = np.linspace(0, 1, len(q))
        out = np.empty_like(X, dtype=np.float64)
        for j in range(X.shape[1]):  # a loop over features, each vectorised over rows
            up = np.interp(X[:, j], q[:, j], ref)
            down = -np.interp(-X[:, j], -q[::-1, j], -ref[::-1])
            out[:, j] = 0.5 * (up + down)
        return out

    def _scaled(self, X: np.ndarray) -> torch.Tensor:
        return torch.as_tensor((self._ranked(X) - self.mean_) / self.scale_, dtype=_DTYPE)

    @staticmethod
    def _inputs(X: torch.Tensor, w: np.ndarray | None) -> dict:
        return {"X": X} if w is None else {"X": X, "sample_weight": torch.as_tensor(w)}

    def _train(self, rows, seed: int) -> tuple[_Net, int, int]:
        """One network on ``rows`` (a :class:`~valid_sklearn.verifiers._fit_rows.FitRows`);
        early stopping holds out a share of the groups."""
        X, y, sw, weighted, groups = rows.X, rows.y, rows.sw, rows.weighted, rows.groups
        Xs = self._scaled(X)
        yt = torch.as_tensor(y, dtype=_DTYPE)
        valid = None
        n_groups = len(np.unique(groups))
        on = (
            len(y) >= _AUTO_EARLY_STOPPING
            if self.early_stopping == "auto"
            else self.early_stopping
        )
        if on and n_groups >= 2:
            split = GroupShuffleSplit(
                n_splits=1, test_size=self.validation_fraction, random_state=seed
            )
            fit_idx, val_idx = next(split.split(X, y, groups))
            if len(val_idx) and len(fit_idx):
                valid = Dataset(self._inputs(Xs[val_idx], sw[val_idx]), yt[val_idx])
                Xs, yt, sw = Xs[fit_idx], yt[fit_idx], sw[fit_idx]
        net = self._build_net(X.shape[1], seed, valid)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            net.initialize()
            net.partial_fit(self._inputs(Xs, sw if weighted else None), yt)
        n_epochs = len(net.history)
        if valid is None:
            return net, n_epochs, n_epochs
        best = [h["epoch"] for h in net.history if h.get("valid_loss_best")]
        return net, n_epochs, int(best[-1]) if best else n_epochs

    def _proba(self, net: _Net, X: np.ndarray) -> np.ndarray:
        # a few hundred thousand rows at a time: the scaled copy of millions never exists
        # at once. The paper's MLP runs in numpy in a fixed order of summation (every row's
        # p the same on any processor, alone or in a batch); the tabular options' modules
        # through torch in blocks of one shape (the same on one processor).
        layers = plain_layers(net.module_)
        step = 1024 * PREDICT_BLOCK
        parts = []
        for i in range(0, len(X), step):
            Xs = self._scaled(X[i : i + step])
            if layers is not None:
                parts.append(expit(exact_forward(layers, Xs.numpy())))
            else:
                parts.append(block_forward(net.module_, Xs, torch.sigmoid).numpy())
        return np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)

    _proba_one = _proba
