"""Many scenarios on Dask (dask.distributed): one executor for ``smc campaign`` and ``smc tune``.

:class:`Executor` is a Dask client: by default on a ``LocalCluster`` of one single-threaded worker
process per core, all on 127.0.0.1 with the dashboard off; with ``scheduler="tcp://HOST:PORT"`` on a
running cluster (``dask scheduler`` and ``dask worker`` processes, see docs/campaigns.md). The workers
need this project installed, as the client has it.

:meth:`Executor.run` takes a base :class:`~smc_control.simulator.Scenario` and the values of every
batch axis ((N,) arrays, names scoped as :func:`smc_control.batch.run_batch` takes them) and ships
them as batches of ``batch_size`` consecutive scenarios, each one :func:`run_batch` call on a worker.
The cut depends on ``batch_size`` only, and batch ``i`` runs with the plant seed
``SeedSequence([seed, i])`` (measurement noise), so every scenario's metrics are the same whatever the
cluster's layout (one process or many, local or remote). Results come back ordered by scenario index.

Ctrl-C (KeyboardInterrupt) while :meth:`Executor.run` waits cancels the batches not finished and
returns what is done (:attr:`Outcome.interrupted`); the caller writes it and exits.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Collection, Iterator, Mapping
from concurrent.futures import CancelledError
from dataclasses import dataclass, replace
from typing import Any, TextIO

import numpy as np

from smc_control.simulator import Scenario

__all__ = ["DEFAULT_BATCH", "Executor", "Outcome", "Progress", "core_count", "run_scenario_batch"]

DEFAULT_BATCH = 250
"""Scenarios per task: one :func:`run_batch` call costs about the same for 1 or 250 scenarios on the
array simulator (its per-period overhead dominates), and 250 scenarios of the 12 s EGR benchmark keep
about 100 MB of traces on a worker."""


IN_FLIGHT = 64
"""Batches on the cluster at once (more are submitted as these finish)."""
POLL_S = 0.2
NO_WORKER_S = 60.0
"""Seconds without any worker (a nanny restarting one takes a few) before a run gives up."""
RESULT_TIMEOUT_S = 120.0


def core_count() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _quiet_distributed() -> None:
    """distributed's loggers (each has its level from dask's config) kept to critical errors."""
    for name in ["distributed", *logging.root.manager.loggerDict]:
        if name.startswith("distributed"):
            logging.getLogger(name).setLevel(logging.CRITICAL)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in the block (only the main thread may change it; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def batch_seed(seed: int, index: int) -> int:
    """The plant seed of batch ``index`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def run_scenario_batch(base: Scenario, values: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """One task on a worker: the batch's metrics, one dict per scenario (scalars only: no traces travel)."""
    from smc_control.batch import run_batch

    _, metrics = run_batch(base, values, workers=1)
    return [{k: v for k, v in m.items() if k != "segments"} for m in metrics]


@dataclass
class Outcome:
    """What :meth:`Executor.run` got: ``metrics[i]`` for scenario i (None if not run, or handed to ``on_batch``
    instead of kept), how many scenarios were done, whether Ctrl-C stopped it, and ``error``: one line when the
    cluster failed it (the scheduler lost, a batch whose workers kept dying, no progress for
    ``SMC_STALL_TIMEOUT_S``)."""

    metrics: list[dict[str, Any] | None]
    interrupted: bool
    wall_s: float
    executor: str
    done: int = 0
    error: str | None = None


class Progress:
    """The progress bar of every command that has one, on a stream (stderr): redrawn in place on a terminal, a
    line every 10 % otherwise (a log keeps a few lines, and a reader of the pipe sees each as it comes).

    :meth:`update` sets the count, :meth:`advance` adds to it (``note``, what was just done, ends the line);
    :meth:`stop` ends the bar, then writes ``<label>: <summary>`` if given. ``enabled=False``: nothing is written.
    """

    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.perf_counter()
        self.last_decile = -1
        self.count = 0
        self._drawn = 0  # the longest line drawn in place: a shorter one is padded over it

    def update(self, done: int, note: str = "") -> None:
        self.count = done
        if not self.enabled:
            return
        elapsed = self.elapsed_s
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else math.inf
        width = 30
        fill = round(width * done / self.total) if self.total else width
        text = (f"{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} "
                f"{rate:.1f}/s, {elapsed:.0f} s, eta {eta:.0f} s" + (f"  {note}" if note else ""))
        if self.tty:
            self._drawn = max(self._drawn, len(text))
            self.stream.write("\r" + text.ljust(self._drawn) + ("\n" if done >= self.total else ""))
        else:
            decile = 10 * done // max(self.total, 1)
            if decile == self.last_decile:
                return
            self.last_decile = decile
            self.stream.write(text + "\n")
        self.stream.flush()

    def advance(self, steps: int = 1, note: str = "") -> None:
        self.update(min(self.count + steps, self.total), note)

    def stop(self, summary: str = "") -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\n")
        if summary:
            self.stream.write(f"{self.label}: {summary}\n")
        self.stream.flush()

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.t0


class Executor:
    """A Dask client on a local cluster (default) or on ``scheduler``; a context manager."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, label: str = "smc") -> None:
        if workers is not None and workers < 1:
            raise ValueError(f"workers = {workers}: must be at least 1")
        if scheduler is not None and workers is not None:
            raise ValueError("--workers is for the local cluster; a --scheduler's cluster has its own workers")
        self.scheduler = scheduler
        self.label = label
        self.n_workers = workers or core_count()
        self.client: Any = None
        self.cluster: Any = None

    def __enter__(self) -> Executor:
        from distributed import Client, LocalCluster

        # distributed's own callbacks can fail while a Ctrl-C interrupts a blocking call (seen here: a NameError in
        # distributed.utils.sync's cancel, logged by tornado with a traceback); what went wrong with the work itself
        # reaches this process through its futures, so tornado's application log is kept to critical errors
        logging.getLogger("tornado.application").setLevel(logging.CRITICAL)
        # a lost scheduler or worker is what the run reports, in one line (Outcome.error, the lost-worker note):
        # distributed's own log of it (tracebacks of the closed comms, the reconnection attempts) is not printed
        _quiet_distributed()

        if self.scheduler is None:
            # the worker processes inherit an ignored SIGINT: Ctrl-C (sent to the whole process group) is for
            # this process, which cancels the work and closes the cluster; the workers do not print tracebacks
            with _sigint_ignored():
                # the scheduler's HTTP server (health and metrics routes) starts even with the dashboard off, by
                # default on port 8787: a second campaign at once warned "Port 8787 is already in use" on stderr.
                # An OS-chosen port on 127.0.0.1 instead
                self.cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
                                            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as err:
                raise ConnectionError(f"cannot reach the Dask scheduler {self.scheduler}: {err}") from None
        _quiet_distributed()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the client and the local cluster (its worker processes end); a second Ctrl-C does not stop it."""
        with _sigint_ignored():
            if self.client is not None:
                self.client.close()
                self.client = None
            if self.cluster is not None:
                self.cluster.close()
                self.cluster = None

    def describe(self) -> str:
        where = self.scheduler or "a local cluster"
        workers = len(self.client.scheduler_info().get("workers", {})) if self.client is not None else 0
        return f"{where} ({workers} workers)"

    def run(self, base: Scenario, values: Mapping[str, np.ndarray], *, batch_size: int = DEFAULT_BATCH,
            seed: int = 0, on_progress: Callable[[int], None] | None = None,
            on_batch: Callable[[int, list[dict[str, Any]]], None] | None = None,
            skip: Collection[int] = (), stall_timeout_s: float | None = None) -> Outcome:
        """Every scenario of ``values`` (name -> (N,) array), in batches; see the module docstring.

        ``on_batch(lo, rows)``: each finished batch (its first scenario's index and its rows), as it finishes; the
        rows are then not kept in :attr:`Outcome.metrics` (a campaign streams them to its file). ``skip``: batch
        indices not to run (done before: ``--resume``). At most :data:`IN_FLIGHT` batches are on the cluster at
        once, so the client's memory does not grow with the scenario count. A worker that dies has its batch
        rescheduled by the scheduler (on the other workers, or on the one its nanny restarts); a lost worker is
        told on stderr in one line. No batch finished for ``stall_timeout_s`` (default ``SMC_STALL_TIMEOUT_S``), no
        worker for :data:`NO_WORKER_S`, the scheduler lost, or a batch whose workers died
        ``distributed.scheduler.allowed-failures`` times: the run stops with :attr:`Outcome.error` set (the
        batches done are kept)."""
        from distributed.scheduler import KilledWorker

        from smc_control.limits import limit

        if batch_size < 1:
            raise ValueError(f"batch size {batch_size}: must be at least 1")
        stall = limit("SMC_STALL_TIMEOUT_S") if stall_timeout_s is None else stall_timeout_s
        arrays = {k: np.asarray(v, dtype=float) for k, v in values.items()}
        n = len(next(iter(arrays.values())))
        metrics: list[dict[str, Any] | None] = [None] * (0 if on_batch is not None else n)
        skipped = set(skip)
        todo = [(i, lo) for i, lo in enumerate(range(0, n, batch_size)) if i not in skipped]
        t0 = time.perf_counter()
        where = self.describe()
        active: dict[Any, tuple[int, int]] = {}
        done = 0
        stamp = f"{time.time_ns()}"

        def submit(i: int, lo: int) -> None:
            chunk = {k: v[lo:lo + batch_size] for k, v in arrays.items()}
            task = replace(base, seed=batch_seed(seed, i))
            fut = self.client.submit(run_scenario_batch, task, chunk, key=f"scenarios-{seed}-{i}-{n}-{stamp}",
                                     pure=False)
            active[fut] = (i, lo)

        def outcome(error: str | None = None, interrupted: bool = False) -> Outcome:
            if active:
                with contextlib.suppress(Exception):
                    self.client.cancel(list(active))
            if error is not None:  # Dask's reasons may span lines: the command reports one
                error = " ".join(error.split())
            return Outcome(metrics, interrupted, time.perf_counter() - t0, where, done, error)

        queue = iter(todo)
        last_progress = time.monotonic()
        no_worker_since: float | None = None
        workers_seen = self._workers()
        checked = time.monotonic()
        try:
            for i, lo in itertools.islice(queue, IN_FLIGHT):
                submit(i, lo)
            while active:
                finished = [f for f in active if f.status != "pending"]
                now = time.monotonic()
                if now - checked >= POLL_S:  # the cluster's health, a few times a second
                    checked = now
                    if self.client.status not in ("running", "newly-created"):
                        return outcome(f"lost the Dask scheduler (client {self.client.status})")
                    current = self._workers()
                    if lost := workers_seen - current:
                        print(f"{self.label}: {len(lost)} Dask worker(s) lost; their batches are rescheduled",
                              file=sys.stderr, flush=True)
                    workers_seen = current
                    no_worker_since = None if current else (no_worker_since or now)
                    if no_worker_since is not None and now - no_worker_since > NO_WORKER_S:
                        return outcome(f"no Dask worker for {NO_WORKER_S:.0f} s")
                    if now - last_progress > stall:
                        return outcome(f"no batch finished for {stall:.0f} s (SMC_STALL_TIMEOUT_S)")
                if not finished:
                    time.sleep(POLL_S / 4)
                    continue
                for fut in finished:
                    i, lo = active.pop(fut)
                    try:
                        rows = fut.result(timeout=RESULT_TIMEOUT_S)
                    except KilledWorker as err:
                        return outcome(f"batch {i} killed every worker that ran it ({err.__class__.__name__})")
                    except CancelledError as err:
                        return outcome(f"lost the Dask scheduler (batch {i} cancelled: {err})")
                    except (OSError, TimeoutError) as err:
                        return outcome(f"lost the Dask scheduler ({type(err).__name__}: {err})")
                    if on_batch is not None:
                        on_batch(lo, rows)
                    else:
                        metrics[lo:lo + len(rows)] = rows
                    done += len(rows)
                    last_progress = time.monotonic()
                    if on_progress is not None:
                        on_progress(done)
                    nxt = next(queue, None)
                    if nxt is not None:
                        submit(*nxt)
        except KeyboardInterrupt:
            return outcome(interrupted=True)
        except BaseException:  # a batch failed (a refused parameter...): the others are not wanted
            outcome()
            raise
        return outcome()

    def _workers(self) -> set[str]:
        """The addresses of the cluster's workers (a worker its nanny restarted has a new one)."""
        try:
            return set(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        except Exception:  # the scheduler gone: the client's status tells it
            return set()
