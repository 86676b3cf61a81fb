"""The paper's MLP in a model file: its fitted state as checked arrays, and back."""

from __future__ import annotations

import numpy as np
import torch

from .. import _schema
from ._tabular import check_bins, load_parameters, n_weights_bound, parameter_arrays

__all__ = ["MLPFiles"]


class MLPFiles:
    """What :class:`VaLIDVerifier` adds to the operating point's model-file fields: the
    scaling, the quantiles, the bins of the piecewise-linear embeddings and the weights,
    every shape checked before a layer is built."""

    _KIND = "mlp"
    _SAVED_FITTED = ("mean_", "scale_", "quantiles_", "n_epochs_", "best_epoch_")
    _SAVED_PARTS = ("weights",)
    _SAVED_OPTIONAL = ("bins_",)

    def _saved_parts(self) -> dict:
        return {"weights": parameter_arrays(self.net_.module_)}

    def _restore(self, fitted: dict, arrays: dict, where: str, n_features: int) -> None:
        at = f"{where} fitted, field"
        try:  # torch says "not compiled with CUDA" in an AssertionError
            torch.empty(0, device=self.device)
        except (RuntimeError, AssertionError, ValueError) as exc:
            raise ValueError(
                f"{where} params, field 'device': {self.device!r} is not available here "
                f"({str(exc).splitlines()[0]}); expected a device of this machine, e.g. 'cpu'"
            ) from exc
        self.mean_ = _schema.array(fitted["mean_"], f"{at} 'mean_'", (n_features,))
        self.scale_ = _schema.array(
            fitted["scale_"], f"{at} 'scale_'", (n_features,), positive=True
        )
        q = fitted["quantiles_"]
        if (q is None) != (self.quantiles is None):
            raise ValueError(
                f"{at} 'quantiles_': got {type(q).__name__}; expected it to "
                f"match the 'quantiles' parameter ({self.quantiles!r})"
            )
        if q is not None:
            q = _schema.array(q, f"{at} 'quantiles_'", (int(self.quantiles), n_features))
            if (np.diff(q, axis=0) < 0).any():
                raise ValueError(f"{at} 'quantiles_': expected non-decreasing columns")
        self.quantiles_ = q
        for name in ("n_epochs_", "best_epoch_"):
            setattr(self, name, _schema.count(fitted[name], f"{at} '{name}'", 0, 10**9))
        if self._tabular():
            return self._restore_tabular(fitted, arrays, where, n_features)
        # the weights' shapes are checked against the layer sizes before a layer is built
        tensors = _schema.layer_weights(
            arrays["weights"], f"{where} weights", [n_features, *self._check_hidden_sizes(), 1]
        )
        self.net_ = self._build_net(n_features, 0, None)
        self.net_.initialize()
        self.net_.module_.load_state_dict(
            {k: torch.as_tensor(v) for k, v in tensors.items()}, strict=True
        )

    def _restore_tabular(self, fitted: dict, arrays: dict, where: str, n_features: int):
        bins = fitted.get("bins_")
        if (bins is None) != (self.embedding != "piecewise"):
            raise ValueError(
                f"{where} fitted, field 'bins_': {'missing' if bins is None else 'present'}; "
                f"expected it exactly with embedding='piecewise' (got {self.embedding!r})"
            )
        self.bins_ = (
            None
            if bins is None
            else check_bins(bins, f"{where} fitted, field 'bins_'", n_features)
        )
        weights = arrays["weights"]
        held = sum(np.size(v) for v in weights.values()) if isinstance(weights, dict) else 0
        need = n_weights_bound(
            n_features,
            self._check_hidden_sizes(),
            self.embedding,
            0 if self.bins_ is None else self.bins_.shape[1],
            self.ensemble_size,
        )
        if need > 2 * held + 10_000:  # sizes in a file are no allocation request
            raise ValueError(
                f"{where} weights: {held} numbers; the layer sizes of the params need up to "
                f"{need}: expected the weights of those layers"
            )
        self.net_ = self._build_net(n_features, 0, None)
        self.net_.initialize()
        load_parameters(self.net_.module_, weights, f"{where} weights")
