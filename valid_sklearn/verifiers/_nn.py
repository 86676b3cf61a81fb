"""The torch pieces behind the paper's MLP and the CLOCs-style peer: a ReLU stack, skorch's
binary classifier over pre-built batches, frame early stopping, a thread guard and an epoch
bar."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
from skorch import NeuralNet, NeuralNetBinaryClassifier
from skorch.callbacks import Callback, EarlyStopping

from .._progress import progress_bar

__all__ = [
    "MLP",
    "StopOnInterrupt",
    "block_forward",
    "exact_forward",
    "frame_early_stopping",
    "relu_stack",
    "torch_threads",
]

_PREDICT_BATCH = 65536
#: Rows a network sees at once at predict time, the last block padded with zeros: a matrix
#: product's result for one row depends on how many rows it is computed with, so every row
#: goes through blocks of one shape whether it comes in a batch or alone in its frame.
PREDICT_BLOCK = 256
# float64: cheap for a network this small, and weighted fits then equal repeated rows to
# the last digit, whatever the order rows are summed in
_DTYPE = torch.float64


def relu_stack(n_features: int, hidden_sizes) -> torch.nn.Sequential:
    """Linear layers with ReLU between them, ``n_features`` in, one logit out."""
    sizes = [n_features, *hidden_sizes]
    layers: list[torch.nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [torch.nn.Linear(a, b), torch.nn.ReLU()]
    layers.append(torch.nn.Linear(sizes[-1], 1))
    return torch.nn.Sequential(*layers)


def frame_early_stopping(patience: int) -> tuple[str, EarlyStopping]:
    """skorch's early stopping on the held-out frames' loss, best epoch restored, quiet."""
    return (
        "early_stopping",
        EarlyStopping(patience=patience, threshold=0, load_best=True, sink=_silent),
    )


class MLP(torch.nn.Module):
    """Three linear layers with ReLU between them, one logit out (sigmoid at predict time)."""

    def __init__(self, n_features: int, hidden_sizes: tuple[int, ...] = (64, 32)):
        super().__init__()
        self.layers = relu_stack(n_features, hidden_sizes).to(_DTYPE)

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


class StopOnInterrupt:
    """skorch ends training quietly on Ctrl-C and returns the half-trained net as if it had
    finished; a verifier saved from it would look complete. Here the interrupt goes on up.
    skorch's early stopping stops training with the same exception, once its patience has
    run out: that one ends the training, as skorch means it to.
    """

    def fit_loop(self, *args, **kwargs):
        try:
            return super().fit_loop(*args, **kwargs)
        except KeyboardInterrupt:
            stopped = any(
                isinstance(cb, EarlyStopping) and getattr(cb, "misses_", 0) >= cb.patience
                for _, cb in getattr(self, "callbacks_", [])
            )
            self.interrupted_ = not stopped  # skorch's partial_fit swallows it: told below
            raise

    def partial_fit(self, *args, **kwargs):
        self.interrupted_ = False
        out = super().partial_fit(*args, **kwargs)
        if self.interrupted_:
            raise KeyboardInterrupt
        return out


class _Net(StopOnInterrupt, NeuralNetBinaryClassifier):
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

    def infer(self, x, **fit_params):
        # an ensemble trains one logit per member, (rows, k), which skorch's binary
        # classifier would refuse; every module here gives one logit per row otherwise
        return NeuralNet.infer(self, x, **fit_params)

    def get_loss(self, y_pred, y_true, X=None, training=False):
        if y_pred.dim() == 2:  # each member of an ensemble against the label
            y_true = torch.as_tensor(y_true).unsqueeze(1).expand_as(y_pred)
        loss = super().get_loss(y_pred, y_true, X=X, training=training)
        if loss.dim() == 2:
            loss = loss.mean(1)  # per row
        if isinstance(X, dict) and "sample_weight" in X:
            w = X["sample_weight"].to(loss.dtype)
            return (loss * w).sum() / w.sum().clamp_min(torch.finfo(loss.dtype).tiny)
        return loss.mean()


def block_forward(module: torch.nn.Module, X: torch.Tensor, then=None) -> torch.Tensor:
    """``module(X)`` for a row-wise module, in blocks of :data:`PREDICT_BLOCK` rows.

    The same row gives the same bits whatever else is predicted with it (a batch of a
    million boxes or the five of one frame): the batch path and the per-frame path of
    :class:`~valid_sklearn.FrameVerifier` agree to the last bit. ``then`` (e.g.
    ``torch.sigmoid``) is applied to each whole block too: a vectorised ``exp`` computes
    the odd elements at the end of an array another way. Eval mode, no autograd.

    Examples
    --------
    >>> import torch
    >>> from valid_sklearn.verifiers._nn import block_forward, relu_stack
    >>> net = relu_stack(3, (8,)).double()
    >>> X = torch.randn(1000, 3, dtype=torch.float64)
    >>> bool((block_forward(net, X)[17:22] == block_forward(net, X[17:22])).all())
    True
    """
    module.eval()
    n = len(X)
    pad = -n % PREDICT_BLOCK
    if pad:
        X = torch.cat([X, X.new_zeros((pad, *X.shape[1:]))])
    with torch.inference_mode():
        out = [module(X[s : s + PREDICT_BLOCK]) for s in range(0, len(X), PREDICT_BLOCK)]
        if then is not None:
            out = [then(block) for block in out]
        return torch.cat(out)[:n]


#: Rows multiplied at once by :func:`exact_forward`: its terms take rows x inputs x outputs
#: values, a few tens of megabytes a block for the widest layer here.
_EXACT_BLOCK = 2048


def plain_layers(module: torch.nn.Module) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The ``(weight.T, bias)`` of every linear layer of a Linear/ReLU stack (``relu_stack``
    or the paper's :class:`MLP`), as numpy arrays; ``None`` for any other module."""
    layers = module.layers if type(module) is MLP else module
    if not isinstance(layers, torch.nn.Sequential):
        return None
    if not all(isinstance(m, (torch.nn.Linear, torch.nn.ReLU)) for m in layers):
        return None
    kinds = [isinstance(m, torch.nn.Linear) for m in layers]
    if kinds != [i % 2 == 0 for i in range(len(layers))] or not kinds[-1]:
        return None  # Linear, ReLU, Linear, ..., Linear
    return [
        (np.ascontiguousarray(m.weight.detach().numpy().T), m.bias.detach().numpy())
        for m in layers
        if isinstance(m, torch.nn.Linear)
    ]


