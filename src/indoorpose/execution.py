"""One way to run many independent tasks: in this process, on an in-process Dask ``LocalCluster``, or on a running
Dask scheduler (``dask scheduler`` / ``dask worker``, Kubernetes, SLURM through dask-jobqueue).

:class:`Executor` takes a top-level function and a list of argument tuples, and gives the results in the tasks'
order, whatever the order they finish in and however many workers ran them; each task carries its own seed, so
the results do not depend on the workers. A task that raises (its own input is bad) becomes a
:class:`TaskFailure` naming it, and the others finish; a worker that dies costs only its tasks, which Dask runs
again elsewhere. :meth:`Executor.imap` streams: a bounded number of tasks is in flight, the results come in input
order, memory stays flat over any number of inputs.

Where the work goes (:class:`ExecutionConfig`): ``local`` (the default) starts a ``distributed.LocalCluster`` of
``workers`` processes (default: the cores this process may use), one thread each; with one worker or a single
task it runs in this process and imports nothing of Dask, so single runs start as fast as before.
``serial`` always runs in this process. Any other value is a scheduler address (``tcp://host:8786``). Workers of a
remote scheduler read inputs from the paths they are given, so those must be on a filesystem they share, unless
``ship_inputs`` (``--ship-inputs``): then the commands send the files' bytes with the tasks
(:mod:`indoorpose._io.shipped`).
``INDOORPOSE_SCHEDULER`` and ``INDOORPOSE_WORKERS`` set the defaults.

Written here over Dask's futures API because what the commands need on top of it (results in input order with a
bounded window, failures by name, one progress callback, the summary) is a few dozen lines of glue.
"""

from __future__ import annotations

import os
import time
import traceback
import uuid
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Sequence

from indoorpose.kernels import compiled_kernels, use_compiled_kernels

__all__ = ["ExecutionConfig", "Executor", "TaskFailure", "RunSummary", "available_cores", "max_local_workers",
           "probe_scheduler", "SCHEDULER_ENV",
           "WORKERS_ENV"]

SCHEDULER_ENV = "INDOORPOSE_SCHEDULER"
WORKERS_ENV = "INDOORPOSE_WORKERS"


#: local workers per core at most (each is a process with its own interpreter and memory)
MAX_WORKERS_PER_CORE = 4

#: seconds to wait for a scheduler's handshake, and for a scheduler without workers to get one
CONNECT_TIMEOUT_S = 10.0
WORKER_WAIT_S = 30.0


def _nproc_limit() -> int | None:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_NPROC)
    except (ImportError, OSError, ValueError, AttributeError):
        return None
    return None if soft == resource.RLIM_INFINITY else int(soft)


