"""Where an offline build's independent jobs run: this process, a local process pool, or a
Dask cluster.

A build (the dataset's conditions, in batches) is a list of independent jobs sharing one
read-only payload (the physics, the bridge's modes, …). Every job goes through one function
boundary, whatever runs it::

    fn(job, shared, progress) -> result

``fn`` is a module-level function (pickled by reference, so every worker must import the same
rths), ``progress(n)`` reports ``n`` units of work just done (the caller's unit, e.g.
condition-steps) and ``result`` is picklable. :meth:`Executor.run` returns the results in job
order, whatever order the jobs finish in, and calls its ``on_progress`` in the calling thread
only. A job that raises makes :meth:`Executor.run` raise (the pending jobs are cancelled); a
lost worker or cluster raises :class:`ClusterError`. Nothing here writes a file: the caller
writes its output only once every result is in, so a failed build leaves nothing behind.

Executors:

- :class:`InProcess`: the jobs one after another in this process (one worker, or one job).
- :class:`ProcessPool`: spawned local processes, each with one BLAS/OpenMP thread.
- :class:`DaskCluster`: a dask.distributed scheduler (``tcp://HOST:PORT``, the optional
  ``cluster`` extra), or a ``LocalCluster`` of N worker processes started here (``local:N``).
  The shared payload is one task of the graph that every job depends on (a copy lost with its
  worker is made again from the graph, where scattered data would be gone); progress comes
  back as the scheduler's events of a topic unique to the run. Before any job it checks that
  every worker runs the same Python, numerics libraries and rths source as this process
  (:func:`environment_fingerprint`), since a worker with other code or other library builds
  would give other bits.

:func:`open_executor` picks one from the command line's ``--scheduler`` and ``--workers``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import platform
import queue
import re
import time
import uuid
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack, contextmanager, suppress
from importlib.metadata import PackageNotFoundError, version
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol, TypeVar

from daemon.errors import ExitCode, InputError, RthsError

__all__ = [
    "LIBRARIES",
    "ClusterError",
    "DaskCluster",
    "Executor",
    "InProcess",
    "JobFn",
    "ProcessPool",
    "environment_fingerprint",
    "open_executor",
    "parse_scheduler",
]

J = TypeVar("J")
S = TypeVar("S")
R = TypeVar("R")

Progress = Callable[[int], None]
JobFn = Callable[[J, S, Progress], R]
"""``fn(job, shared, progress) -> result``: one job of a build, run wherever the executor
puts it."""

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
LIBRARIES: tuple[str, ...] = ("numpy", "scipy", "numba")
"""The libraries whose versions a Dask worker must share with this process by default: those
the dataset's simulation computes with (a backend computing with another passes its own)."""
_SOURCE_PACKAGES = ("daemon", "substructures", "messages")
_POLL_S = 0.1
_PROGRESS_FLUSH_S = 10.0
"""Longest a process pool waits, once every job is done, for progress reports still on their
way (s): a loaded machine runs a worker's queue feeder late."""


class ClusterError(RthsError):
    """The Dask scheduler cannot be reached, has no workers, runs other code, or lost a worker
    or its connection during a build. Nothing was written."""

    exit_code = ExitCode.STARTUP_FAILURE


class Executor(Protocol):
    """Runs a build's independent jobs; see the module's docstring for the contract."""

    @property
    def description(self) -> str:
        """Where the jobs run, for a progress bar and a report (e.g. ``2 worker process(es)``)."""
        ...

    @property
    def kind(self) -> str:
        """``in-process``, ``process-pool`` or ``dask``."""
        ...

    @property
    def n_workers(self) -> int:
        """Worker processes the jobs share (-)."""
        ...

    def run(
        self,
        fn: JobFn[J, S, R],
        jobs: Sequence[J],
        shared: S,
        on_progress: Progress,
    ) -> list[R]:
        """``[fn(job, shared, progress) for job in jobs]``, wherever the executor runs them."""
        ...


def _collect(results: dict[int, R], n: int) -> list[R]:
    """The results in job order (every job has one)."""
    return [results[i] for i in range(n)]


# ------------------------------------------------------------------------------ this process


class InProcess:
    """The jobs one after another in this process."""

    kind = "in-process"
    description = "1 worker (this process)"
    n_workers = 1

    def run(
        self, fn: JobFn[J, S, R], jobs: Sequence[J], shared: S, on_progress: Progress
    ) -> list[R]:
        return [fn(job, shared, on_progress) for job in jobs]


# ------------------------------------------------------------------------------ local pool

_QUEUE: Any = None


def _init_pool_worker(progress_queue: Any) -> None:
    global _QUEUE
    _QUEUE = progress_queue


def _pool_report(n: int) -> None:
    if _QUEUE is not None:
        _QUEUE.put(n)


