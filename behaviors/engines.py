"""Where a sweep's runs execute: local worker processes, or a Dask cluster.

An engine is a context manager (entered before use); its ``run(jobs)`` yields an ``Attempt`` per attempt at a job, as each ends, in any
order: the record's JSON text, or None when the process running it died (the engine then
retries the job, up to ``max_attempts`` in all, and after that reports it as a failed record).
Records are made by ``sweep.execute`` in the worker, so they are the same whichever engine ran
them.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from multiprocessing.connection import wait

from .records import Record
from .sweep import Attempt, execute
from .sweep_file import Job, SweepError

#: attempts at a job whose worker process dies before the job counts as failed
MAX_ATTEMPTS = 3


def _worker_main(conn) -> None:
    """A local worker: run the jobs sent down ``conn`` until told to stop or the parent goes."""
    # the parent handles Ctrl-C and ends its workers; a worker must not print a traceback for it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        conn.send(("started", job.run_id, os.getpid()))
        conn.send(("done", execute(job)))


def map_jobs(fn: Callable, jobs: Sequence, workers: int, progress: Callable[[object], None] | None = None) -> list:
    """[fn(job) for job in jobs], in order, in ``workers`` spawned processes (in this one if 1);
    ``progress`` is called with each result as it comes. For studies whose jobs are not sweep
    records (LocalEngine's)."""
    out = []
    with ExitStack() as stack:
        if workers <= 1:
            results = map(fn, jobs)
        else:
            # spawn, not fork: the parent may already run numba and OpenMP threads
            results = stack.enter_context(ProcessPoolExecutor(
                max_workers=workers, mp_context=multiprocessing.get_context("spawn"))).map(fn, jobs)
        for result in results:
            out.append(result)
            if progress:
                progress(result)
    return out


class LocalEngine:
    """``workers`` processes on this machine, started with spawn (numba's OpenMP layer is not
    fork-safe), each running one job at a time. A worker that dies costs only the job it held:
    the job goes back to the front of the queue and a new worker takes the dead one's place.

    ``on_start(run_id, pid)``, if given, is called when a worker reports it has started a job.
    """

    def __init__(self, workers: int = 2, *, max_attempts: int = MAX_ATTEMPTS, on_start=None):
        if workers < 1 or max_attempts < 1:
            raise SweepError("workers and max_attempts must be at least 1")
        self.workers = int(workers)
        self.max_attempts = int(max_attempts)
        self.on_start = on_start

    def describe(self) -> str:
        return f"{self.workers} local process{'es' if self.workers > 1 else ''}"

    # a context manager like DaskEngine, though its workers live only while run() does
    def __enter__(self) -> LocalEngine:
        return self

    def __exit__(self, *exc) -> None:
        pass

    def run(self, jobs: Sequence[Job]) -> Iterator[Attempt]:
        queue = deque(jobs)
        attempts: dict[str, int] = {}
        ctx = multiprocessing.get_context("spawn")
        # conn -> (process, the job it holds or None)
        live: dict = {}

        def start_worker() -> None:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
            proc.start()
            child.close()
            live[parent] = [proc, None]

        try:
            for _ in range(min(self.workers, len(queue))):
                start_worker()
            while live:
                for conn, slot in list(live.items()):
                    if slot[1] is None:
                        if queue:
                            job = queue.popleft()
                            try:
                                conn.send(job)
                            except OSError:  # it died between two jobs: the job goes to another
                                queue.appendleft(job)
                                continue
                            slot[1] = job
                            attempts[job.run_id] = attempts.get(job.run_id, 0) + 1
                        else:
                            try:
                                conn.send(None)
                            except OSError:  # already gone
                                pass
                            slot[0].join()
                            conn.close()
                            del live[conn]
                if not live:
                    break
                ready = wait([*live, *(slot[0].sentinel for slot in live.values())])
                for conn, (proc, job) in list(live.items()):
                    message = None
                    if conn in ready or proc.sentinel in ready:
                        try:
                            while conn.poll():
                                message = conn.recv()
                                if message[0] == "started" and self.on_start:
                                    self.on_start(message[1], message[2])
                                if message[0] == "done":
                                    break
                        except (EOFError, OSError):
                            message = None
                    if message is not None and message[0] == "done":
                        live[conn][1] = None
                        yield message[1]
                    elif not proc.is_alive():
                        conn.close()
                        del live[conn]
                        proc.join()
                        if job is not None:
                            yield from self._died(job, attempts[job.run_id], proc.exitcode, queue)
                        if queue and len(live) < self.workers:
                            start_worker()
        finally:
            for conn, (proc, _) in live.items():
                proc.terminate()
                proc.join()
                conn.close()

    def _died(self, job: Job, attempt: int, exitcode, queue: deque) -> Iterator[Attempt]:
        timing = {"run": job.run_id, "status": "died", "attempt": attempt, "exitcode": exitcode}
        yield Attempt(job, None, timing)
        if attempt < self.max_attempts:
            queue.appendleft(job)
        else:
            error = f"WorkerDied: its worker process died (exit code {exitcode}) in each of {attempt} attempts"
            yield Attempt(job, Record.failed(job, error).to_json(), {**timing, "status": "failed"})


class DaskEngine:
    """A Dask cluster: the scheduler at ``scheduler`` (tcp://HOST:PORT), or a LocalCluster of
    ``local_workers`` processes of one thread each. Every worker must have beliefbot installed
    (and any map or model file at the same path). A task whose worker dies is rescheduled by
    Dask itself (its ``distributed.scheduler.allowed-failures``, 3 by default); after that
    it is recorded as failed. Use as a context manager: it connects on entry."""

    def __init__(self, *, scheduler: str | None = None, local_workers: int | None = None):
        if (scheduler is None) == (local_workers is None):
            raise SweepError("give the Dask engine a scheduler address or a number of local workers")
        try:
            import distributed
        except ImportError:
            raise SweepError("the Dask engine needs the distributed package: pip install beliefbot[cluster]") from None
        self._distributed = distributed
        self.scheduler = scheduler
        self.local_workers = local_workers
        self._cluster = None
        self._client = None

    def describe(self) -> str:
        return (f"a Dask LocalCluster of {self.local_workers} processes" if self.scheduler is None
                else f"the Dask scheduler at {self.scheduler}")

    def __enter__(self) -> DaskEngine:
        d = self._distributed
        if self.scheduler is None:
            self._cluster = d.LocalCluster(n_workers=self.local_workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
            self._client = d.Client(self._cluster)
        else:
            try:
                self._client = d.Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise SweepError(f"--scheduler {self.scheduler}: cannot connect ({exc})") from None
        return self

    def __exit__(self, *exc) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    @property
    def client(self):
        if self._client is None:
            raise SweepError("the Dask engine is not connected; use it in a with block")
        return self._client

    def run(self, jobs: Sequence[Job]) -> Iterator[Attempt]:
        d = self._distributed
        futures = {self.client.submit(execute, job, key=f"beliefbot-run-{job.run_id}-{uuid.uuid4().hex[:12]}",
                                      pure=False): job for job in jobs}
        try:
            for future in d.as_completed(futures):
                job = futures[future]
                try:
                    yield future.result()
                except d.KilledWorker:
                    error = "WorkerDied: the Dask workers running it died on every attempt (KilledWorker)"
                    yield Attempt(job, Record.failed(job, error).to_json(), {"run": job.run_id, "status": "failed"})
                except Exception as exc:  # the task could not run there (e.g. beliefbot missing on a worker)
                    error = ": ".join(filter(None, (type(exc).__name__, str(exc))))
                    yield Attempt(job, Record.failed(job, error).to_json(), {"run": job.run_id, "status": "failed"})
        finally:
            for future in futures:
                future.cancel()