def max_local_workers() -> int:
    """The most local workers this machine allows: :data:`MAX_WORKERS_PER_CORE` a core, and under half the
    process limit (``ulimit -u``; each worker is a process and its nanny another)."""
    n = MAX_WORKERS_PER_CORE * available_cores()
    lim = _nproc_limit()
    return max(1, min(n, lim // 4)) if lim is not None else n


def split_address(address: str) -> tuple[str, str, str]:
    """``(scheme, host, port)`` of a scheduler address (``tcp://`` when none is given; parts as typed)."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host, _, port = rest.rpartition(":")
    return scheme, host, port


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Check that a ``tcp://`` address answers as a Dask server before Dask's client reads from it.

    A Dask server sends its handshake as soon as a connection opens, framed by an 8-byte little-endian length; a
    server of another kind sends other bytes (which Dask would read as a length of exabytes and try to allocate)
    or nothing (Dask's client would wait for ever).

    Raises
    ------
    ValueError
        Nothing listens there, nothing is said within ``timeout_s``, or what is said is not a Dask handshake.
    """
    import socket
    import struct

    scheme, host, port = split_address(address)
    if scheme != "tcp":
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as sock:
            sock.settimeout(timeout_s)
            head = b""
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except socket.timeout:
        raise ValueError(f"--scheduler {address}: the server said nothing within {timeout_s:g} s; a Dask scheduler "
                         "greets every connection (is this the scheduler's address?)") from None
    except OSError as exc:
        raise ValueError(f"--scheduler {address}: cannot reach the Dask scheduler ({exc.strerror or exc})") from None
    if len(head) < 8 or not 0 < struct.unpack("<Q", head)[0] < 1 << 20:
        raise ValueError(f"--scheduler {address}: the server there is not a Dask scheduler (its first bytes are not "
                         "a Dask handshake)")


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ExecutionConfig:
    """Where tasks run.

    Parameters
    ----------
    scheduler : str
        ``local`` (an in-process LocalCluster; this process alone for one worker or one task), ``serial``
        (this process), or a Dask scheduler address (``tcp://host:8786``).
    workers : int, optional
        ``local``: worker processes (default: the available cores). An error with ``serial`` (other than 1) and
        with an address (the cluster's workers are the scheduler's).
    ship_inputs : bool
        With an address only: the commands read their input files here and send the bytes with the tasks, for
        workers that do not share this machine's filesystem (default: the workers open the paths they are given).
    """

    scheduler: str = "local"
    workers: int | None = None
    ship_inputs: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.scheduler, str) or not self.scheduler.strip():
            raise ValueError(f"--scheduler must be local, serial or an address, got {self.scheduler!r}")
        if self.workers is not None and (int(self.workers) != self.workers or self.workers < 1):
            raise ValueError(f"--workers must be a positive whole number, got {self.workers}")
        if self.workers is not None and self.workers > max_local_workers():
            raise ValueError(f"--workers {self.workers}: this machine allows at most {max_local_workers()} local "
                             f"workers ({available_cores()} cores, {MAX_WORKERS_PER_CORE} per core"
                             + (", and its process limit" if _nproc_limit() is not None else "") + ")")
        if self.remote:
            scheme, host, port = split_address(self.scheduler)
            if scheme not in ("tcp", "tls"):
                why = {"ucx": "UCX needs ucx-py and a UCX build, which indoorpose does not install",
                       "inproc": "inproc:// is a scheduler inside this process; use --scheduler local"}.get(
                    scheme, "Dask schedulers listen on tcp:// (or tls://)")
                raise ValueError(f"--scheduler {self.scheduler}: the {scheme}:// scheme is not supported ({why}); "
                                 "give tcp://HOST:PORT")
            if not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"--scheduler {self.scheduler}: expected {scheme}://HOST:PORT (a Dask scheduler's "
                                 "address, as it prints it)")
        if self.workers is not None and self.remote:
            raise ValueError(f"--workers sets the local cluster's size; {self.scheduler} has its own workers")
        if self.workers is not None and self.scheduler == "serial" and self.workers != 1:
            raise ValueError("--workers sets the local cluster's size; serial runs in this process")
        if self.ship_inputs and not self.remote:
            raise ValueError(f"--ship-inputs sends the inputs to the workers of a scheduler at an address; "
                             f"{self.scheduler} runs on this machine, whose files it reads directly")

    @property
    def remote(self) -> bool:
        """Whether the scheduler is an address."""
        return self.scheduler not in ("local", "serial")

    @property
    def n_workers(self) -> int:
        """Workers of a local run (1 for serial)."""
        if self.scheduler == "serial":
            return 1
        return int(self.workers) if self.workers is not None else available_cores()

    @classmethod
    def from_env(cls, scheduler: str | None = None, workers: int | None = None,
                 ship_inputs: bool = False) -> "ExecutionConfig":
        """The options given, else ``INDOORPOSE_SCHEDULER`` / ``INDOORPOSE_WORKERS``, else the defaults.

        Raises
        ------
        ValueError
            A variable that is not a valid value (named).
        """
        sched = scheduler or os.environ.get(SCHEDULER_ENV, "").strip() or "local"
        if workers is None and os.environ.get(WORKERS_ENV, "").strip():
            raw = os.environ[WORKERS_ENV].strip()
            try:
                workers = int(raw)
            except ValueError:
                raise ValueError(f"{WORKERS_ENV}={raw!r} is not a whole number of workers") from None
            if workers < 1:
                raise ValueError(f"{WORKERS_ENV}={raw!r}: at least 1 worker")
            if sched != "local":
                workers = None  # the variable sizes local clusters only
        return cls(sched, workers, ship_inputs)


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: its name and the error (type and message), and the traceback's last lines."""

    name: str
    error: str
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.name}: {self.error}"


