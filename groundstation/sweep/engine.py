"""Running a sweep on Dask: batches, retries, resume, progress.

:func:`run_sweep` flies every run of a :class:`~groundstation.sweep.spec.SweepSpec` that
its results folder does not hold yet, on a ``distributed`` cluster:

* **Cluster.** By default a :class:`distributed.LocalCluster` started here and closed at
  the end: one worker process per core, one thread each (a run is single-threaded
  Python; the nanny sets ``OMP_NUM_THREADS=1``), every socket on 127.0.0.1 (the
  scheduler's HTTP routes too, on a free port). Given ``scheduler="tcp://HOST:8786"``,
  an existing cluster instead (``dask scheduler`` and ``dask worker``, README): its
  workers need this package
  installed at the same code version, and the way-point files at the same paths.
* **Resume.** A run's key hashes its settings with the code version
  (:func:`~groundstation.sweep.runs.run_key`); runs whose key is in the folder are
  skipped (``retry_errors`` flies the ``"error"`` ones again; a run refused by a worker
  of other code is always flown again).
* **Batches.** Runs are grouped into tasks of about :data:`TARGET_BATCH_S` seconds of
  work (from one calibration run, flown here first and kept), but small enough that
  every worker gets at least :data:`BATCHES_PER_WORKER` of them, so that scheduling
  costs well under 5 % of the work and the last batches still spread over the workers.
  Batches follow the spec's order, so an interrupted random sweep holds whole draws
  (every crossed run of a draw), and a batch builds each constraint set once.
* **Results as they arrive.** Each finished batch is written at once as its own part,
  atomically (:mod:`groundstation.sweep.store`): Ctrl-C or a killed process loses only
  the batches in flight.
* **Failures.** A task is a pure function of its runs (:func:`~.runs.fly_batch`): a run
  that cannot be set up gives an ``"error"`` row there; an exception is retried by Dask
  (``retries``); a worker that dies mid-batch is replaced by its nanny and the scheduler
  gives the batch to another worker (up to ``distributed.scheduler.allowed-failures``
  deaths, 3 by default). A batch that still fails is split into single runs, each
  retried the same way and submitted up to :data:`SINGLE_RUN_ATTEMPTS` times; a single
  run that still fails is written as an ``"error"`` row with the error's text, never
  dropped.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from groundstation.cli.progress import ProgressBar
from groundstation.sweep.runs import fly_batch, process_code_version, run_key
from groundstation.sweep.spec import SweepSpec
from groundstation.sweep.statistics import failure_reasons
from groundstation.sweep.store import ResultsStore

TARGET_BATCH_S = 10.0
"""Seconds of work a batch aims at: per-task scheduling costs milliseconds."""

BATCHES_PER_WORKER = 4
"""Fewest batches per worker (so the last ones still spread over the workers)."""

DEFAULT_RETRIES = 1
"""Dask retries of a task that raised."""

SINGLE_RUN_ATTEMPTS = 2
"""Times a run split from a failed batch is submitted on its own before its error is
written: a worker's death fails every task it held (queued ones too), so a run that only
sat beside a failing one gets another chance."""

Run = tuple[str, dict[str, Any]]
"""A run as a task gets it: its key and its settings as plain data."""

BatchFunction = Callable[[list[Run], str], list[dict[str, Any]]]


class SweepError(RuntimeError):
    """A sweep that cannot run (no workers, a scheduler that cannot be reached)."""


@dataclass
class SweepOutcome:
    """What one call of :func:`run_sweep` did.

    Attributes
    ----------
    total
        Runs in the spec.
    skipped
        Runs already in the results folder.
    flown
        Runs written by this call (including ``errors``).
    errors
        Runs written as ``"error"``.
    failed
        Flown runs that failed by the spec's criteria (:func:`failure_reasons`).
    batches
        Tasks submitted (splits included).
    split
        Batches that failed and were split into single runs.
    wall_time_s
        Wall time of the call (s).
    workers
        Workers of the cluster.
    """

    total: int
    skipped: int
    flown: int = 0
    errors: int = 0
    failed: int = 0
    batches: int = 0
    split: int = 0
    wall_time_s: float = 0.0
    workers: int = 0
    parts: list[Path] = field(default_factory=list)


def keyed_runs(spec: SweepSpec, version: str) -> list[Run]:
    """Every run of ``spec`` with its key (:func:`run_key`), in the spec's order."""
    return [(run_key(s, version), s.to_row()) for s in spec.runs]


