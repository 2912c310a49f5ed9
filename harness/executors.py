"""Where the chunks of a sweep run: inline, a local process pool, or a Dask cluster.

Faults the sweep survives:

* a local worker killed (``kill -9``, out of memory): the pool is broken as a
  whole; :meth:`Pool.respawn` starts a fresh one and the sweep resubmits every
  chunk that was in flight (counted in ``chunk_retries``);
* the parent killed: each worker watches its parent and exits when it is gone,
  so no idle worker is left behind;
* a Dask worker lost: Dask reruns its tasks by itself; :meth:`Pool.lost_worker_retries`
  asks the scheduler how often, so those reruns are counted too.
"""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass
from typing import Callable

__all__ = ["Pool", "ChunkProgress", "submit", "inline", "local_pool", "dask_pool"]


@dataclass
class Pool:
    """An executor (None: run inline) and what the sweep needs to recover from faults."""

    executor: object = None
    respawn: Callable | None = None
    shutdown: Callable[[], None] = lambda: None
    lost_worker_retries: Callable | None = None
    #: () -> [(chunk, fraction)] reported by the workers since the last call.
    progress: Callable | None = None


def inline() -> Pool:
    return Pool()


class _Done:
    """The future of a call already made inline."""

    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


def submit(executor, fn, *args):
    """`executor.submit(fn, *args)`, or the call made now when there is no executor."""
    return executor.submit(fn, *args) if executor is not None else _Done(fn(*args))


_progress_queue = None     # in a local worker: where chunk progress goes


class ChunkProgress:
    """Picklable progress callback of one chunk: in a local worker it reports the
    chunk's fraction done to the parent (every 2 %), elsewhere it does nothing."""

    def __init__(self, chunk: int):
        self.chunk = chunk
        self.last = -1.0

    def __call__(self, fraction: float) -> None:
        if _progress_queue is not None and fraction - self.last >= 0.02:
            self.last = fraction
            try:
                _progress_queue.put_nowait((self.chunk, fraction))
            except Exception:       # progress is a courtesy; never fail a chunk for it
                pass


def _worker_init(parent: int, queue=None) -> None:
    global _progress_queue
    _progress_queue = queue
    # Workers leave Ctrl-C to the parent, which stops the sweep cleanly.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        # A worker whose parent died (kill -9) is re-parented: exit then, rather
        # than idle forever holding its memory.
        while True:
            if os.getppid() != parent:
                os._exit(1)
            threading.Event().wait(1.0)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def local_pool(workers: int) -> Pool:
    """A spawn-context process pool of `workers`, re-created when a worker dies."""
    import multiprocessing
    import queue as queue_module
    from concurrent.futures import ProcessPoolExecutor
    context = multiprocessing.get_context("spawn")
    pools, channels = [], []

    def start():
        # A fresh queue per pool: a worker killed while writing may leave the old
        # queue's lock taken for good.
        channels.append(context.Queue())
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                   initargs=(os.getpid(), channels[-1]), mp_context=context)
        pools.append(pool)
        return pool

    def progress():
        out = []
        while True:
            try:
                out.append(channels[-1].get_nowait())
            except (queue_module.Empty, OSError, ValueError):
                return out

    def close_channels():
        for channel in channels:
            channel.close()
            channel.cancel_join_thread()

    def shutdown():
        for pool in pools:
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                if proc.is_alive():
                    proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
        close_channels()

    def respawn():
        old = pools[-1]
        for proc in list((getattr(old, "_processes", None) or {}).values()):
            if proc.is_alive():
                proc.terminate()
        old.shutdown(wait=False, cancel_futures=True)
        return start()

    return Pool(executor=start(), respawn=respawn, shutdown=shutdown, progress=progress)


def dask_pool(client) -> Pool:
    """A Dask client's executor; reruns after lost workers are read off the scheduler."""
    executor = client.get_executor()
    wrap = executor._wrap_future

    def keyed(future):
        # The concurrent.futures view of a Dask future, remembering the task's key.
        cf = wrap(future)
        cf.dask_key = future.key
        return cf
    executor._wrap_future = keyed

    def suspicious(fut) -> int:
        key = getattr(fut, "dask_key", None)
        if key is None:
            return 0

        def read(dask_scheduler, key=key):
            ts = dask_scheduler.tasks.get(key)
            return 0 if ts is None else int(getattr(ts, "suspicious", 0))
        try:
            return int(client.run_on_scheduler(read))
        except Exception:          # an old scheduler without the attribute: count nothing
            return 0

    return Pool(executor=executor, shutdown=client.close,
                lost_worker_retries=suspicious)
