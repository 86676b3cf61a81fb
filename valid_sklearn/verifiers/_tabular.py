"""What the tabular deep-learning literature adds to the paper's MLP, as options: embeddings
of the numerical features (piecewise-linear or periodic, Gorishniy et al. 2022,
``rtdl_num_embeddings``) and TabM's parameter-efficient ensemble (Gorishniy et al. 2025,
``tabm``). Both packages are the ``tabular`` extra, imported on first use."""

from __future__ import annotations

import math
import warnings
from contextlib import contextmanager

import numpy as np
import torch

from .. import _schema
from ._nn import _DTYPE, relu_stack

__all__ = [
    "TabularMLP",
    "check_bins",
    "feature_bins",
    "load_parameters",
    "n_weights_bound",
    "parameter_arrays",
]

#: Width of every feature's embedding, the bins of the piecewise-linear one and the
#: frequencies of the periodic one (the papers' small-data settings).
D_EMBEDDING = 16
N_BINS = 32
N_FREQUENCIES = 48
_MAX_EDGES = 1025


@contextmanager
def _one_bin_is_fine():
    # a 0/1 feature (a camera matched or not) has one bin: expected here, not news
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"The \d+-th feature has just two bin edges")
        yield


def _libraries():
    try:
        import rtdl_num_embeddings
        import tabm
    except ImportError as exc:
        raise ImportError(
            "VaLIDVerifier's 'embedding' and 'ensemble_size' need the 'tabular' extra: "
            "pip install 'valid_sklearn[tabular]' (rtdl-num-embeddings, tabm)"
        ) from exc
    return rtdl_num_embeddings, tabm


def feature_bins(X: np.ndarray, n_bins: int = N_BINS) -> np.ndarray:
    """Quantile bin edges of every column (``rtdl_num_embeddings.compute_bins``) as one
    array, each row padded by repeating its last edge; a constant column ``c`` gets the one
    bin ``[c, c + 1]``."""
    rtdl, _ = _libraries()
    X = np.asarray(X, dtype=np.float64)
    varied = (X != X[:1]).any(axis=0)
    edges: list[np.ndarray] = [np.array([c, c + 1.0]) for c in X[0]]
    if varied.any():
        n = max(2, min(int(n_bins), len(X) - 1))
        with _one_bin_is_fine():
            found = rtdl.compute_bins(torch.as_tensor(X[:, varied]), n_bins=n)
        for j, e in zip(np.flatnonzero(varied), found):
            edges[j] = e.numpy()
    width = max(len(e) for e in edges)
    return np.stack([np.pad(e, (0, width - len(e)), mode="edge") for e in edges])


def unpad_bins(bins: np.ndarray) -> list[np.ndarray]:
    """Every row's strictly increasing edges (the padding repeats the last one)."""
    return [row[: 1 + int((np.diff(row) > 0).sum())] for row in bins]


def check_bins(value, where: str, n_features: int) -> np.ndarray:
    """``bins_`` of a model file: rows of at least two increasing edges, then padding."""
    if not isinstance(value, np.ndarray) or value.ndim != 2:
        raise ValueError(f"{where}: got {type(value).__name__}; expected a 2-d array")
    if not 2 <= value.shape[1] <= _MAX_EDGES:
        raise ValueError(
            f"{where}: got {value.shape[1]} edges per feature; expected 2 to {_MAX_EDGES}"
        )
    bins = _schema.array(value, where, (n_features, value.shape[1]))
    d = np.diff(bins, axis=1)
    n = (d > 0).sum(axis=1)
    # strictly increasing, then the last edge repeated
    ok = (n >= 1) & ((d > 0) == (np.arange(d.shape[1]) < n[:, None])).all(axis=1)
    if not ok.all():
        j = int(np.flatnonzero(~ok)[0])
        raise ValueError(
            f"{where}: row {j} is not increasing edges followed by its last edge repeated"
        )
    return bins


def parameter_arrays(module: torch.nn.Module) -> dict[str, np.ndarray]:
    """The trained parameters (buffers such as the bins' encoding follow from ``bins_``)."""
    return {k: v.detach().cpu().numpy() for k, v in module.named_parameters()}


