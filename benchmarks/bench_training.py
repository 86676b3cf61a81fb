"""VaLIDVerifier.fit against a bare PyTorch loop: same tensors, network, batch size, epochs.

Target (issue 4): fitting 8,000 rows x 50 epochs within 2x of the bare loop.
    python benchmarks/bench_training.py
"""

from __future__ import annotations

import numpy as np
import torch
from _common import best_of, machine

from valid_sklearn.verifiers import VaLIDVerifier
from valid_sklearn.verifiers._nn import _DTYPE, MLP

N_ROWS, N_FEATURES, EPOCHS, BATCH = 8000, 17, 50, 64


def bare_loop(X: torch.Tensor, y: torch.Tensor) -> None:
    torch.manual_seed(0)
    module = MLP(N_FEATURES)
    opt = torch.optim.Adam(module.parameters(), lr=1e-4)
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor(10.0, dtype=_DTYPE))
    gen = torch.Generator().manual_seed(0)
    for _ in range(EPOCHS):
        order = torch.randperm(len(X), generator=gen)
        for start in range(0, len(X), BATCH):
            idx = order[start : start + BATCH]
            opt.zero_grad()
            loss = loss_fn(module(X[idx]), y[idx])
            loss.backward()
            opt.step()


def skorch_default(X: np.ndarray, y: np.ndarray, epochs: int) -> None:
    """skorch's own DataLoader path, for the record (a few epochs: it is slow)."""
    from skorch import NeuralNetBinaryClassifier

    net = NeuralNetBinaryClassifier(
        MLP,
        module__n_features=N_FEATURES,
        criterion__pos_weight=torch.tensor(10.0, dtype=_DTYPE),
        optimizer=torch.optim.Adam,
        lr=1e-4,
        max_epochs=epochs,
        batch_size=BATCH,
        train_split=None,
        verbose=0,
    )
    net.fit(X, y.astype(np.float64))


def main() -> None:
    rng = np.random.RandomState(0)
    X = rng.normal(size=(N_ROWS, N_FEATURES))
    y = (X[:, 0] + rng.normal(size=N_ROWS) > 0).astype(int)
    Xt, yt = torch.as_tensor(X, dtype=_DTYPE), torch.as_tensor(y, dtype=_DTYPE)
    bare = best_of(lambda: bare_loop(Xt, yt))
    ours = best_of(lambda: VaLIDVerifier(random_state=0).fit(X, y))
    steps = EPOCHS * -(-N_ROWS // BATCH)
    default = best_of(lambda: skorch_default(X, y, 2), repeat=1) / 2 * EPOCHS
    print(f"machine: {machine()}")
    print(f"{N_ROWS} rows x {EPOCHS} epochs, batch {BATCH} ({steps} steps), float64 MLP(64, 32)")
    print(f"bare PyTorch loop      {bare:6.2f} s  ({1e3 * bare / steps:.3f} ms/step)")
    print(f"VaLIDVerifier (skorch) {ours:6.2f} s  ({1e3 * ours / steps:.3f} ms/step)")
    print(
        f"plain skorch DataLoader {default:5.2f} s  ({1e3 * default / steps:.3f} ms/step, "
        "from 2 epochs)"
    )
    print(
        f"ratio VaLIDVerifier / bare {ours / bare:.2f}x (target <= 2x); "
        f"plain skorch / bare {default / bare:.1f}x"
    )


if __name__ == "__main__":
    main()
