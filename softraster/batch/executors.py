"""Two ways to run a batch's tasks: local worker processes, or a ``dask.distributed`` cluster.

An executor runs ``fn(bases, *args)`` for every ``args`` of a list and yields
``(index, value)`` as tasks finish, in any order; ``value`` is what ``fn`` returned or the
exception it raised. ``bases`` goes to each worker once and stays there. Both call the
same task functions (:mod:`softraster.batch.task`), so their outputs are byte-identical.

A worker lost mid-run (killed, out of memory) costs only unfinished tasks, which run
again: on Dask those the worker held (the scheduler reruns them elsewhere); locally those
running in any worker when it died, since a dead worker breaks Python's process pool (a
fresh pool takes them, and the queued ones). A task whose worker dies under it
:data:`MAX_LOSSES` times is reported as failed.
"""

from __future__ import annotations

import os
import warnings

#: A task whose worker dies this many times is reported as failed, not retried again.
MAX_LOSSES = 3
#: How long to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 10


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class LostWorkerError(RuntimeError):
    """A task's worker died :data:`MAX_LOSSES` times."""


# ---- local processes ---------------------------------------------------------------------

_WORKER_BASES = None  # set in each worker process by _init_worker: that process's bases
_WORKER_STARTED = None  # ... and the queue on which it says which task it starts


def _init_worker(bases, started) -> None:
    global _WORKER_BASES, _WORKER_STARTED
    _WORKER_BASES, _WORKER_STARTED = bases, started


def _call_local(fn, index, args):
    _WORKER_STARTED.put(index)  # so that a worker's death is charged to the tasks it was running
    return fn(_WORKER_BASES, *args)


class LocalExecutor:
    """``workers`` worker processes on this machine (default: :func:`usable_cores`).

    Processes start with ``forkserver`` (``spawn`` where there is none): a fresh interpreter,
    safe whatever threads (Numba's, OpenMP's) the client has started. Each Numba render uses ``cores // workers``
    threads, so the workers together use the cores once.
    """

    def __init__(self, workers: int | None = None):
        self.workers = workers or usable_cores()
        self.threads = max(1, usable_cores() // self.workers)
        self.description = f"{self.workers} local worker process{'es' if self.workers != 1 else ''}"

    def run(self, fn, bases, tasks):
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        pending = dict(enumerate(tasks))  # index -> args, not yet returned
        losses = dict.fromkeys(pending, 0)
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        started = context.SimpleQueue()
        while pending:
            # tasks that were running when a worker died go first, one at a time, so that only
            # the one that kills its worker is charged again, not those that ran beside it
            suspects = {i: args for i, args in pending.items() if losses[i]}
            batch, workers = (suspects, 1) if suspects else (pending, min(self.workers, len(pending)))
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(bases, started))
            try:
                futures = {pool.submit(_call_local, fn, i, args + (self.threads,)): i for i, args in batch.items()}
                broken = False
                while futures and not broken:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        i = futures.pop(f)
                        try:
                            value = f.result()
                        except BrokenProcessPool:
                            broken = True  # a worker died: every unfinished task of this pool is lost
                            continue
                        except Exception as exc:  # the task's own error: report it, go on
                            value = exc
                        del pending[i]
                        yield i, value
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
            # the dead worker took the pool with it: the tasks under way in any worker are lost
            # (a loss each); those still queued are simply submitted again
            running = set()
            while not started.empty():
                running.add(started.get())
            for i in sorted(running & set(pending)):
                losses[i] += 1
                if losses[i] >= MAX_LOSSES:
                    del pending[i]
                    yield i, LostWorkerError(f"a worker process died while running it, {MAX_LOSSES} times")


# ---- dask.distributed ---------------------------------------------------------------------


def _keep(bases):
    return bases


def _call_dask(fn, bases, args):
    return fn(bases, *args)


class DaskExecutor:
    """Tasks on a ``dask.distributed`` cluster: ``address`` is a scheduler (``tcp://host:8786``)
    or ``"local"`` (a ``LocalCluster`` of ``workers`` processes, one thread each, closed at
    the end). Results come back to the client; the workers need softraster installed, no
    shared files.
    """

    def __init__(self, address: str, workers: int | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("--dask needs dask.distributed: pip install 'softraster[dask]'") from None
        self._cluster = None
        self.threads = None  # a remote worker's Numba uses its machine's cores
        if address == "local":
            n = workers or usable_cores()
            self.threads = max(1, usable_cores() // n)
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self._cluster)
            self.description = f"a local Dask cluster of {n} worker process{'es' if n != 1 else ''}"
        else:
            if workers:
                raise ValueError(f"--workers sets a local cluster's size; the cluster at {address} has the workers "
                                 "its 'dask worker' commands started")
            try:
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
            except OSError as exc:
                raise ValueError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
            self.description = f"the Dask cluster at {address}"

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def run(self, fn, bases, tasks):
        from distributed import as_completed

        with warnings.catch_warnings():
            # a scene file's meshes make a large graph; they are sent once and kept
            warnings.filterwarnings("ignore", message=".*Large object.*")
            # bases as a task (not scatter): if every worker holding it dies it is rebuilt
            shared = self.client.submit(_keep, bases, pure=False)
            futures = {self.client.submit(_call_dask, fn, shared, args + (self.threads,), pure=False): i
                       for i, args in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                i = futures[future]
                try:
                    value = future.result()
                except Exception as exc:  # the task's error, or distributed.KilledWorker
                    value = exc
                future.release()
                yield i, value
        finally:
            for future in futures:
                future.cancel()
            shared.cancel()