def _pool_job(fn: JobFn[J, S, R], number: int, job: J, shared: S) -> tuple[int, R, int]:
    """One job in a pool worker; its progress goes to the parent's queue. Returns the job's
    number, its result and how many progress reports it sent (which may still be on their
    way when the result is in)."""
    sent = 0

    def report(n: int) -> None:
        nonlocal sent
        sent += 1
        _pool_report(n)

    return number, fn(job, shared, report), sent


class _SingleThreadedBlas:
    """Environment for spawned workers: one BLAS/OpenMP thread each (restored on exit)."""

    def __enter__(self) -> None:
        self._saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        for k in _THREAD_VARS:
            os.environ[k] = "1"

    def __exit__(self, *exc: object) -> None:
        for k, v in self._saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class ProcessPool:
    """Spawned worker processes on this machine, one BLAS/OpenMP thread each.

    Parameters
    ----------
    workers
        Worker processes (-), at least 1; never more than there are jobs.
    """

    kind = "process-pool"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise InputError(f"workers must be at least 1, got {workers}")
        self.n_workers = workers

    @property
    def description(self) -> str:
        return f"{self.n_workers} worker process(es)"

    def run(
        self, fn: JobFn[J, S, R], jobs: Sequence[J], shared: S, on_progress: Progress
    ) -> list[R]:
        if not jobs:
            return []
        ctx = get_context("spawn")
        progress_queue = ctx.Queue()
        results: dict[int, R] = {}
        counts = {"sent": 0, "got": 0}  # progress reports: the finished jobs' own count, taken

        def drain(timeout: float) -> None:
            try:
                on_progress(progress_queue.get(timeout=timeout))
                counts["got"] += 1
                while True:
                    on_progress(progress_queue.get_nowait())
                    counts["got"] += 1
            except queue.Empty:
                pass

        with (
            _SingleThreadedBlas(),
            ProcessPoolExecutor(
                max_workers=min(self.n_workers, len(jobs)),
                mp_context=ctx,
                initializer=_init_pool_worker,
                initargs=(progress_queue,),
            ) as pool,
        ):
            pending: set[Future[tuple[int, R]]] = {
                pool.submit(_pool_job, fn, i, job, shared) for i, job in enumerate(jobs)
            }
            try:
                while pending:
                    done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                    for fut in done:
                        try:
                            i, res, sent = fut.result()
                        except BrokenProcessPool as exc:
                            raise RthsError(
                                f"a worker process died ({exc}); nothing was written"
                            ) from None
                        results[i] = res
                        counts["sent"] += sent
                    drain(0.0 if done else 0.05)
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
            # a worker's last reports travel on its queue's feeder thread and may come after
            # its result: every report of the finished jobs is taken (bounded) before the end
            end = time.monotonic() + _PROGRESS_FLUSH_S
            while counts["got"] < counts["sent"] and time.monotonic() < end:
                drain(0.1)
        return _collect(results, len(jobs))


# ------------------------------------------------------------------------------ Dask


def _source_digest() -> str:
    """sha256 over the path and bytes of every .py file of rths's packages, in path order."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for package in _SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(path.read_bytes())
    return "sha256:" + h.hexdigest()


def environment_fingerprint(libraries: Sequence[str] = LIBRARIES) -> dict[str, str]:
    """What a job's bits depend on besides its inputs: the Python version, the versions of
    ``libraries`` (absent ones omitted), and the digest of rths's source."""
    out = {"python": platform.python_version()}
    for name in libraries:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    out["rths source"] = _source_digest()
    return out


def _fingerprint_differences(here: dict[str, str], there: dict[str, str]) -> list[str]:
    keys = list(dict.fromkeys([*here, *there]))
    return [
        f"{k} {there.get(k, 'absent')} (here {here.get(k, 'absent')})"
        for k in keys
        if here.get(k) != there.get(k)
    ]


_SCHEDULER = re.compile(
    r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[^\s:/\[\]]+):(?P<port>\d+)"
)
_LOCAL = re.compile(r"local:(?P<n>\d+)")
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def parse_scheduler(address: str) -> str | int:
    """A ``--scheduler`` value: the scheduler's address (``tcp://`` added where no scheme is
    given), or the worker count N of ``local:N``.

    Raises
    ------
    InputError
        Neither ``SCHEME://HOST:PORT`` (scheme tcp, tls, ws, wss or ucx; port 1–65535),
        ``HOST:PORT`` nor ``local:N`` (N ≥ 1).
    """
    m = _LOCAL.fullmatch(address)
    if m is not None:
        n = int(m["n"])
        if n < 1:
            raise InputError(f"--scheduler {address}: a local cluster needs at least 1 worker")
        return n
    m = _SCHEDULER.fullmatch(address)
    if m is None:
        raise InputError(
            f"--scheduler {address!r}: not a scheduler address; expected tcp://HOST:PORT "
            "(the address `dask scheduler` prints) or local:N"
        )
    scheme = m["scheme"] or "tcp"
    if scheme not in _SCHEMES:
        raise InputError(
            f"--scheduler {address}: unknown scheme {scheme!r}; one of {', '.join(_SCHEMES)}"
        )
    port = int(m["port"])
    if not 1 <= port <= 65535:
        raise InputError(f"--scheduler {address}: port {port} is not in 1–65535")
    return f"{scheme}://{m['host']}:{port}"


