"""run_tasks: order, in-process / process pool / Dask agree; errors propagate."""

from __future__ import annotations

from pathlib import Path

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


def _sleep_and_record(task):
    import os
    import time

    folder, i = task
    (folder / f"{i}.pid").write_text(str(os.getpid()))
    time.sleep(60)
    return i


def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    """SIGKILL of the parent (nothing runs its cleanup): the spawn workers end by themselves."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})\n"
              "from pathlib import Path\n"
              "from gatepose.parallel import run_tasks\n"
              "from tests.test_parallel import _sleep_and_record\n"
              "if __name__ == '__main__':\n"
              f"    run_tasks(_sleep_and_record, [(Path({str(tmp_path)!r}), i) for i in range(2)], workers=2)\n")
    (tmp_path / "parent.py").write_text(script)
    parent = subprocess.Popen([sys.executable, str(tmp_path / "parent.py")])
    try:
        deadline = time.time() + 60
        while len(list(tmp_path.glob("*.pid"))) < 2 and time.time() < deadline:
            time.sleep(0.2)
        pids = [int(p.read_text()) for p in tmp_path.glob("*.pid")]
        assert len(pids) == 2
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()

    def alive(pid):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        with open(f"/proc/{pid}/stat") as f:  # a zombie waiting for its (dead) parent's reap
            return f.read().split(")")[1].split()[0] != "Z"

    deadline = time.time() + 15
    while any(alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.2)
    left = [p for p in pids if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, "pool workers outlived their killed parent"