def exact_forward(layers: list[tuple[np.ndarray, np.ndarray]], X: np.ndarray) -> np.ndarray:
    """The logit of every row of ``X`` through :func:`plain_layers`, the same bits on every
    processor and whatever else is predicted with the row.

    A BLAS kernel's order of summation depends on the processor (its vector width, its
    blocking, its threads) and on the matrix's shape. Here every unit's value is its inputs'
    products (one rounding each) summed in the order of the inputs (``np.add.accumulate``,
    one rounding per step), then its bias: IEEE arithmetic with nothing left to the kernel.

    Examples
    --------
    >>> import numpy as np, torch
    >>> from valid_sklearn.verifiers._nn import exact_forward, plain_layers, relu_stack
    >>> net = relu_stack(3, (8,)).double()
    >>> X = np.random.default_rng(0).normal(size=(1000, 3))
    >>> layers = plain_layers(net)
    >>> bool((exact_forward(layers, X)[17:22] == exact_forward(layers, X[17:22])).all())
    True
    >>> want = net(torch.as_tensor(X)).detach().numpy()[:, 0]
    >>> bool(np.allclose(exact_forward(layers, X), want, rtol=0, atol=1e-12))
    True
    """
    X = np.asarray(X, dtype=layers[0][0].dtype)
    parts = []
    for s in range(0, len(X), _EXACT_BLOCK):
        h = X[s : s + _EXACT_BLOCK]
        for i, (weight_t, bias) in enumerate(layers):
            terms = h[:, :, None] * weight_t  # (rows, inputs, outputs)
            h = np.add.accumulate(terms, axis=1)[:, -1] + bias
            if i < len(layers) - 1:
                h = np.maximum(h, 0)
        parts.append(h[:, 0])
    return np.concatenate(parts) if parts else np.zeros(0, dtype=X.dtype)


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run torch with ``n`` intra-op threads inside the block, then restore the caller's.

    A network this small gains nothing from intra-op threads, and on a loaded machine they
    cost many times the work itself; parallelism belongs to joblib (``n_jobs``).
    """
    old = torch.get_num_threads()
    change = n is not None and n != old
    if change:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if change:
            torch.set_num_threads(old)


def _silent(_text: str) -> None:
    """Sink of EarlyStopping's messages: the fitted attributes say when it stopped."""


class _EpochBar(Callback):
    """A tqdm bar over epochs; quiet when stderr is not a terminal."""

    def on_train_begin(self, net, **kwargs):
        self.bar_ = progress_bar(total=net.max_epochs, desc="VaLID training", leave=False)

    def on_epoch_end(self, net, **kwargs):
        self.bar_.update()

    def on_train_end(self, net, **kwargs):
        self.bar_.close()
