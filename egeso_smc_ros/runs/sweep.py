"""Robustness sweeps, the part that does not depend on where the chunks run.

A sweep runs every chosen controller of a scenario, designed **once on the nominal plant**, on
each of the ``n_members`` perturbed plants of the scenario's ``uncertainty:`` block
(:mod:`~egeso_smc_ros.core.uncertainty`). The work is cut into chunks (one controller, members
``start .. stop - 1``); a chunk is a pure function of the :class:`SweepJob` and its bounds, so
it gives the same rows in this process, in a local cluster or on a remote one:

draws -> perturbed plants -> :func:`~egeso_smc_ros.core.batch.plant_batch` ->
:func:`~egeso_smc_ros.core.batch.simulate_batch` (one call per sample-time group) -> rows.

The output folder
-----------------
``manifest.json``
    What the chunks on disk were computed from (scenario name and SHA-256 of its file, seed,
    samples, members, chunk size, horizon, step, mode). A rerun with the same arguments
    resumes: it computes only the chunks that are not on disk. A rerun with other arguments is
    refused (it would mix two sweeps). The controllers are not part of it: a chunk belongs to
    one controller, so another selection reuses the chunks it shares.
``chunks/<controller>_<start>-<stop>.parquet``
    One file per finished chunk, written atomically (a temporary file renamed into place), so
    a file that exists is complete; an interrupted run loses at most the chunks in flight.
``runs.parquet``, ``runs.csv``
    The merged rows of the chosen controllers (controller, member order), streamed chunk by
    chunk.
``summary.json``, ``summary.md``
    Per controller: fraction stable (did not diverge), fraction settled (in the 2 % band
    throughout the last quarter of the step's window before ``transient_end`` and at the end of
    the run, :func:`~egeso_smc_ros.core.metrics.settled`: a bounded, saturated limit cycle is
    stable but not settled), fraction linearly stable (the census below), and the median and
    5th / 95th percentiles of each index over the members that stayed stable (a diverged
    member's indices cover only the samples before it left the finite range; it is counted in
    the stable fraction instead).

Linear census
-------------
Beside its simulated outcome each member gets the eigenvalues of its linear closed loop (the
nominal design on its plant, saturation off, :mod:`~egeso_smc_ros.core.linear_loop`): the
continuous loop in a continuous sweep, the loop sampled at the member's sample time with its
transport delay in a sampled one. No simulation: thousands of members a second.

Rows
----
``controller``, ``member``, ``grid_point``, the varied parameters by their record names
(``constants.Ks``, ``A[2,1]``, ``sample_time``, ...), the indices of
:data:`~egeso_smc_ros.core.batch.BATCH_INDEX_NAMES` (IAE, ISE, ITAE, ITSE, control ITAE,
overshoot [%], 2 % settling time [s], peak |alpha| [rad], peak |u|), ``diverged``,
``diverged_at`` [s] (NaN when stable), ``settled``, ``linear_stable`` and
``linear_decay_rate`` [1/s] (the slowest decay rate of the linear loop: its spectral abscissa,
or ln of the sampled loop's spectral radius over the sample time; stable when negative).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from ..core.batch import BATCH_INDEX_NAMES, plant_batch, simulate_batch
from ..core.closed_loop import ClosedLoop
from ..core.errors import ConfigurationError
from ..core.linear_loop import census, linear_loop
from ..core.scenario import Scenario, find_scenario, parse_scenario
from ..core.uncertainty import Uncertainty
from .progress import StatusLine

#: Version of the chunk and manifest layout (2: settled redefined, the linear census added).
FORMAT = 2
#: Default members per chunk.
DEFAULT_CHUNK = 100
#: Columns after the drawn parameters.
RESULT_COLUMNS = (
    *BATCH_INDEX_NAMES,
    "diverged",
    "diverged_at",
    "settled",
    "linear_stable",
    "linear_decay_rate",
)
#: What the summary's fractions and quantiles are over (its header).
STATISTIC = (
    "fraction stable (not diverged), settled (in the 2 % band throughout the last quarter of the "
    "window before transient_end and at the end of the run) and linearly stable (eigenvalues of "
    "the linear closed loop) over all members; p5 / p50 / p95 over the stable members (settling "
    "time: over the members with one)"
)
#: Quantiles of the summary.
QUANTILES = {"p5": 5.0, "p50": 50.0, "p95": 95.0}
#: Display titles of the indices.
TITLES = {
    "IAE": "IAE",
    "ISE": "ISE",
    "ITAE": "ITAE",
    "ITSE": "ITSE",
    "control_ITAE": "u ITAE",
    "overshoot_percent": "overshoot [%]",
    "settling_time_s": "settling [s]",
    "peak_abs_alpha": "peak |alpha| [rad]",
    "peak_abs_u": "peak |u|",
}
_MANIFEST_KEYS = (
    "format",
    "scenario",
    "scenario_sha256",
    "seed",
    "samples",
    "n_members",
    "chunk_size",
    "horizon",
    "step",
    "mode",
)


# --- the job: everything a worker needs, picklable ------------------------------------------------


@dataclass(frozen=True)
class SweepJob:
    """A sweep's definition, shipped to the workers with every chunk.

    The scenario travels as its YAML text, so that a remote worker needs the package but not
    the file. ``samples``, ``seed``, ``horizon`` and ``mode`` override the scenario's.
    """

    scenario_text: str
    source: str
    samples: int | None = None
    seed: int | None = None
    horizon: float | None = None
    mode: str | None = None
    chunk_size: int = DEFAULT_CHUNK

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.scenario_text.encode()).hexdigest()


@dataclass
class Prepared:
    """A job's scenario, uncertainty and nominal loops (one per controller), built once."""

    scenario: Scenario
    uncertainty: Uncertainty
    horizon: float
    mode: str
    loops: dict[str, ClosedLoop] = field(default_factory=dict)

    def loop(self, key: str) -> ClosedLoop:
        if key not in self.loops:
            self.loops[key] = self.scenario.build_loop(key)
        return self.loops[key]


