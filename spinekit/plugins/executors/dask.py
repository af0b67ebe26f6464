"""Executor `dask`: runs items on a dask.distributed cluster (optional extra ``spinekit[dask]``).

``dask`` starts a LocalCluster of ``workers`` worker processes (default ``os.cpu_count()``), one
thread each (``threads_per_worker=1``: the solvers are not thread-safe and each worker keeps its
own caches), without a dashboard unless ``dashboard=true``. ``dask:scheduler=tcp://HOST:8786``
uses an existing scheduler instead (its workers must have spinekit installed and see the batch's
output folder).

BLAS threads: for a LocalCluster the worker processes get OMP_NUM_THREADS, OPENBLAS_NUM_THREADS,
MKL_NUM_THREADS … = ``blas_threads`` (default 1) through ``distributed.nanny.pre-spawn-environ``
(set before the worker process starts, hence before numpy loads; values already in this
process's environment are overridden while the cluster starts). Workers of an existing cluster
must be started with them, e.g. ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
dask worker tcp://HOST:8786 --nworkers 4 --nthreads 1`` (docs/batch.md).

The LocalCluster's worker processes ignore SIGINT (`_dask_worker.IgnoreInterrupt`): a terminal's
Ctrl-C reaches them too, and the batch stops them itself.

dask is imported only when the executor starts (entering it, or the first ``map``); a missing
dask is a ``P705`` error naming the extra to install.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, ClassVar

from spinekit.core.errors import Diagnostic, SpinekitError
from spinekit.core.protocols import Executor, OptionProblems, check_worker_options


def _import_distributed():
    try:
        import distributed  # noqa: F401
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise SpinekitError(Diagnostic(
            "--executor", 0, "P705",
            f"executor 'dask' needs dask.distributed, which is not installed ({exc}); "
            "install it with: pip install 'spinekit[dask]'")) from None
    return Client, LocalCluster, as_completed


def _memory_limit_ok(value) -> bool:
    """Whether dask's LocalCluster takes ``value`` as a per-worker memory limit ("auto", a
    number of bytes or a fraction, a size string); checked with dask's parser when dask is
    installed (without it the executor cannot start anyway: P705)."""
    import math

    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return math.isfinite(value) and value >= 0
    if not isinstance(value, str):
        return False
    if value == "auto":  # dask reads this one word, as written
        return True
    try:
        x = float(value)
        return math.isfinite(x) and x >= 0
    except ValueError:
        pass
    try:
        from dask.utils import parse_bytes
    except ImportError:
        return True
    try:
        return parse_bytes(value) >= 0
    except (ValueError, TypeError):
        return False



def _interrupted_sync(record) -> bool:
    """False for the traceback distributed (2026.11) logs when Ctrl-C interrupts one of its
    blocking calls before it started: its ``sync`` cancel callback reads an unset variable
    (NameError "cannot access free variable 'future'"); nothing a user can act on."""
    exc = record.exc_info[1] if record.exc_info else None
    return not (isinstance(exc, NameError) and "free variable 'future'" in str(exc))


def _quiet_interrupted_sync() -> None:
    import logging

    log = logging.getLogger("tornado.application")
    if _interrupted_sync not in log.filters:
        log.addFilter(_interrupted_sync)

class DaskExecutor(Executor):
    """dask.distributed: a LocalCluster of single-threaded worker processes, or a scheduler address."""

    name: ClassVar[str] = "dask"
    description: ClassVar[str] = "dask.distributed: LocalCluster (workers=N) or scheduler=ADDRESS (spinekit[dask])"
    requires: ClassVar[tuple[str, ...]] = ("distributed",)  # imported when the executor starts

    def __init__(self, workers: int = 0, scheduler: str = "", blas_threads: int = 1, dashboard: bool = False,
                 memory_limit: str = "auto"):
        self.workers = workers
        self.scheduler = scheduler
        self.blas_threads = blas_threads
        self.dashboard = dashboard
        self.memory_limit = memory_limit

    def validate(self, source: str = "<plugins>") -> None:
        problems = OptionProblems(source)
        problems.attempt(check_worker_options, "dask", self.workers, self.blas_threads, source)
        problems.check(not (self.scheduler and self.workers), "executor 'dask': give workers (a LocalCluster) or "
                                                              "scheduler (an existing cluster), not both")
        problems.check(_memory_limit_ok(self.memory_limit), f"executor 'dask': memory_limit must be 'auto', 0 (no "
                       f"limit), a number of bytes, a fraction of the memory (0.5) or a size like 4GB, got "
                       f"{self.memory_limit!r}")
        problems.raise_if_any()

    # -- lifecycle -----------------------------------------------------------------------------
    def client(self):
        """The dask Client (started on first use)."""
        c = self.__dict__.get("_client")
        if c is not None:
            return c
        Client, LocalCluster, _ = _import_distributed()
        _quiet_interrupted_sync()
        self.validate()
        if self.scheduler:
            try:
                c = Client(self.scheduler, timeout="10s")
            except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address
                raise SpinekitError(Diagnostic("--scheduler", 0, "P706", f"cannot connect to the dask scheduler "
                                               f"{self.scheduler}: {exc}")) from None
            self.__dict__["_client"] = c
            return c
        import logging

        import dask

        from spinekit.core.blas import blas_env

        env = blas_env(self.blas_threads)
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)  # pre-spawn-environ yields to values already in the environment
        try:
            with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(env),
                                  "distributed.worker.daemon": False}):
                # the scheduler always serves a small HTTP endpoint (/health); on a random port so
                # that a busy 8787 gives no warning, and without the dashboard unless asked for
                # (dashboard_address=None alone does not turn it off). Its logs are silenced below
                # CRITICAL: what fails reaches the batch through the futures (a run's error, a
                # killed worker) and is reported there; a worker's "failed to communicate with
                # scheduler" traceback while Ctrl-C stops the cluster is not
                cluster = LocalCluster(n_workers=self.worker_count(), threads_per_worker=1, processes=True,
                                       dashboard_address=":0", scheduler_kwargs={"dashboard": bool(self.dashboard)},
                                       memory_limit=self.memory_limit, silence_logs=logging.CRITICAL)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        c = Client(cluster)
        from spinekit.plugins.executors._dask_worker import IgnoreInterrupt

        c.register_plugin(IgnoreInterrupt())  # also in a worker the nanny restarts
        self.__dict__["_cluster"] = cluster
        self.__dict__["_client"] = c
        return c

    def __enter__(self):
        self.client()
        return self

    def worker_count(self) -> int:
        c = self.__dict__.get("_client")
        if self.scheduler and c is not None:
            return max(1, len(c.scheduler_info().get("workers", {})))
        return self.workers or os.cpu_count() or 1

    def dashboard_link(self) -> str:
        c = self.__dict__.get("_client")
        return getattr(c, "dashboard_link", "") if c is not None and (self.dashboard or self.scheduler) else ""

    # -- protocol ------------------------------------------------------------------------------
    def imap_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(item))`` as items finish; the first exception propagates."""
        items = list(items)
        if not items:
            return
        _, _, as_completed = _import_distributed()
        c = self.client()
        futures = c.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            c.cancel([f for f in futures if not f.done()])

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list:
        items = list(items)
        out: list = [None] * len(items)
        for i, res in self.imap_unordered(fn, items):
            out[i] = res
        return out

    def close(self) -> None:
        c = self.__dict__.pop("_client", None)
        cluster = self.__dict__.pop("_cluster", None)
        if c is not None:
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:  # noqa: BLE001
                pass

    terminate = close
