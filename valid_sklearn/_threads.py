"""Native thread pools (OpenMP, BLAS) held to a count inside a block.

scikit-learn's gradient boosting starts one OpenMP thread per core and numpy's BLAS one per
core, whatever else the machine runs: on a busy machine they cost many times the work.
Parallelism belongs to joblib (``n_jobs``), as for the MLP's torch threads.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["native_threads"]


@contextmanager
def native_threads(n: int | None) -> Iterator[None]:
    """OpenMP and BLAS pools limited to ``n`` threads inside the block (``None``: as they
    are); the caller's limits are restored afterwards."""
    if n is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=int(n)):
        yield