def job_from_scenario(
    name_or_path: str,
    *,
    samples: int | None = None,
    seed: int | None = None,
    horizon: float | None = None,
    mode: str | None = None,
    chunk_size: int = DEFAULT_CHUNK,
) -> SweepJob:
    """The job of a scenario (a name or a path) with the command line's overrides."""
    path = find_scenario(name_or_path)
    if chunk_size < 1:
        raise ConfigurationError(f"--chunk-size: must be >= 1, got {chunk_size}")
    return SweepJob(path.read_text(), str(path), samples, seed, horizon, mode, int(chunk_size))


_PREPARED: dict[SweepJob, Prepared] = {}


def prepare(job: SweepJob) -> Prepared:
    """Parse and check the job (cached per process: a worker parses a scenario once).

    Raises
    ------
    ConfigurationError, DesignError
        One line naming the field: the scenario, its ``uncertainty:`` block, the overrides.
    """
    cached = _PREPARED.get(job)
    if cached is not None:
        return cached
    try:
        data = yaml.safe_load(job.scenario_text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigurationError(f"{job.source}: malformed YAML{where}") from None
    scenario = parse_scenario(data, job.source)
    if scenario.uncertainty is None:
        raise ConfigurationError(
            f"{job.source}: uncertainty: missing (a sweep needs the parameters to vary, see "
            "config/scenarios/slfm_robustness.yaml)"
        )
    uncertainty = scenario.uncertainty.with_overrides(samples=job.samples, seed=job.seed)
    horizon = scenario.horizon if job.horizon is None else float(job.horizon)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ConfigurationError(f"--horizon: must be positive and finite, got {job.horizon}")
    longest = max((max(d.params) for d in uncertainty.distributions if d.field == "sample_time"), default=0)
    if max(longest, scenario.step) > horizon:
        raise ConfigurationError(
            f"--horizon: {horizon:g} s is shorter than the sample time {max(longest, scenario.step):g} s"
        )
    mode = scenario.mode if job.mode is None else job.mode
    if mode != "sampled":
        for d in uncertainty.distributions:
            if d.field in ("encoder_counts", "delay_samples") and any(v != 0 for v in d.params):
                raise ConfigurationError(
                    f"{job.source}: uncertainty.{d.field}: an encoder or a delay samples y, which needs "
                    f"mode: sampled (this sweep runs {mode})"
                )
    prepared = Prepared(scenario, uncertainty, horizon, mode)
    _PREPARED.clear()  # one job at a time per process
    _PREPARED[job] = prepared
    return prepared


def check_draws(prepared: Prepared) -> None:
    """Draw every member once when a distribution is unbounded (``normal``), so that a
    non-physical draw is one line before anything runs rather than a failed chunk later.
    Bounded distributions were checked over their whole range when the scenario was parsed."""
    u = prepared.uncertainty
    if any(d.random and d.support() is None for d in u.distributions):
        for i in range(u.n_members):
            u.draw(i)


# --- the chunk plan -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chunk:
    """Members ``start .. stop - 1`` of controller ``controller``."""

    controller: str
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start

    @property
    def filename(self) -> str:
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", self.controller)
        return f"{safe}_{self.start:08d}-{self.stop:08d}.parquet"


def plan(controllers: Sequence[str], n_members: int, chunk_size: int) -> list[Chunk]:
    """Every chunk of the sweep, controller by controller, in member order."""
    return [
        Chunk(key, start, min(start + chunk_size, n_members))
        for key in controllers
        for start in range(0, n_members, chunk_size)
    ]


# --- one chunk ----------------------------------------------------------------------------------


@dataclass
class ChunkResult:
    """A chunk's rows (column name -> array, member order) and where its time went."""

    chunk: Chunk
    columns: dict[str, np.ndarray]
    prepare_s: float
    draw_s: float
    simulate_s: float
    pid: int
    cpu_s: float = 0.0  # CPU time of the worker's process over the chunk (the share of a core it got)


def run_chunk(job: SweepJob, chunk: Chunk) -> ChunkResult:
    """The rows of one chunk: the same wherever it runs (a module-level function, so that a
    cluster ships it by reference)."""
    t0, c0 = time.perf_counter(), time.process_time()
    prepared = prepare(job)
    loop = prepared.loop(chunk.controller)
    t1 = time.perf_counter()
    columns, draw_s, simulate_s = simulate_members(prepared, loop, chunk.controller, chunk.start, chunk.stop)
    cpu_s = time.process_time() - c0
    return ChunkResult(chunk, columns, t1 - t0, draw_s, simulate_s, os.getpid(), cpu_s)


def simulate_members(
    prepared: Prepared, loop: ClosedLoop, label: str, start: int, stop: int
) -> tuple[dict[str, np.ndarray], float, float]:
    """Rows of members ``start .. stop - 1`` with the nominal design of ``loop``: the simulated
    outcome and the linear census; also the seconds spent drawing (draws, plants) and
    simulating."""
    t1 = time.perf_counter()
    u = prepared.uncertainty
    draws = u.draws(start, stop)
    groups = u.sample_time_groups(draws)
    work = []
    for dt, group in groups.items():
        work.append((dt, group, u.arrays(group), [u.plant(d) for d in group]))
    t2 = time.perf_counter()
    n = len(draws)
    position = {d.member: k for k, d in enumerate(draws)}
    out = {name: np.empty(n) for name in (*BATCH_INDEX_NAMES, "diverged_at", "linear_decay_rate")}
    flags = {name: np.zeros(n, dtype=bool) for name in ("diverged", "settled", "linear_stable")}
    sampled = prepared.mode == "sampled"
    lin = linear_loop(loop)
    for dt, group, arr, plants in work:
        result = simulate_batch(
            plant_batch(loop, plants),
            prepared.horizon,
            dt,
            prepared.mode,
            disturbance_scale=arr.disturbance_scale,
            counts_per_rev=arr.encoder_counts if sampled else None,
            delay_samples=arr.delay_samples if sampled else None,
            transient_end=prepared.scenario.transient_end,
        )
        rows = np.array([position[d.member] for d in group], dtype=int)
        for name in BATCH_INDEX_NAMES:
            out[name][rows] = result.indices[name]
        out["diverged_at"][rows] = result.diverged_at
        flags["diverged"][rows] = result.diverged
        flags["settled"][rows] = result.settled
        for delay in np.unique(arr.delay_samples) if sampled else [0]:
            mine = arr.delay_samples == delay if sampled else np.ones(len(group), bool)
            rate, stable = census(
                lin, arr.A[mine], arr.Bu[mine], arr.C[mine], dt if sampled else None, int(delay)
            )
            out["linear_decay_rate"][rows[mine]] = rate
            flags["linear_stable"][rows[mine]] = stable
    t3 = time.perf_counter()
    records = [d.row() for d in draws]
    columns: dict[str, np.ndarray] = {"controller": np.array([label] * n, dtype=object)}
    for name in records[0] if records else ("member", "grid_point"):
        values = [r[name] for r in records]
        integer = name in ("member", "grid_point") or all(isinstance(v, int) for v in values)
        columns[name] = np.array(values, dtype=np.int64 if integer else float)
    for name in RESULT_COLUMNS:
        columns[name] = flags[name] if name in flags else out[name]
    return columns, t2 - t1, t3 - t2


# --- files ----------------------------------------------------------------------------------------


def _pa() -> Any:
    import pyarrow

    return pyarrow


def to_table(columns: Mapping[str, np.ndarray]) -> Any:
    """A pyarrow table of a chunk's columns."""
    pa = _pa()
    arrays = {}
    for name, values in columns.items():
        if values.dtype == object:
            arrays[name] = pa.array(values.tolist(), type=pa.string())
        else:
            arrays[name] = pa.array(values)
    return pa.table(arrays)


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` then rename ``tmp`` to ``path``: ``path`` exists complete or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_chunk(out: Path, result: ChunkResult) -> Path:
    """Write a finished chunk to ``out/chunks/`` atomically."""
    import pyarrow.parquet as pq

    table = to_table(result.columns)
    path = out / "chunks" / result.chunk.filename
    write_atomic(path, lambda tmp: pq.write_table(table, tmp))
    return path


def manifest_of(job: SweepJob, prepared: Prepared) -> dict[str, Any]:
    """What the chunks of this job depend on."""
    u = prepared.uncertainty
    return {
        "format": FORMAT,
        "scenario": prepared.scenario.name,
        "scenario_sha256": job.sha256,
        "seed": u.seed,
        "samples": u.samples,
        "n_members": u.n_members,
        "chunk_size": job.chunk_size,
        "horizon": prepared.horizon,
        "step": prepared.scenario.step,
        "mode": prepared.mode,
    }


def open_output(out: Path, manifest: Mapping[str, Any]) -> None:
    """Create ``out`` with its manifest, or check that the one there is the same sweep.

    Raises
    ------
    ConfigurationError
        ``out`` holds a sweep with other arguments (naming them).
    """
    path = out / "manifest.json"
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            raise ConfigurationError(f"--out {out}: unreadable manifest.json (remove the folder)") from None
        diffs = [
            f"{k} {old.get(k)!r} there, {manifest[k]!r} now"
            for k in _MANIFEST_KEYS
            if old.get(k) != manifest[k]
        ]
        if diffs:
            raise ConfigurationError(
                f"--out {out}: holds a sweep with other arguments ({'; '.join(diffs)}); "
                "use another --out or remove it"
            )
        return
    if (out / "chunks").is_dir() and any((out / "chunks").glob("*.parquet")):
        raise ConfigurationError(f"--out {out}: has chunks but no manifest.json (remove the folder)")
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(dict(manifest), indent=2) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text))


def chunks_on_disk(out: Path, chunks: Sequence[Chunk]) -> set[Chunk]:
    """The chunks of ``chunks`` whose file is there (a file there is complete)."""
    folder = out / "chunks"
    names = {p.name for p in folder.glob("*.parquet")} if folder.is_dir() else set()
    return {c for c in chunks if c.filename in names}


def read_chunks(out: Path, chunks: Sequence[Chunk], columns: Sequence[str] | None = None) -> Iterator[Any]:
    """The chunks' tables, in order."""
    import pyarrow.parquet as pq

    for c in chunks:
        yield pq.read_table(out / "chunks" / c.filename, columns=list(columns) if columns else None)


def merge(out: Path, chunks: Sequence[Chunk]) -> tuple[Path, Path]:
    """``runs.parquet`` and ``runs.csv`` from the chunk files, streamed (one chunk in memory)."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    parquet, csv = out / "runs.parquet", out / "runs.csv"

    def write_both(tmp_parquet: Path) -> None:
        def write_rows(tmp_csv: Path) -> None:  # one pass over the chunks for both files
            writers: list[Any] = []
            try:
                for table in read_chunks(out, chunks):
                    if not writers:
                        writers = [pq.ParquetWriter(tmp_parquet, table.schema)]
                        writers.append(pcsv.CSVWriter(tmp_csv, table.schema))
                    for writer in writers:
                        writer.write_table(table)
            finally:
                for writer in writers:
                    writer.close()

        write_atomic(csv, write_rows)

    write_atomic(parquet, write_both)
    return parquet, csv


# --- summaries ------------------------------------------------------------------------------------


def summarize(out: Path, chunks: Sequence[Chunk], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per controller: members, fraction stable (did not diverge), fraction settled
    (:func:`~egeso_smc_ros.core.metrics.settled`: in the 2 % band throughout the last quarter of
    the step's window and at the end, so that a bounded limit cycle is stable but not settled),
    fraction linearly stable (the census), and p5 / p50 / p95 of each index over the stable
    members where it is defined (the settling time over the settled ones; NaN where there are
    none, e.g. peak |alpha| of a plant without a deflection)."""
    summary: dict[str, dict[str, Any]] = {}
    for key in controllers:
        mine = [c for c in chunks if c.controller == key]
        tables = list(read_chunks(out, mine, [*BATCH_INDEX_NAMES, "diverged", "settled", "linear_stable"]))

        def column(name: str, tables: list[Any] = tables) -> np.ndarray:
            return np.concatenate([t.column(name).to_numpy(zero_copy_only=False) for t in tables])

        diverged = column("diverged")
        stable = ~diverged
        members = len(diverged)
        entry: dict[str, Any] = {
            "members": members,
            "diverged": int(diverged.sum()),
            "fraction_stable": float(stable.mean()) if members else math.nan,
            "fraction_settled": float((stable & column("settled")).mean()) if members else math.nan,
            "fraction_linear_stable": float(column("linear_stable").mean()) if members else math.nan,
            "indices": {},
        }
        for name in BATCH_INDEX_NAMES:
            values = column(name)[stable]
            values = values[np.isfinite(values)]
            entry["indices"][name] = {
                q: float(np.percentile(values, p)) if len(values) else math.nan for q, p in QUANTILES.items()
            }
        summary[key] = entry
    return summary


def _g(v: float, digits: int = 4) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{digits}g}"


def summary_table(
    summary: Mapping[str, Mapping[str, Any]], labels: Mapping[str, str], markdown: bool = False
) -> str:
    """The summary as a table: stable fraction, then p50 [p5, p95] of each index."""
    head = [
        "Controller",
        "stable",
        "settled",
        "linear stable",
        *(f"{TITLES[n]} p50 [p5, p95]" for n in BATCH_INDEX_NAMES),
    ]
    rows = []
    for key, entry in summary.items():
        cells = [
            labels.get(key, key),
            f"{100 * entry['fraction_stable']:.1f} % of {entry['members']}",
            f"{100 * entry['fraction_settled']:.1f} %",
            f"{100 * entry['fraction_linear_stable']:.1f} %",
        ]
        for name in BATCH_INDEX_NAMES:
            q = entry["indices"][name]
            cells.append(f"{_g(q['p50'])} [{_g(q['p5'])}, {_g(q['p95'])}]")
        rows.append(cells)
    return _markdown(head, rows) if markdown else _columns(head, rows)


def compact_table(
    summary: Mapping[str, Mapping[str, Any]], labels: Mapping[str, str], markdown: bool = False
) -> str:
    """The short table for a terminal or a README: stable, settled, linearly stable, IAE p50 /
    p95, peak |alpha| p95, peak |u| p95."""
    head = [
        "Controller",
        "stable",
        "settled",
        "linear stable",
        "IAE p50",
        "IAE p95",
        "peak |alpha| p95 [rad]",
        "peak |u| p95",
    ]
    rows = []
    for key, entry in summary.items():
        ix = entry["indices"]
        rows.append(
            [
                labels.get(key, key),
                f"{100 * entry['fraction_stable']:.1f} %",
                f"{100 * entry['fraction_settled']:.1f} %",
                f"{100 * entry['fraction_linear_stable']:.1f} %",
                _g(ix["IAE"]["p50"]),
                _g(ix["IAE"]["p95"]),
                _g(ix["peak_abs_alpha"]["p95"]),
                _g(ix["peak_abs_u"]["p95"]),
            ]
        )
    return _markdown(head, rows) if markdown else _columns(head, rows)


def _markdown(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(head), "|" + "|".join("---" for _ in head) + "|", *(line(r) for r in rows)])


def _columns(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*head), "  ".join("-" * w for w in widths)]
    lines += [fmt.format(*r) for r in rows]
    return "\n".join(lines)


def write_summaries(
    out: Path,
    summary: Mapping[str, Mapping[str, Any]],
    labels: Mapping[str, str],
    header: Mapping[str, Any],
) -> tuple[Path, Path]:
    """``summary.json`` (header + per controller) and ``summary.md`` (the describe line and
    both tables)."""
    payload = {**header, "labels": dict(labels), "controllers": summary}
    text = json.dumps(payload, indent=2, allow_nan=True) + "\n"
    js, md = out / "summary.json", out / "summary.md"
    write_atomic(js, lambda tmp: tmp.write_text(text))
    body = (
        f"{header.get('describe', '')}\n\n"
        f"{compact_table(summary, labels, markdown=True)}\n\n"
        f"Median [5th, 95th percentile] over the stable members:\n\n"
        f"{summary_table(summary, labels, markdown=True)}\n"
    )
    write_atomic(md, lambda tmp: tmp.write_text(body))
    return js, md


# --- progress -------------------------------------------------------------------------------------


class ChunkProgress(StatusLine):
    """``sweep  12/40 chunks  1200/4000 runs  30 %  210 runs/s  eta 13 s`` in place, on a
    terminal only (:func:`~.progress.wanted`: silent in a pipe, a file or CI)."""

    def __init__(
        self,
        chunks: int,
        runs: int,
        label: str = "sweep",
        stream: IO[str] | None = None,
        enabled: bool | None = None,
    ) -> None:
        super().__init__(stream, enabled)
        self.chunks, self.runs, self.label = chunks, runs, label
        self.done_chunks = 0
        self.done_runs = 0
        self._t0 = time.monotonic()

    def update(self, chunk_runs: int) -> None:
        self.done_chunks += 1
        self.done_runs += chunk_runs
        if not self.enabled:
            return
        elapsed = time.monotonic() - self._t0
        rate = self.done_runs / elapsed if elapsed > 0 else 0.0
        share = 100.0 * self.done_runs / self.runs if self.runs else 100.0
        text = (
            f"{self.label}  {self.done_chunks}/{self.chunks} chunks  "
            f"{self.done_runs}/{self.runs} runs  {share:3.0f} %"
        )
        if rate > 0:
            text += f"  {rate:.0f} runs/s  eta {(self.runs - self.done_runs) / rate:.0f} s"
        self.show(text)


def stats_of(results: Sequence[ChunkResult]) -> dict[str, float]:
    """Where the workers' time went, summed over ``results``."""
    return {
        "chunks": len(results),
        "prepare_s": sum(r.prepare_s for r in results),
        "draw_s": sum(r.draw_s for r in results),
        "simulate_s": sum(r.simulate_s for r in results),
        "cpu_s": sum(r.cpu_s for r in results),
        "workers_seen": len({r.pid for r in results}),
    }


def field_names(uncertainty: Uncertainty) -> list[str]:
    """The varied parameters' column names."""
    return list(uncertainty.varied)


def resolve_parameter(uncertainty: Uncertainty, name: str, where: str) -> str:
    """A varied parameter's column name from ``Ks``, ``constants.Ks`` or ``A[2,1]``."""
    from ..core.uncertainty import CONSTANT_ALIASES

    varied = list(uncertainty.varied)
    for candidate in (name, f"constants.{name}", f"constants.{CONSTANT_ALIASES.get(name, name)}"):
        if candidate in varied:
            return candidate
    compact = name.replace(" ", "")
    for v in varied:
        if v.replace(" ", "") == compact:
            return v
    shown = ", ".join(v.removeprefix("constants.") for v in varied) or "none"
    raise ConfigurationError(f"{where}: {name!r} is not a varied parameter (varied: {shown})")
