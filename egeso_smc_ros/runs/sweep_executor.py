"""Where a sweep's chunks run, and the sweep from plan to summary around them.

:func:`run` computes the chunks of a :class:`~.sweep.SweepJob` that are not on disk yet, on an
executor that yields :class:`~.sweep.ChunkResult` objects as they complete: the chunks one after
the other in this process (:func:`serial_results`), on a pool of processes forked from this one
(:class:`ProcessPool`, the default on more than one core) or as tasks of a Dask client
(:class:`DaskExecutor`: a local cluster of single-threaded worker processes, or an existing
scheduler). The client writes each finished chunk as it arrives, so memory stays O(chunk) and an
interrupted sweep resumes. :func:`finish` merges the chunks and writes the summaries.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import ConfigurationError
from . import sweep as sw

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class Choice:
    """Where the chunks run: ``dask_workers`` local Dask workers (or ``--cluster``), else a pool
    of ``pool_workers`` forked processes, else (both 0) this process; ``why`` for the first line."""

    dask_workers: int
    pool_workers: int
    why: str


def choose(no_cluster: bool, workers: int | None, cluster: str | None) -> Choice:
    """Where the chunks run, and why, for the sweep's first line.

    By default a pool of one forked process per core (this process alone on one core or where
    ``fork`` is not the platform's way): the fastest way measured on one machine. On 2 cores
    here, 1000 members: the pool 0.6 x one process, a local Dask cluster of 2 workers 1.24 x
    (its start and stop, about 1.4 s, and 1.47 x the chunks' CPU on its workers);
    ``bench/bench_sweep_default.py`` measures them side by side."""
    if no_cluster or workers == 0:
        return Choice(0, 0, "in this process (asked)")
    if workers is not None:
        return Choice(workers, 0, f"on a local Dask cluster of {workers} workers (asked)")
    if cluster:
        return Choice(0, 0, f"on the Dask scheduler at {cluster} (asked)")
    n = cores()
    if n > 1 and sys.platform.startswith("linux"):
        return Choice(
            0,
            n,
            f"in a pool of {n} processes of this machine (the default: the fastest way measured on one "
            "machine; --workers 0 for this process alone, --workers N for a local Dask cluster, "
            "--cluster ADDRESS for a scheduler)",
        )
    return Choice(0, 0, "in this process (the default on one core; --cluster ADDRESS for a scheduler)")


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# --- executors: yield ChunkResults as they complete -------------------------------------------


def serial_results(job: sw.SweepJob, todo: Sequence[sw.Chunk]) -> Iterator[sw.ChunkResult]:
    """The chunks one after the other in this process."""
    for chunk in todo:
        yield sw.run_chunk(job, chunk)


class ProcessPool:
    """The chunks on ``workers`` processes forked from this one (concurrent.futures): no
    scheduler, no nannies, nothing imported again; at most ``window`` chunks a worker in flight,
    yielded as they complete. Forked before any thread of this process starts (the pool's
    processes start at its first task, its manager thread after them)."""

    def __init__(self, workers: int, window: int = 2) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers, self.window = workers, window
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"))

    def describe(self) -> str:
        return f"a pool of {self.workers} processes"

    def results(self, job: sw.SweepJob, todo: Sequence[sw.Chunk]) -> Iterator[sw.ChunkResult]:
        from concurrent.futures import FIRST_COMPLETED, wait

        pending = iter(todo)
        running = {
            self.pool.submit(sw.run_chunk, job, c)
            for c in itertools.islice(pending, self.window * self.workers)
        }
        while running:
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                chunk = next(pending, None)
                if chunk is not None:
                    running.add(self.pool.submit(sw.run_chunk, job, chunk))
                yield future.result()  # a task's exception is raised here

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A Dask client: a local cluster of ``workers`` single-threaded processes, or the
    scheduler at ``address``. Chunks are submitted as tasks, at most ``window`` per worker
    thread in flight, and yielded as they complete (``as_completed``), each released once
    yielded: the client holds O(window x chunk)."""

    def __init__(self, workers: int = 0, address: str | None = None, window: int = 2) -> None:
        for var in _THREAD_VARS:  # one BLAS thread per worker process (inherited at spawn)
            os.environ.setdefault(var, "1")
        from distributed import Client, LocalCluster

        logging.getLogger("distributed").setLevel(logging.ERROR)
        self.cluster = None
        if address:
            try:
                self.client = Client(address, timeout="20s")
            except OSError as exc:
                raise ConfigurationError(f"--cluster: no Dask scheduler at {address} ({exc})") from None
        else:
            self.cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = Client(self.cluster)
        self.window = window

    @property
    def threads(self) -> int:
        """Worker threads of the cluster (at least 1)."""
        return max(1, sum(self.client.nthreads().values()))

    def describe(self) -> str:
        """Where the chunks run, for the log line."""
        if self.cluster is None:
            return f"the Dask scheduler {self.client.scheduler.address} ({self.threads} worker threads)"
        return f"a local Dask cluster of {self.threads} worker processes"

    def results(self, job: sw.SweepJob, todo: Sequence[sw.Chunk]) -> Iterator[sw.ChunkResult]:
        """The chunks ``todo`` as tasks, yielded as they complete."""
        from distributed import as_completed

        pending = iter(todo)
        running = as_completed()
        for chunk in itertools.islice(pending, self.window * self.threads):
            running.add(self.client.submit(sw.run_chunk, job, chunk, pure=False))
        for future in running:
            result = future.result()  # a task's exception is raised here
            future.release()
            chunk = next(pending, None)
            if chunk is not None:
                running.add(self.client.submit(sw.run_chunk, job, chunk, pure=False))
            yield result

    def close(self) -> None:
        """Close the client and the local cluster (if this executor started one)."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# --- the sweep ------------------------------------------------------------------------------------


def default_out(manifest: dict[str, Any]) -> Path:
    """``out/sweep/<scenario>_<8 hex of the manifest>``: the same arguments, the same folder
    (so that rerunning a command resumes it)."""
    digest = hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()[:8]
    return Path("out/sweep") / f"{manifest['scenario']}_{digest}"


def run(
    job: sw.SweepJob,
    controllers: Sequence[str],
    out: Path,
    *,
    workers: int = 0,
    cluster: str | None = None,
    max_chunks: int | None = None,
    progress: bool | None = None,
    log: Any = None,
    executor: DaskExecutor | ProcessPool | None = None,
    pool: int = 0,
) -> dict[str, Any]:
    """Compute the chunks of ``controllers`` that are not in ``out`` yet and write them there.

    ``executor``: a started :class:`DaskExecutor` or :class:`ProcessPool` to use (and leave
    open); else one is started for ``workers`` / ``cluster`` (Dask), or ``pool`` (a pool of
    forked processes), and closed; none of them: this process.
    Returns the run's statistics: chunks planned / on disk before / computed, and where the
    workers' and the client's time went (``wall_s``, ``write_s``, per-chunk sums).
    """
    import pyarrow.parquet  # noqa: F401  (imported once here, not inside the first chunk's write)

    prepared = sw.prepare(job)
    chunks = sw.plan(controllers, prepared.uncertainty.n_members, job.chunk_size)
    sw.open_output(out, sw.manifest_of(job, prepared))
    before = sw.chunks_on_disk(out, chunks)
    todo = [c for c in chunks if c not in before]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    stats: dict[str, Any] = {
        "planned": len(chunks),
        "on_disk_before": len(before),
        "computed": 0,
        "runs": sum(c.size for c in todo),
        "executor": "this process",
    }
    owned = executor is None
    t0 = time.perf_counter()
    try:
        if executor is None and todo and (cluster or workers > 0):
            executor = DaskExecutor(workers, cluster)
        elif executor is None and todo and pool > 1:
            executor = ProcessPool(pool)
        if executor is not None:
            stats["executor"] = executor.describe()
        if log is not None:
            log(
                f"sweep: {len(controllers)} controller(s) x {prepared.uncertainty.n_members} members in "
                f"{len(chunks)} chunks of {job.chunk_size}; {len(before)} on disk, computing {len(todo)} "
                f"in {stats['executor']}"
            )
        results = executor.results(job, todo) if executor else serial_results(job, todo)
        bar = sw.ChunkProgress(len(todo), stats["runs"], enabled=progress)
        done, write_s = _write_as_completed(out, results, bar)
    finally:
        if executor is not None and owned:
            executor.close()
    stats.update(sw.stats_of(done))
    stats.update(computed=len(done), wall_s=time.perf_counter() - t0, write_s=write_s)
    stats["complete"] = len(before) + len(done) == len(chunks)
    return stats


def _write_as_completed(
    out: Path, results: Iterator[sw.ChunkResult], bar: sw.ChunkProgress
) -> tuple[list[sw.ChunkResult], float]:
    """Write each chunk as it arrives; returns the results (their timings only) and the time
    spent writing."""
    write_s = 0.0
    done: list[sw.ChunkResult] = []
    try:
        for result in results:
            w0 = time.perf_counter()
            sw.write_chunk(out, result)
            write_s += time.perf_counter() - w0
            result.columns = {}  # written: keep the timing only
            done.append(result)
            bar.update(result.chunk.size)
    finally:
        bar.close()
    return done, write_s


def finish(
    job: sw.SweepJob, controllers: Sequence[str], out: Path, labels: dict[str, str]
) -> dict[str, dict[str, Any]]:
    """Merge the chunks into runs.parquet / runs.csv and write the summaries."""
    prepared = sw.prepare(job)
    chunks = sw.plan(controllers, prepared.uncertainty.n_members, job.chunk_size)
    sw.merge(out, chunks)
    summary = sw.summarize(out, chunks, controllers)
    header = {
        "describe": prepared.uncertainty.describe(),
        "manifest": sw.manifest_of(job, prepared),
        "statistic": sw.STATISTIC,
    }
    sw.write_summaries(out, summary, labels, header)
    return summary


@dataclass
class SweepSelection:
    """What a sweep command resolved from its arguments, checked before anything runs."""

    job: sw.SweepJob
    prepared: sw.Prepared
    controllers: list[str]
    parameters: list[str]
    labels: dict[str, str]


def select(
    job: sw.SweepJob,
    controllers: str | None = None,
    map_parameters: str | None = None,
    tune: str | None = None,
    default: Sequence[str] = (),
) -> SweepSelection:
    """The controllers (comma-separated keys; else those of ``default`` the scenario has, else
    all) and the two parameters of the stability map (``P1,P2``; else the first two varied).
    Unknown keys, impossible nominal designs and bad draws fail here, one line naming them."""
    prepared = sw.prepare(job)
    scenario = prepared.scenario
    if controllers:
        keys = [k.strip() for k in controllers.split(",") if k.strip()]
    else:
        keys = [k for k in default if k in scenario.controllers] or list(scenario.controllers)
    for key in keys:
        prepared.loop(key)  # unknown keys and impossible nominal designs fail before anything runs
    if tune:
        prepared.loop(tune)
    if map_parameters:
        names = [p.strip() for p in map_parameters.split(",")]
        if len(names) != 2:
            raise ConfigurationError(f"--map: expected two parameters P1,P2, got {map_parameters!r}")
        parameters = [sw.resolve_parameter(prepared.uncertainty, p, "--map") for p in names]
    else:
        parameters = list(prepared.uncertainty.varied[:2])
    sw.check_draws(prepared)
    labels = {k: scenario.label(k) for k in keys}
    return SweepSelection(job, prepared, keys, parameters, labels)


def require(module: str, hint: str) -> None:
    """``ConfigurationError`` naming ``module`` when it is not installed."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ConfigurationError(f"{module}: not installed ({hint})")


def check_installed(cluster: bool, tuning: bool) -> None:
    """The optional packages this sweep needs: pyarrow always, distributed for a cluster, optuna
    for tuning; ``ConfigurationError`` naming the first missing one."""
    require("pyarrow", "the rows are written as Parquet: pip install pyarrow")
    if cluster:
        require("distributed", "pip install 'dask[distributed]', or run in this process with --workers 0")
    if tuning:
        require("optuna", "--tune needs optuna: pip install optuna")
