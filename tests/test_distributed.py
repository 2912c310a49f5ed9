"""The sweep on a Dask cluster: same results as locally, and no case lost to a dead worker."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="the 'distributed' extra is not installed")

from dataclasses import replace  # noqa: E402

from harness.mechanisms import get_mechanism  # noqa: E402
from harness.pipeline.config import SweepConfig  # noqa: E402
from harness.studies.validate import run_validation  # noqa: E402
from reduced_model.mechanisms.ballbeam import PRESETS  # noqa: E402

CONFIG = SweepConfig(mechanism=get_mechanism("ballbeam"), params=PRESETS["quanser"],
                     params_label="quanser", cases=12, duration=0.3,
                     models=("mujoco", "redundant"), chunk_size=2, nthread=1)


@pytest.fixture(scope="module")
def cluster():
    import dask
    # A task whose worker dies fails at once (KilledWorker) instead of being rescheduled
    # silently, so the harness's own retry runs and counts it.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     host="127.0.0.1", dashboard_address=None) as lc, \
            distributed.Client(lc) as client:
        yield lc, client


def _same(a, b):
    for key in a.pairs:
        for field, va in a.pairs[key].columns().items():
            np.testing.assert_array_equal(va, b.pairs[key].columns()[field],
                                          err_msg=f"{key}:{field}")


def _config(mechanism: str) -> SweepConfig:
    if mechanism == "ballbeam":
        return CONFIG
    m = get_mechanism(mechanism)
    return SweepConfig(mechanism=m, params=m.preset(), params_label="test", cases=7,
                       duration=0.005, models=("mujoco", "redundant"), chunk_size=3, nthread=1)


@pytest.mark.parametrize("mechanism", ["ballbeam", "andrews"])
def test_results_do_not_depend_on_executor_or_chunking(cluster, mechanism):
    """Chunks on the Dask cluster against one inline batch, bit for bit: the verdict
    metrics, the observed orders and the kept trajectories."""
    _, client = cluster
    config = _config(mechanism)
    inline = run_validation(replace(config, chunk_size=config.cases))
    on_dask = run_validation(config, executor=client.get_executor())
    assert on_dask.done.all() and on_dask.retries == 0
    _same(inline, on_dask)      # bit-identical trajectories give identical metrics
    np.testing.assert_array_equal(inline.orders, on_dask.orders)
    assert inline.kept and set(inline.kept) == set(on_dask.kept)
    for name in inline.kept:
        np.testing.assert_array_equal(inline.kept[name]["mujoco"]["z"],
                                      on_dask.kept[name]["mujoco"]["z"])


def test_a_dead_worker_loses_no_case(cluster):
    _, client = cluster
    seen = []
    killed = []

    def on_chunk(result, part):
        seen.extend(part.ids.tolist())
        if not killed:
            # Kill a worker that is busy with a chunk right now.
            busy = [w for w, tasks in client.processing().items() if tasks]
            pids = client.run(os.getpid, workers=busy[:1])
            for pid in pids.values():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

    result = run_validation(CONFIG, executor=client.get_executor(), on_chunk=on_chunk)
    assert killed
    assert sorted(seen) == list(range(12))        # every case exactly once
    assert result.done.all()
    assert result.retries >= 1                    # the lost chunk was resubmitted and counted


@pytest.mark.slow      # a local Dask cluster started and a worker killed, ~8 s; the pool's own retry is in the quick tier (test_faults)
def test_dask_reruns_after_a_lost_worker_are_counted():
    """Dask's own rescheduling (the default allowed-failures) is silent; the harness
    reads the scheduler's count of tasks whose worker died under them."""
    from harness.executors import dask_pool
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as lc, \
            distributed.Client(lc) as client:
        pool = dask_pool(client)
        seen, killed = [], []

        def on_chunk(result, part):
            seen.extend(part.ids.tolist())
            if not killed:
                busy = [w for w, tasks in client.processing().items() if tasks]
                for pid in client.run(os.getpid, workers=busy[:1]).values():
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)

        result = run_validation(CONFIG, executor=pool.executor, on_chunk=on_chunk,
                                lost_worker_retries=pool.lost_worker_retries)
        assert killed and sorted(seen) == list(range(12)) and result.done.all()
        assert result.retries >= 1