@dataclass
class RunSummary:
    """What a run did.

    Attributes
    ----------
    tasks, failures : int
    wall_s : float
        From the first submission to the last result, summed over the executor's batches (a cluster's start-up
        not included).
    busy_s : float
        The tasks' own times added up: one worker would have needed about this long.
    workers : int
    where : str
        ``this process``, ``LocalCluster (N workers)`` or the scheduler's address.
    dashboard : str or None
        The Dask dashboard's address, when there is one.
    """

    tasks: int = 0
    failures: int = 0
    wall_s: float = 0.0
    busy_s: float = 0.0
    workers: int = 1
    where: str = "this process"
    dashboard: str | None = None
    failed: list[TaskFailure] = field(default_factory=list)

    @property
    def distributed(self) -> bool:
        """Whether the tasks ran on workers (not in this process)."""
        return self.where != "this process"

    @property
    def speedup(self) -> float:
        """``busy_s / wall_s``: how much faster than one worker doing the same tasks one after another."""
        return self.busy_s / self.wall_s if self.wall_s > 0 else float("nan")

    def line(self) -> str:
        """One line for the end of a command."""
        return (f"{self.tasks} tasks, {self.failures} with an error, {self.wall_s:.1f} s on {self.where}; "
                f"speed-up over one worker {self.speedup:.2f}x")


def _run_one(fn: Callable, args: tuple, name: str, compiled: bool | None = None) -> tuple[bool, Any, float]:
    """``(ok, result or (error, detail), seconds)``: a task that raises is reported, not propagated. ``compiled``:
    the kernels the submitting process runs (:mod:`indoorpose.kernels`), run by the worker too, so that a result
    does not depend on where its task ran (the two give the same numbers only to rounding)."""
    if compiled is not None:
        use_compiled_kernels(compiled)
    t0 = time.perf_counter()
    try:
        return True, fn(*args), time.perf_counter() - t0
    except Exception as exc:  # the task's own input is bad: report it by name and let the others finish
        tb = traceback.format_exception(exc)
        return False, (f"{type(exc).__name__}: {exc}", "".join(tb[-3:])), time.perf_counter() - t0


