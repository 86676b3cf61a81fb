"""Dask for ``--scheduler``: a client (and the local cluster it may start) and partitions."""

from __future__ import annotations

import pandas as pd

from ._inputs import Fail

__all__ = ["as_partitions", "dask_client", "n_partitions"]


def dask_client(spec: str):
    """A Dask client: ``local:N`` starts N local worker processes, anything else is an address."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise Fail("--scheduler needs Dask: pip install 'valid_sklearn[dask]'") from exc
    if spec.startswith("local:"):
        n = spec.partition(":")[2]
        if not n.isdigit() or int(n) < 1:
            raise Fail(f"--scheduler {spec!r}: expected local:N with N >= 1, or an address")
        cluster = LocalCluster(
            n_workers=int(n),
            threads_per_worker=1,
            dashboard_address=None,  # no dashboard; its HTTP server on any free port
            scheduler_kwargs={"dashboard_address": ":0"},  # not 8787, maybe taken
            processes=True,
        )
        return _OwnedClient(Client(cluster), cluster)
    return _OwnedClient(Client(spec), None)


class _OwnedClient:
    """A client (and the local cluster it started) closed on leaving the block."""

    def __init__(self, client, cluster):
        self.client, self.cluster = client, cluster

    def __enter__(self):
        return self.client

    def __exit__(self, *exc):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def n_partitions(client) -> int:
    """Four partitions per worker: enough to balance, few enough to stay cheap."""
    return 4 * max(len(client.scheduler_info()["workers"]), 1)


def as_partitions(table: pd.DataFrame, n: int):
    import dask.dataframe as dd

    return dd.from_pandas(table, npartitions=max(1, min(n, len(table) or 1)))