def plan_batches(runs: Sequence[Run], run_time_s: float, workers: int) -> list[list[Run]]:
    """Group ``runs`` into batches of consecutive runs (module docstring)."""
    if not runs:
        return []
    ordered = list(runs)
    per_time = max(1, round(TARGET_BATCH_S / max(run_time_s, 1e-3)))
    per_spread = max(1, math.ceil(len(ordered) / (BATCHES_PER_WORKER * max(workers, 1))))
    size = min(per_time, per_spread)
    return [list(ordered[i : i + size]) for i in range(0, len(ordered), size)]


def calibrate(runs: Sequence[Run], version: str, count: int = 3) -> tuple[float, list[dict]]:
    """Fly up to ``count`` runs spread over ``runs`` here; mean wall time per run (s) and
    their rows."""
    if not runs:
        return 0.0, []
    step = max(1, len(runs) // count)
    chosen = list(runs[::step][:count])
    tic = time.perf_counter()
    rows = fly_batch(chosen, version)
    return (time.perf_counter() - tic) / len(chosen), rows


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    batch_runs: int | None = None,
    retries: int = DEFAULT_RETRIES,
    retry_errors: bool = False,
    progress: Callable[[int, int, int, int], None] | None = None,
    batch_function: BatchFunction = fly_batch,
) -> SweepOutcome:
    """Fly the runs of ``spec`` not yet in ``out`` and write their rows (module docstring).

    Parameters
    ----------
    spec
        The sweep.
    out
        The results folder.
    scheduler
        Address of an existing Dask scheduler; ``None``: a local cluster.
    workers
        Worker processes of the local cluster (default: one per core).
    batch_runs
        Runs per task; ``None``: planned from a calibration run.
    retries
        Dask retries of a task that raised.
    retry_errors
        Fly the runs recorded as ``"error"`` again.
    progress
        Called ``(done, total, failed, errors)`` after every written batch.
    batch_function
        The task (tests substitute one that kills its worker).

    Raises
    ------
    SweepError
        The cluster cannot be started or reached.
    KeyboardInterrupt
        Ctrl-C: the batches written so far stay; the cluster is closed.
    """
    tic = time.perf_counter()
    store = ResultsStore(out)
    store.write_spec(spec.text)
    version = process_code_version()
    runs = keyed_runs(spec, version)
    done = store.done_keys(retry_errors=retry_errors)
    pending = [r for r in runs if r[0] not in done]
    outcome = SweepOutcome(total=len(runs), skipped=len(runs) - len(pending))

    def write(rows: list[dict[str, Any]]) -> None:
        outcome.parts.append(store.write_rows(rows, spec.metrics))
        outcome.flown += len(rows)
        for row in rows:
            outcome.errors += row["status"] == "error"
            outcome.failed += bool(failure_reasons(row, spec.error_bound_m))
        if progress is not None:
            progress(outcome.skipped + outcome.flown, outcome.total, outcome.failed, outcome.errors)

    if not pending:
        store.compact()
        outcome.wall_time_s = time.perf_counter() - tic
        return outcome
    client, cluster = _connect(scheduler, workers)
    try:
        addresses = list(client.scheduler_info(n_workers=-1)["workers"])
        outcome.workers = len(addresses)
        # each worker imports the package and flies a tenth of a second while the
        # calibration run is flown here (a real run: its row is kept)
        warm = [
            client.submit(warm_up, version, pure=False, workers=[a], allow_other_workers=False)
            for a in addresses
        ]
        run_time_s = 1.0
        if batch_runs is None and batch_function is fly_batch:
            run_time_s, rows = calibrate(pending[:1], version, count=1)
            write(rows)
            pending = pending[1:]
        del warm
        if batch_runs is not None:
            batches = [
                list(pending[i : i + batch_runs]) for i in range(0, len(pending), batch_runs)
            ]
        else:
            batches = plan_batches(pending, run_time_s, outcome.workers)
        _run_batches(client, batches, version, retries, batch_function, write, outcome)
    except KeyboardInterrupt:
        # Ctrl-C lands inside distributed's calls: it then logs tracebacks of its own
        # cancelled coroutines while closing, which say nothing about the sweep
        for name in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
        raise
    finally:
        _close(client, cluster)
    store.compact()
    outcome.wall_time_s = time.perf_counter() - tic
    return outcome


def warm_up(version: str) -> None:
    """A worker's first-call costs (imports, the solvers' first calls, the set cache),
    paid once before its first batch."""
    fly_batch([("warm-up", {"duration_s": 0.1})], version)


