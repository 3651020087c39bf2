"""Where the runs of a campaign execute: in this process, in a local process pool (``--workers N``)
or on a Dask cluster (``--backend dask``). :func:`dispatch_runs` yields each run's result as it finishes;
a run that cannot come back (its worker died) is yielded as a failed run, so the others go on.
"""

from __future__ import annotations

import multiprocessing as mp
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from scenarios.campaign.plan import RunSpec
from scenarios.campaign.run import ControllerFactory, error_result, execute_run

__all__ = ["BACKENDS", "WORKER_DIED", "check_backend", "dispatch_runs"]

BACKENDS = ("local", "dask")
WORKER_DIED = "worker process died while running this case (killed or crashed), also when run alone"


def check_backend(backend: str, workers: int) -> None:
    """Raise ``ValueError`` unless ``backend`` is one of :data:`BACKENDS` and ``workers`` ≥ 1."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be 'local' or 'dask', got {backend!r}")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")


def dispatch_runs(
    specs: Sequence[RunSpec],
    *,
    backend: str,
    workers: int,
    scheduler: str | None,
    factory: ControllerFactory | None,
    post: Callable[[Any], Mapping[str, Any]] | None = None,
) -> Iterator[dict[str, Any]]:
    """Yield run results (:func:`scenarios.campaign.run.execute_run`) as they finish, from the chosen
    backend. Closing the generator (an interrupted campaign) stops the workers at once."""
    if not specs:
        return
    if backend == "dask":
        yield from _dask_dispatch(specs, workers, scheduler, factory, post)
        return
    if workers <= 1:
        for spec in specs:
            yield execute_run(spec, factory, post)
        return
    yield from _pool_dispatch(specs, workers, factory, post)


def _dask_dispatch(
    specs: Sequence[RunSpec],
    workers: int,
    scheduler: str | None,
    factory: ControllerFactory | None,
    post: Callable[[Any], Mapping[str, Any]] | None,
) -> Iterator[dict[str, Any]]:
    """The runs on a Dask cluster: ``scheduler``'s, or a local one of ``workers`` processes."""
    from distributed import Client, LocalCluster, as_completed  # heavy: only when Dask is asked for

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(
            n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        futures = [
            client.submit(execute_run, spec, factory, post, pure=False, key=f"run-{spec.key}-{spec.digest}")
            for spec in specs
        ]
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:  # the worker died: report the run as failed
                yield error_result(specs[futures.index(fut)], f"dask: {exc}")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _stop_pool(pool: ProcessPoolExecutor, finished: bool) -> None:
    """Shut ``pool`` down; when interrupted (``finished`` False) cancel what is queued and end the
    worker processes now rather than wait for their runs (a Ctrl-C must not hang on them)."""
    if finished:
        pool.shutdown(wait=True)
        return
    processes = list(getattr(pool, "_processes", {}).values())  # no public handle before 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)


def _pool_dispatch(
    specs: Sequence[RunSpec],
    workers: int,
    factory: ControllerFactory | None,
    post: Callable[[Any], Mapping[str, Any]] | None,
) -> Iterator[dict[str, Any]]:
    """The local process pool (spawned workers), robust to a worker that dies.

    At most ``workers`` runs are in flight, so when a worker process dies (killed, out of memory,
    a crash in compiled code) the runs it may have been running are known: the pool is rebuilt, and
    each of them is rerun alone in a one-process pool — if it kills its worker there too it is
    reported as a failed run with that error, and every other run goes on. An exception (including
    KeyboardInterrupt) in the consumer or the dispatcher stops the workers at once; what was already
    yielded (and written by the caller) stays.
    """
    ctx = mp.get_context("spawn")
    queue = deque(specs)
    suspects: deque[RunSpec] = deque()  # in flight when a worker died: each is rerun alone
    while queue or suspects:
        alone = bool(suspects)
        source = suspects if alone else queue
        size = 1 if alone else workers
        pool = ProcessPoolExecutor(max_workers=size, mp_context=ctx)
        pending: dict[Any, RunSpec] = {}
        finished = False
        try:
            broken = False
            while True:
                while not broken and len(pending) < size and source:
                    spec = source.popleft()
                    try:
                        pending[pool.submit(execute_run, spec, factory, post)] = spec
                    except BrokenProcessPool:  # a worker died since the last wait: not this run's doing
                        source.appendleft(spec)
                        broken = True
                if not pending:
                    break
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    spec = pending.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if alone:  # it killed its own worker: this run is the cause
                            yield error_result(spec, WORKER_DIED)
                        else:
                            suspects.append(spec)
                        continue
                    except Exception as exc:  # e.g. a result that cannot be sent back
                        yield error_result(spec, f"worker: {type(exc).__name__}: {exc}")
                        continue
                    yield result
                if broken:
                    for fut, spec in list(pending.items()):  # the other runs in flight
                        fut.cancel()
                        if alone:
                            queue.appendleft(spec)
                        else:
                            suspects.append(spec)
                    pending.clear()
                    break
            finished = True
        finally:
            _stop_pool(pool, finished and not pending)