def _dask_report(topic: str, number: int) -> Progress:
    """Progress of job ``number`` as events ``[number, units done so far in this attempt]``: a
    job rerun after its worker died starts again from 0, and is not counted twice."""
    from distributed import get_worker

    worker = get_worker()
    done = [0]

    def report(n: int) -> None:
        done[0] += int(n)
        worker.log_event(topic, [number, done[0]])

    return report


def _identity(x: S) -> S:
    return x


def _dask_job(fn: JobFn[J, S, R], number: int, job: J, shared: S, topic: str) -> R:
    """One job on a Dask worker; its progress goes to the scheduler's events of ``topic``."""
    return fn(job, shared, _dask_report(topic, number))


def _dask_modules() -> tuple[Any, Any]:
    try:
        import distributed
        from distributed.comm.core import CommClosedError
    except ImportError:
        raise InputError(
            "--scheduler needs dask.distributed, which is not installed: "
            "pip install 'rths[cluster]' (or pip install 'dask[distributed]')"
        ) from None
    return distributed, CommClosedError


class DaskCluster:
    """A dask.distributed cluster: connected to on entry, closed on exit.

    Parameters
    ----------
    scheduler
        ``SCHEME://HOST:PORT`` of a running scheduler (``dask scheduler``, with workers started
        by ``dask worker SCHEDULER --nthreads 1``), or ``local:N``: a ``LocalCluster`` of N
        worker processes, one thread each, started here for the build and closed after it.
    timeout_s
        Seconds to wait for the connection and for the first worker (s).
    libraries
        Libraries whose versions every worker must share with this process.
    """

    kind = "dask"

    def __init__(
        self, scheduler: str, timeout_s: float = 10.0, libraries: Sequence[str] = LIBRARIES
    ) -> None:
        if timeout_s <= 0:
            raise InputError(f"--connect-timeout must be positive, got {timeout_s} s")
        self.scheduler = scheduler
        self.timeout_s = timeout_s
        self.libraries = tuple(libraries)
        self._target = parse_scheduler(scheduler)
        self._distributed, self._comm_closed = _dask_modules()
        self._stack = ExitStack()
        self._client: Any = None
        self.address = ""
        self.n_workers = 0

    @property
    def description(self) -> str:
        # a local cluster's address lives only as long as the build: not worth a user's reading
        where = "local cluster" if isinstance(self._target, int) else self.address
        return f"Dask {where}, {self.n_workers} worker(s)"

    def __enter__(self) -> DaskCluster:
        try:
            self._open()
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def _start_local(self, n_workers: int) -> str:
        """A LocalCluster of ``n_workers`` processes for this build; its scheduler's address."""
        try:
            with warnings.catch_warnings():
                # its scheduler's HTTP endpoint moves off a port in use (8787) by itself
                warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
                cluster = self._stack.enter_context(
                    self._distributed.LocalCluster(
                        n_workers=n_workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                        # its workers' start and stop are this build's business, not the
                        # user's (a heartbeat racing the close logs a traceback); a failed job
                        # or a lost worker reaches the build as its own error
                        silence_logs=logging.CRITICAL,
                    )
                )
        except (OSError, RuntimeError) as exc:
            raise ClusterError(f"--scheduler {self.scheduler}: cannot start ({exc})") from None
        return str(cluster.scheduler_address)

    def _open(self) -> None:
        d = self._distributed
        t = self._target
        address = self._start_local(t) if isinstance(t, int) else t
        self.address = address
        try:
            self._client = self._stack.enter_context(
                d.Client(address, timeout=self.timeout_s, set_as_default=False)
            )
        except (OSError, TimeoutError) as exc:
            raise ClusterError(
                f"Dask scheduler {address}: cannot connect within {self.timeout_s:g} s ({exc}); "
                "is `dask scheduler` running there, and is the port reachable from here?"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=self.timeout_s)
        except (OSError, TimeoutError):
            raise ClusterError(
                f"Dask scheduler {address}: no worker joined within {self.timeout_s:g} s; "
                f"start some with `dask worker {address} --nthreads 1`"
            ) from None
        self._check_workers(address)

    def _check_workers(self, address: str) -> None:
        """Every worker runs the same Python, numerics libraries and rths source as here."""
        try:
            found = self._client.run(environment_fingerprint, self.libraries)
        except Exception as exc:
            raise ClusterError(
                f"Dask scheduler {address}: its workers cannot run rths ({type(exc).__name__}: "
                f"{exc}); install the same rths on every worker"
            ) from None
        here = environment_fingerprint(self.libraries)
        bad = {w: _fingerprint_differences(here, fp) for w, fp in found.items()}
        bad = {w: diff for w, diff in bad.items() if diff}
        if bad:
            lines = "; ".join(f"worker {w}: {', '.join(diff)}" for w, diff in sorted(bad.items()))
            raise ClusterError(
                f"Dask scheduler {address}: workers run other code or libraries than this "
                f"machine, which would change the results' bits: {lines}"
            )
        self.n_workers = len(found)

    def run(
        self, fn: JobFn[J, S, R], jobs: Sequence[J], shared: S, on_progress: Progress
    ) -> list[R]:
        if self._client is None:
            raise RuntimeError("DaskCluster.run outside its with block")
        if not jobs:
            return []
        client = self._client
        run_id = uuid.uuid4().hex[:12]
        topic = f"rths-progress-{run_id}"
        events: queue.SimpleQueue[tuple[int, int]] = queue.SimpleQueue()
        client.subscribe_topic(topic, lambda event: events.put((event[1][0], event[1][1])))
        counted: dict[int, int] = {}  # per job, the most units it has reported

        def take(event: tuple[int, int]) -> None:
            number, done = event
            if done > counted.get(number, 0):
                on_progress(done - counted.get(number, 0))
                counted[number] = done

        def drain() -> None:
            try:
                while True:
                    take(events.get_nowait())
            except queue.Empty:
                pass

        futures: list[Any] = []
        try:
            try:
                # a task, not scattered data: a copy lost with its worker is made again
                payload = client.submit(_identity, shared, key=f"rths-{run_id}-shared", pure=False)
                futures = [
                    client.submit(
                        _dask_job, fn, i, job, payload, topic, key=f"rths-{run_id}-{i}", pure=False
                    )
                    for i, job in enumerate(jobs)
                ]
            except (OSError, TimeoutError, self._comm_closed) as exc:
                raise self._lost(exc) from None
            results: dict[int, R] = {}
            pending = dict(enumerate(futures))
            while pending:
                for i, fut in [(i, f) for i, f in pending.items() if f.done()]:
                    results[i] = self._result(fut, i)
                    del pending[i]
                drain()
                if pending:
                    time.sleep(_POLL_S)
            # the last events may trail the results: wait a moment for them
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                try:
                    take(events.get(timeout=0.1))
                except queue.Empty:
                    break
            return _collect(results, len(jobs))
        finally:
            for fut in futures:
                if not fut.done():
                    fut.cancel()
            with suppress(Exception):  # the connection may be gone already
                client.unsubscribe_topic(topic)

    def _result(self, fut: Any, number: int) -> Any:
        d = self._distributed
        try:
            return fut.result()
        except d.KilledWorker as exc:
            raise ClusterError(
                f"Dask scheduler {self.address}: job {number} lost its worker every time it ran "
                f"({exc}); nothing was written"
            ) from None
        except (d.client.FutureCancelledError, d.CancelledError) as exc:
            raise ClusterError(
                f"Dask scheduler {self.address}: job {number} was cancelled ({exc}): the "
                "connection to the scheduler was lost or the cluster shut down; nothing was "
                "written"
            ) from None
        except (OSError, TimeoutError, self._comm_closed) as exc:
            raise self._lost(exc) from None

    def _lost(self, exc: BaseException) -> ClusterError:
        return ClusterError(
            f"Dask scheduler {self.address}: lost the connection ({type(exc).__name__}: {exc}); "
            "nothing was written"
        )


# ------------------------------------------------------------------------------ choosing


@contextmanager
def open_executor(
    scheduler: str | None,
    workers: int,
    n_jobs: int | None = None,
    *,
    timeout_s: float = 10.0,
    libraries: Sequence[str] = LIBRARIES,
) -> Iterator[Executor]:
    """The executor of ``--scheduler`` / ``--workers``, open for the ``with`` block.

    No scheduler: :class:`InProcess` when ``workers`` is 1 or there is one job (``n_jobs``),
    else a :class:`ProcessPool` of ``workers``. A scheduler: a :class:`DaskCluster`, connected
    (or, for ``local:N``, started) here and closed on exit, within ``timeout_s`` (s), whose
    workers must share this process's versions of ``libraries``.
    """
    if scheduler is None:
        if workers < 1:
            raise InputError(f"workers must be at least 1, got {workers}")
        yield InProcess() if workers == 1 or n_jobs == 1 else ProcessPool(workers)
        return
    with DaskCluster(scheduler, timeout_s=timeout_s, libraries=libraries) as cluster:
        yield cluster