def load_parameters(module: torch.nn.Module, value, where: str) -> None:
    """Every parameter of ``module`` from a model file, each shape checked first."""
    want = {k: tuple(v.shape) for k, v in module.named_parameters()}
    weights = _schema.fields(value, where, want, want)
    tensors = {
        k: torch.as_tensor(_schema.array(v, f"{where}, field '{k}'", want[k]))
        for k, v in weights.items()
    }
    module.load_state_dict(tensors, strict=False)


def n_weights_bound(
    n_features: int, hidden_sizes, embedding: str | None, n_edges: int, ensemble_size
) -> int:
    """An upper bound of the module's weights, known before any layer is built (a model
    file's parameters must not make it allocate more than the file holds)."""
    d_in = n_features * (D_EMBEDDING if embedding else 1)
    hidden = (
        list(hidden_sizes) if ensemble_size is None else [max(hidden_sizes)] * len(hidden_sizes)
    )
    widths = [d_in, *hidden, 1]
    k = int(ensemble_size or 1)
    dense = sum(a * b for a, b in zip(widths[:-1], widths[1:]))
    adapters = k * sum(a + 2 * b for a, b in zip(widths[:-1], widths[1:]))
    per_feature = {"piecewise": n_edges, "periodic": 2 * N_FREQUENCIES + 1}.get(embedding, 0)
    return dense + adapters + n_features * (per_feature + 2) * (D_EMBEDDING + 1)


class TabularMLP(torch.nn.Module):
    """The paper's ReLU stack behind feature embeddings, or TabM's ensemble of ``k`` such
    stacks (shared weights, per-member scalings), one logit out.

    In training the ensemble gives one logit per member (each member learns on its own);
    otherwise the logit of the members' mean probability, so early stopping and
    ``predict_proba`` see the ensemble, as TabM prescribes.
    """

    def __init__(
        self,
        n_features: int,
        hidden_sizes: tuple[int, ...] = (64, 32),
        embedding: str | None = None,
        bins: np.ndarray | None = None,
        ensemble_size: int | None = None,
    ):
        super().__init__()
        rtdl, tabm = _libraries()
        emb: torch.nn.Module | None = None
        if embedding == "piecewise":
            with _one_bin_is_fine():
                emb = rtdl.PiecewiseLinearEmbeddings(
                    [torch.as_tensor(e) for e in unpad_bins(bins)],
                    D_EMBEDDING,
                    activation=False,
                    version="B",
                )
        elif embedding == "periodic":
            emb = rtdl.PeriodicEmbeddings(
                n_features, D_EMBEDDING, n_frequencies=N_FREQUENCIES, lite=False
            )
        self.ensemble_size = ensemble_size
        if ensemble_size is None:
            self.embedding = emb
            d_in = n_features * (D_EMBEDDING if emb is not None else 1)
            self.layers = relu_stack(d_in, hidden_sizes)
        else:
            # TabM's blocks have one width: the widest hidden layer, as many as given
            self.tabm = tabm.TabM.make(
                n_num_features=n_features,
                d_out=1,
                num_embeddings=emb,
                k=int(ensemble_size),
                n_blocks=len(hidden_sizes),
                d_block=max(hidden_sizes),
                dropout=0.0,
            )
        self.to(_DTYPE)

    def forward(self, X: torch.Tensor, sample_weight: torch.Tensor | None = None) -> torch.Tensor:
        if self.ensemble_size is None:
            if self.embedding is not None:
                X = self.embedding(X).flatten(1)
            return self.layers(X).squeeze(-1)
        z = self.tabm(X).squeeze(-1)  # (rows, k)
        if self.training:
            return z
        log_k = math.log(z.shape[1])
        log_p = torch.logsumexp(torch.nn.functional.logsigmoid(z), 1) - log_k
        log_q = torch.logsumexp(torch.nn.functional.logsigmoid(-z), 1) - log_k
        return log_p - log_q
