"""The CLOCs-style peer's torch pieces: the pair network (1x1 convolutions as a per-pair
MLP, max-pooled per LiDAR box), batches of boxes with all their pairs, and skorch's net with
CLOCs' focal loss."""

from __future__ import annotations

import numpy as np
import torch
from skorch import NeuralNet

from ..verifiers._nn import StopOnInterrupt, exact_forward, plain_layers, relu_stack

_DTYPE = torch.float32
_PREDICT_BATCH = 65536


class _PairModule(torch.nn.Module):
    """CLOCs' 1x1 convolutions over pairs (a per-pair MLP), max-pooled per LiDAR box."""

    def __init__(self, n_features: int, hidden_sizes=(18, 36, 36)):
        super().__init__()
        self.layers = relu_stack(n_features, hidden_sizes)

    def forward(self, pairs: torch.Tensor, owner: torch.Tensor, n_boxes: int):
        return _pool(self.layers(pairs).squeeze(-1), owner, n_boxes)

    def predict_logits(self, pairs: np.ndarray, owner: np.ndarray, n_boxes: int) -> np.ndarray:
        """The pooled logit of every box, each pair's logit independent of the others in
        the call and of the processor (:func:`~valid_sklearn.verifiers._nn.exact_forward`)."""
        logit = exact_forward(plain_layers(self.layers), np.asarray(pairs, dtype=np.float32))
        return _pool(torch.as_tensor(logit), torch.as_tensor(owner), n_boxes).double().numpy()


def _pool(logit: torch.Tensor, owner: torch.Tensor, n_boxes: int) -> torch.Tensor:
    """The largest pair logit of every box (max-pooling over its camera boxes)."""
    out = torch.full((n_boxes,), -torch.inf, dtype=logit.dtype)
    return out.scatter_reduce(0, owner, logit, reduce="amax", include_self=True)


class _Batch:
    """The pairs of a batch of LiDAR boxes; its length is the number of boxes, as skorch
    counts a batch."""

    def __init__(self, pairs: torch.Tensor, owner: torch.Tensor, n_boxes: int):
        self.pairs, self.owner, self.n_boxes = pairs, owner, n_boxes

    def __len__(self) -> int:
        return self.n_boxes


class _Boxes(torch.utils.data.Dataset):
    """LiDAR boxes with their pair rows (grouped by box), labels and weights."""

    def __init__(self, pairs, owner, y, w):
        self.pairs, self.y, self.w = pairs, y, w
        n = len(y)
        self.count = np.bincount(owner, minlength=n)
        self.start = np.cumsum(self.count) - self.count

    def __len__(self):
        return len(self.y)

    def batch(self, idx: np.ndarray):
        """The pairs of boxes ``idx`` (owner renumbered 0..len(idx)-1)."""
        count = self.count[idx]
        rows = np.repeat(self.start[idx] - np.cumsum(count) + count, count) + np.arange(
            count.sum()
        )
        owner = np.repeat(np.arange(len(idx)), count)
        X = _Batch(
            torch.as_tensor(self.pairs[rows], dtype=_DTYPE), torch.as_tensor(owner), len(idx)
        )
        target = torch.as_tensor(np.column_stack([self.y[idx], self.w[idx]]), dtype=_DTYPE)
        return X, target


class _PairNet(StopOnInterrupt, NeuralNet):
    """skorch's net with box batches and CLOCs' focal loss normalised by positives."""

    def __init__(self, *args, generator=None, focal_gamma=2.0, focal_alpha=0.25, **kwargs):
        super().__init__(*args, **kwargs)
        self.generator = generator
        self.focal_gamma = focal_gamma
        self.focal_alpha = focal_alpha

    def get_iterator(self, dataset, training=False):
        n = len(dataset)
        if training:
            order = torch.randperm(n, generator=self.generator).numpy()
            size = self.batch_size
        else:
            order, size = np.arange(n), _PREDICT_BATCH
        return [dataset.batch(order[s : s + size]) for s in range(0, n, size)]

    def infer(self, x: _Batch, **fit_params):
        return self.module_(x.pairs, x.owner, x.n_boxes)

    def get_loss(self, y_pred, y_true, X=None, training=False):
        y, w = y_true[:, 0], y_true[:, 1]
        p = torch.sigmoid(y_pred)
        ce = torch.nn.functional.binary_cross_entropy_with_logits(y_pred, y, reduction="none")
        p_t = p * y + (1 - p) * (1 - y)
        alpha = self.focal_alpha * y + (1 - self.focal_alpha) * (1 - y)
        loss = alpha * (1 - p_t) ** self.focal_gamma * ce * w
        return loss.sum() / ((y * w).sum()).clamp_min(1.0)