def _quiet_shutdown() -> None:
    """In a worker or scheduler process of a closing LocalCluster: only critical messages from Dask from now on."""
    import logging

    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class Executor:
    """Run tasks where :class:`ExecutionConfig` says; a context manager that owns the cluster it starts.

    Parameters
    ----------
    config : ExecutionConfig, optional
    progress : callable, optional
        ``progress(done, total)`` after each task.
    on_start : callable, optional
        Called once with a line saying where the tasks run (and the dashboard), when a cluster is used.
    """

    def __init__(self, config: ExecutionConfig | None = None, progress: Callable[[int, int], None] | None = None,
                 on_start: Callable[[str], None] | None = None) -> None:
        self.config = config or ExecutionConfig()
        self.progress = progress
        self.on_start = on_start
        self.summary = RunSummary()
        self._client: Any = None  # a dask.distributed Client while open
        self._cluster: Any = None  # the LocalCluster this executor started, if any

    # -- the cluster -------------------------------------------------------------------------------------------
    def _in_process(self, n_tasks: int) -> bool:
        c = self.config
        return c.scheduler == "serial" or (c.scheduler == "local" and (c.n_workers <= 1 or n_tasks <= 1))

    def runs_here(self, n_tasks: int) -> bool:
        """Whether ``n_tasks`` tasks would run in this process (serial, one worker, one task, no cluster yet)."""
        return self._client is None and self._in_process(n_tasks)

    def client(self):
        """The Dask client (a LocalCluster is started on first use)."""
        if self._client is not None:
            return self._client
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("running on Dask needs distributed (an indoorpose dependency): pip install "
                             "distributed") from None
        c = self.config
        if c.remote:
            probe_scheduler(c.scheduler)
            try:
                self._client = Client(c.scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s")
            except OSError as exc:
                raise ValueError(f"--scheduler {c.scheduler}: cannot reach the Dask scheduler ({exc})") from None
            n = len(self._client.scheduler_info().get("workers", {}))
            if n == 0:  # tasks sent now would wait for ever
                if self.on_start is not None:
                    self.on_start(f"{c.scheduler} has no workers; waiting up to {WORKER_WAIT_S:g} s for one")
                try:
                    self._client.wait_for_workers(1, timeout=WORKER_WAIT_S)
                except Exception:  # Dask's TimeoutError (its type moved between versions)
                    self._client.close()
                    self._client = None
                    raise ValueError(f"--scheduler {c.scheduler}: the scheduler has no workers (none joined within "
                                     f"{WORKER_WAIT_S:g} s); start some with `dask worker {c.scheduler}`") from None
                n = len(self._client.scheduler_info().get("workers", {}))
            self.summary.where, self.summary.workers = f"{c.scheduler} ({n} workers)", n
        else:
            import logging

            import dask

            # one thread per worker, OpenCV's included: the workers fill the cores (2 workers with OpenCV's pool of
            # 2 threads each tracked 5 % slower on this machine's 2 cores)
            env = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                    "OPENCV_FOR_THREADS_NUM")}
            # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which turns off glibc's adaptive
            # mmap threshold: every large NumPy temporary is then mapped and unmapped again, and the filters'
            # tasks ran 1.4x slower than in a plain process (benchmarks/scale.py). The statistical profiler
            # (a stack sample every 10 ms) is off too: the dashboard's task stream and progress stay.
            spawn = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
                     if k != "MALLOC_TRIM_THRESHOLD_"}
            try:
                with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn,
                                      "distributed.worker.profile.enabled": False}):
                    self._cluster = LocalCluster(n_workers=c.n_workers, threads_per_worker=1, processes=True,
                                                 dashboard_address=":0", silence_logs=logging.ERROR, env=env)
                self._client = Client(self._cluster)
            except Exception as exc:  # Dask's own errors (a timeout, no free port): say what failed and the way out
                raise ValueError(f"cannot start a Dask LocalCluster of {c.n_workers} workers "
                                 f"({type(exc).__name__}: {exc or 'no message'}); --scheduler serial runs the tasks "
                                 "in this process") from exc
            self.summary.where, self.summary.workers = f"a LocalCluster of {c.n_workers} workers", c.n_workers
        self.summary.dashboard = self._dashboard()
        if self.on_start is not None:
            self.on_start(f"running on {self.summary.where}" + (f"; dashboard {self.summary.dashboard}"
                                                                 if self.summary.dashboard else ""))
        return self._client

    def _dashboard(self) -> str | None:
        try:
            import bokeh  # noqa: F401  (distributed serves the dashboard with it: pip install 'indoorpose[dashboard]')
        except ImportError:
            return None
        return getattr(self._client, "dashboard_link", None)

    def share(self, value: Any) -> Any:
        """``value`` for several tasks' arguments: sent to the cluster once (a Dask future the tasks receive as the
        value), or ``value`` itself when the tasks run here."""
        if self.runs_here(2):
            return value
        return self.client().scatter(value, broadcast=False, hash=False)

    def close(self) -> None:
        """Close the client and any cluster this executor started.

        A LocalCluster of ours is told first to keep its shutdown quiet: its scheduler can go before a worker's last
        heartbeat, which Dask logs as an error with a traceback at the end of a run that went well."""
        if self._client is not None and self._cluster is not None:
            try:
                self._client.run(_quiet_shutdown)
                self._client.run_on_scheduler(_quiet_shutdown)
            except Exception:  # a worker gone already: nothing to quiet there
                pass
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- running -----------------------------------------------------------------------------------------------
    def map(self, fn: Callable, tasks: Sequence[tuple], names: Sequence[str] | None = None) -> list:
        """``[fn(*t) for t in tasks]`` where the config says; a task that raised is a :class:`TaskFailure` in its place.

        Parameters
        ----------
        fn : callable
            A module-level function (workers import it by name).
        tasks : sequence of tuple
            The arguments of each task.
        names : sequence of str, optional
            For failures and the dashboard (default ``task 0``, ``task 1``, ...).
        """
        return list(self.imap(fn, tasks, names, window=None))

    def imap(self, fn: Callable, tasks: Iterable[tuple], names: Iterable[str] | None = None,
             window: int | None = 4, total: int | None = None) -> Iterator:
        """Like :meth:`map`, yielding each result in input order as soon as it and all before it are done.

        Parameters
        ----------
        window : int, optional
            Tasks in flight per worker (None: all at once); memory stays flat over any number of tasks.
        total : int, optional
            The number of tasks, for progress, when ``tasks`` has no length.
        """
        tasks_it = iter(tasks)
        names_it = iter(names) if names is not None else None
        if total is None and hasattr(tasks, "__len__"):
            total = len(tasks)  # type: ignore[arg-type]
        total = total or 0
        s = self.summary
        t0 = time.perf_counter()
        wall0 = s.wall_s  # an executor that runs several batches sums their wall times

        def record(k, name, out) -> Any:
            ok, value, secs = out
            s.tasks += 1
            s.busy_s += secs
            s.wall_s = wall0 + time.perf_counter() - t0
            if self.progress is not None:
                self.progress(s.tasks, max(total, s.tasks))
            if ok:
                return value
            failure = TaskFailure(name, *value)
            s.failures += 1
            s.failed.append(failure)
            return failure

        def next_task(k):
            args = next(tasks_it)
            name = next(names_it) if names_it is not None else f"task {k}"
            return args, name

        if self.runs_here(total if total else 2):
            k = 0
            while True:
                try:
                    args, name = next_task(k)
                except StopIteration:
                    return
                yield record(k, name, _run_one(fn, args, name))
                k += 1
        client = self.client()
        t0 = time.perf_counter()  # (the cluster's start is not the tasks' time)
        run_id = uuid.uuid4().hex[:12]
        compiled = compiled_kernels()  # the workers run the kernels this process runs
        limit = None if window is None else max(1, window * max(self.summary.workers, 1))
        pending: deque = deque()
        k = 0
        exhausted = False
        try:
            while True:
                while not exhausted and (limit is None or len(pending) < limit):
                    try:
                        args, name = next_task(k)
                    except StopIteration:
                        exhausted = True
                        break
                    key = f"{getattr(fn, '__name__', 'task')}-{k}-{run_id}"
                    pending.append((name, client.submit(_run_one, fn, args, name, compiled, key=key, pure=False)))
                    k += 1
                if not pending:
                    return
                name, fut = pending.popleft()
                try:
                    out = fut.result()
                except Exception as exc:  # the task killed every worker it ran on (Dask's KilledWorker), or was lost
                    out = (False, (f"{type(exc).__name__}: {exc}", ""), 0.0)
                yield record(k, name, out)
        finally:
            for _, fut in pending:  # interrupted (Ctrl-C) or abandoned: nothing left running
                fut.cancel()
