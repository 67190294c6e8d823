"""run_tasks: order, in-process / process pool / Dask agree; errors propagate."""

from __future__ import annotations

import pytest

from gatepose.errors import ConfigError
from gatepose.parallel import run_tasks


def _square_plus_seed(task):
    i, seed = task
    import numpy as np

    return i * i + int(np.random.default_rng([seed, i]).integers(1000))


def _fail_on_three(i):
    if i == 3:
        raise ValueError("task 3 failed")
    return i


TASKS = [(i, 7) for i in range(9)]


def test_in_process_order_and_empty():
    want = [_square_plus_seed(t) for t in TASKS]
    assert run_tasks(_square_plus_seed, TASKS) == want
    assert run_tasks(_square_plus_seed, []) == []


def test_process_pool_matches_in_process():
    want = [_square_plus_seed(t) for t in TASKS]
    assert run_tasks(_square_plus_seed, TASKS, workers=2, desc="pool") == want


def test_dask_local_cluster_matches_in_process():
    from distributed import Client, LocalCluster

    want = [_square_plus_seed(t) for t in TASKS]
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        assert run_tasks(_square_plus_seed, TASKS, scheduler=cluster.scheduler_address) == want
        with Client(cluster) as client:  # a Client object works too
            assert run_tasks(_square_plus_seed, TASKS, scheduler=client) == want


@pytest.mark.parametrize("workers", [1, 2])
def test_errors_propagate(workers):
    with pytest.raises(ValueError, match="task 3 failed"):
        run_tasks(_fail_on_three, list(range(6)), workers=workers)


def test_bad_workers():
    with pytest.raises(ConfigError):
        run_tasks(_fail_on_three, [1], workers=0)