def _run_batches(
    client: Any,
    batches: list[list[Run]],
    version: str,
    retries: int,
    batch_function: BatchFunction,
    write: Callable[[list[dict[str, Any]]], None],
    outcome: SweepOutcome,
) -> None:
    from distributed import as_completed

    owner: dict[str, list[Run]] = {}
    attempts: dict[str, int] = {}

    def submit(batch: list[Run]) -> Any:
        future = client.submit(
            batch_function,
            batch,
            version,
            retries=retries,
            pure=False,
            key=f"sweep-{batch[0][0]}-{len(batch)}-{outcome.batches}",
        )
        owner[future.key] = batch
        outcome.batches += 1
        return future

    # Not ``with_results=True``: its tracking coroutine lets an error of the gather
    # escape (a KilledWorker for a result lost with its worker and recomputed), and the
    # future never comes out: the sweep hangs (dask/distributed#7331, seen here in the
    # poison-run test). The result is fetched here. A batch that finished but whose
    # result cannot be fetched (lost with its worker; distributed's rescheduled fetch
    # has failed with a RuntimeError of its own event loops) is flown again, as often
    # as a failed run; a batch's own error goes to the splitting below.
    futures = as_completed([submit(b) for b in batches])
    lost: dict[str, int] = {}
    try:
        for future in futures:
            batch = owner.pop(future.key)
            result, failed = None, None
            if future.status == "error":
                failed = future.exception()
            else:
                try:
                    result = future.result()
                except Exception as exc:  # the result, not the run, failed
                    lost[batch[0][0]] = lost.get(batch[0][0], 0) + 1
                    if lost[batch[0][0]] < SINGLE_RUN_ATTEMPTS:
                        futures.add(submit(batch))
                        future.release()
                        continue
                    failed = exc
            if failed is None:
                write(result)
            elif len(batch) > 1:
                outcome.split += 1
                for run in batch:
                    attempts[run[0]] = 1
                    futures.add(submit([run]))
            elif attempts.get(batch[0][0], SINGLE_RUN_ATTEMPTS) < SINGLE_RUN_ATTEMPTS:
                attempts[batch[0][0]] += 1
                futures.add(submit(batch))
            else:
                write([_error_row(batch[0], failed, version)])
            future.release()
    except BaseException:
        futures.clear()
        raise


def _error_row(run: Run, exc: BaseException, version: str) -> dict[str, Any]:
    key, settings = run
    return {
        "key": key,
        **settings,
        "status": "error",
        "error": f"{type(exc).__name__}: {exc}"[:2000],
        "wall_time_s": None,
        "code_version": version,
        "worker": "",
        "finished_at": time.time(),
    }


def _connect(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    import dask
    from distributed import Client, LocalCluster

    try:
        if scheduler is not None:
            return Client(scheduler, timeout="20s"), None
        # a worker samples every thread's stack every 10 ms for its profile page: a cost
        # in the GIL that pure-Python runs pay, for a page no one reads here
        with dask.config.set({"distributed.worker.profile.enabled": False}):
            cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                scheduler_port=0,
                # the scheduler's HTTP routes (no dashboard without bokeh) on loopback, on a
                # free port: None would still try 8787, the port other clusters take first
                dashboard_address="127.0.0.1:0",
                worker_dashboard_address=None,
                silence_logs=logging.ERROR,
            )
        return Client(cluster), cluster
    except OSError as exc:
        where = scheduler or "a local cluster"
        raise SweepError(f"cannot reach {where}: {exc}") from exc


def _close(client: Any, cluster: Any) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


class ProgressReport:
    """``(done, total, failed, errors)`` shown as a bar with failures and an ETA on a
    terminal (:class:`~groundstation.cli.progress.ProgressBar`), else as a plain line at most
    every ``every_s`` seconds and at the end."""

    def __init__(self, label: str, stream: TextIO | None = None, every_s: float = 10.0) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.bar = ProgressBar(label, self.stream)
        self.label = label
        self.every_s = every_s
        self._start = time.monotonic()
        self._first: int | None = None
        self._last_line = -math.inf

    def __call__(self, done: int, total: int, failed: int, errors: int) -> None:
        now = time.monotonic()
        if self._first is None:
            self._first, self._start = done, now
        rate = (done - self._first) / max(now - self._start, 1e-9)
        eta = "?" if rate <= 0 else _duration((total - done) / rate)
        detail = f"{failed} failed ({errors} errors), ETA {eta}"
        if self.bar.enabled:
            self.bar(done, total, detail)
        elif now - self._last_line >= self.every_s or done >= total:
            self._last_line = now
            print(f"{self.label}: {done}/{total} runs, {detail}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar's line."""
        self.bar.close()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def format_duration(seconds: float) -> str:
    """``"42s"``, ``"3m05s"``, ``"1h20m"``."""
    return _duration(seconds)


__all__ = [
    "BATCHES_PER_WORKER",
    "DEFAULT_RETRIES",
    "SINGLE_RUN_ATTEMPTS",
    "TARGET_BATCH_S",
    "ProgressReport",
    "SweepError",
    "SweepOutcome",
    "calibrate",
    "format_duration",
    "keyed_runs",
    "plan_batches",
    "run_sweep",
    "warm_up",
]
