"""Robustness sweep: each controller, designed once on the nominal plant, on N perturbed plants.

Usage::

    python -m egeso_smc_ros.sweep SCENARIO [--controllers KEYS] [--samples N] [--seed S]
        [--out DIR] [--workers N | --no-cluster | --cluster tcp://HOST:PORT] [--chunk-size N]
        [--horizon T] [--mode continuous|sampled] [--max-chunks N] [--plots] [--map P1,P2]
        [--json] [--tune KEY [--tune-index IAE] [--tune-trials N] [--tune-samples N]
        [--u-limit U] [--alpha-limit A]]

SCENARIO is a scenario with an ``uncertainty:`` block (e.g. ``slfm_robustness``). The members
are cut into chunks (``--chunk-size``, default 100) that run in this process (the default, and
``--workers 0`` / ``--no-cluster``), as tasks on a local Dask cluster of N worker processes
(``--workers N``) or on an existing Dask scheduler (``--cluster tcp://host:port``; its workers
need this package installed). In this process is the default because it is the fastest way
measured on one machine: on 2 cores a local cluster of 2 workers took longer than one process
(its workers' CPU per chunk is higher when both run, and starting and stopping the cluster
costs about a second; ``bench/bench_sweep_default.py`` measures it side by side). The cluster
is for ``--cluster`` and for machines with more cores (measure with that benchmark). The client
writes each finished chunk to ``OUT/chunks/`` as it completes, so memory stays O(chunk) and an
interrupted sweep (Ctrl-C, a lost worker, ``--max-chunks``) resumes when the same command is run
again. The same seed gives the same rows wherever the chunks ran.

Output (``--out``, default ``out/sweep/<scenario>_<hash of the arguments>``): ``runs.parquet``
and ``runs.csv`` (one row per controller and member: the parameters drawn, IAE, ISE, ITAE,
ITSE, control ITAE, overshoot, settling time, peak |alpha|, peak |u|, diverged, settled, the
linear census), ``summary.json`` and ``summary.md`` (per controller: fraction stable, settled,
linearly stable, p5 / p50 / p95 of each index over the stable members), with ``--plots``
``figures/`` (index distributions, a stability / IAE map over two varied parameters, ``--map``).
The summary is also printed.

``--tune KEY`` searches the gains of one sliding-mode controller (Optuna, TPE) that minimise
``--tune-index`` at its 95th percentile over the first ``--tune-samples`` members of the spread,
with every member stable and the 95th percentiles of peak |u| and peak |alpha| within
``--u-limit`` and ``--alpha-limit``; it prints the controller's spec with those gains as YAML
to paste into the scenario.

Exit status: 0 done (or stopped by ``--max-chunks``), 2 bad input (one line naming the field),
1 a chunk failed, 130 interrupted.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import logging
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .core.batch import BATCH_INDEX_NAMES
from .core.errors import ConfigurationError, DesignError
from .core.simulation import SIMULATION_MODES
from .runs import sweep as sw

PAPER_CONTROLLERS = ("gesobc", "egesobc", "lesosmc", "proposed")
#: The gains --tune searches, per controller type: name -> (low, high) as factors of the
#: nominal value (log-uniform).
TUNABLE = {
    "proposed": {"k_s": (0.25, 4.0), "alpha": (0.25, 4.0)},
    "lesosmc": {"k_s": (0.25, 4.0), "eta": (0.1, 10.0)},
}
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers(args: argparse.Namespace) -> tuple[int, str]:
    """How many local Dask workers (0: this process), and why, for the sweep's first line."""
    if args.no_cluster or args.workers == 0:
        return 0, "in this process (asked)"
    if args.workers is not None:
        return args.workers, f"on a local Dask cluster of {args.workers} workers (asked)"
    if args.cluster:
        return 0, f"on the Dask scheduler at {args.cluster} (asked)"
    return 0, (
        "in this process (the default: the fastest way measured on one machine; --workers N for a "
        "local Dask cluster, --cluster ADDRESS for a scheduler)"
    )


# --- executors: yield ChunkResults as they complete -------------------------------------------


def serial_results(job: sw.SweepJob, todo: Sequence[sw.Chunk]) -> Iterator[sw.ChunkResult]:
    """The chunks one after the other in this process."""
    for chunk in todo:
        yield sw.run_chunk(job, chunk)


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
        return max(1, sum(self.client.nthreads().values()))

    def describe(self) -> str:
        if self.cluster is None:
            return f"the Dask scheduler {self.client.scheduler.address} ({self.threads} worker threads)"
        return f"a local Dask cluster of {self.threads} worker processes"

    def results(self, job: sw.SweepJob, todo: Sequence[sw.Chunk]) -> Iterator[sw.ChunkResult]:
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
    executor: DaskExecutor | None = None,
) -> dict[str, Any]:
    """Compute the chunks of ``controllers`` that are not in ``out`` yet and write them there.

    ``executor``: a started :class:`DaskExecutor` to use (and leave open); else one is started
    for ``workers`` / ``cluster`` (none for ``workers`` 0 without ``cluster``) and closed.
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
    write_s = 0.0
    done: list[sw.ChunkResult] = []
    try:
        if executor is None and todo and (cluster or workers > 0):
            executor = DaskExecutor(workers, cluster)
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
    finally:
        if executor is not None and owned:
            executor.close()
    stats.update(sw.stats_of(done))
    stats.update(computed=len(done), wall_s=time.perf_counter() - t0, write_s=write_s)
    stats["complete"] = len(before) + len(done) == len(chunks)
    return stats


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


# --- figures ---------------------------------------------------------------------------------------


def write_figures(
    out: Path, controllers: Sequence[str], labels: dict[str, str], parameters: Sequence[str]
) -> list[Path]:
    """``figures/index_distributions.png`` (a box per controller for each index, stable
    members) and ``figures/stability_map_<p1>_<p2>.png`` (each member at its two parameters,
    coloured by IAE, diverged members as red crosses), from ``runs.parquet``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.parquet as pq
    from matplotlib.colors import LogNorm

    table = pq.read_table(out / "runs.parquet")
    columns = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    which = columns["controller"]
    folder = out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, axes = plt.subplots(3, 3, figsize=(12, 9))
    for ax, name in zip(axes.flat, BATCH_INDEX_NAMES, strict=True):
        data, names = [], []
        for key in controllers:
            mask = (which == key) & ~columns["diverged"]
            values = columns[name][mask]
            data.append(values[np.isfinite(values)])
            names.append(labels.get(key, key))
        if not any(len(d) for d in data):
            ax.set_visible(False)
            continue
        ax.boxplot(data, whis=(5, 95), showfliers=False)
        ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
        filled = [d for d in data if len(d)]
        if all((d > 0).all() for d in filled):  # a log axis where the spread is wide
            lo = min(float(d.min()) for d in filled)
            hi = max(float(d.max()) for d in filled)
            if hi / lo > 50:
                ax.set_yscale("log")
        ax.set_title(sw.TITLES[name], fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(
        "Index distributions over the perturbed plants (stable members; box p25-p75, whiskers p5-p95)"
    )
    fig.tight_layout()
    path = folder / "index_distributions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    if len(parameters) == 2:
        p1, p2 = parameters
        fig, axes = plt.subplots(
            1, len(controllers), figsize=(4.2 * len(controllers), 4), squeeze=False, layout="constrained"
        )
        iae = columns["IAE"]
        good = iae[np.isfinite(iae) & (iae > 0) & ~columns["diverged"]]
        norm = (
            LogNorm(float(good.min()), float(good.max())) if len(good) and good.max() > good.min() else None
        )
        scatter = None
        for ax, key in zip(axes[0], controllers, strict=True):
            mine = which == key
            ok = mine & ~columns["diverged"]
            bad = mine & columns["diverged"]
            scatter = ax.scatter(columns[p1][ok], columns[p2][ok], c=iae[ok], s=9, norm=norm, cmap="viridis")
            ax.scatter(columns[p1][bad], columns[p2][bad], marker="x", c="red", s=16, label="diverged")
            share = 100.0 * float(ok.sum()) / max(1, int(mine.sum()))
            ax.set_title(f"{labels.get(key, key)}: {share:.1f} % stable", fontsize=10)
            ax.set_xlabel(p1.removeprefix("constants."))
            ax.set_ylabel(p2.removeprefix("constants."))
            ax.grid(alpha=0.3)
            if bad.any():
                ax.legend(fontsize=8)
        if scatter is not None:
            fig.colorbar(scatter, ax=axes[0].tolist(), label="IAE")
        fig.suptitle("Stability and IAE over two varied parameters")
        name = f"stability_map_{p1.removeprefix('constants.')}_{p2.removeprefix('constants.')}"
        path = folder / (name.replace("[", "").replace("]", "").replace(",", "_") + ".png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --- tuning ---------------------------------------------------------------------------------------


def tune(
    job: sw.SweepJob,
    key: str,
    *,
    index: str,
    trials: int,
    samples: int,
    u_limit: float,
    alpha_limit: float,
    seed: int,
    log: Any,
) -> dict[str, Any]:
    """Optuna (TPE, seeded) over the controller's gains: minimise the p95 of ``index`` over
    members 0 .. samples - 1, subject to every member stable and p95 of peak |u| and peak
    |alpha| within the limits. Returns the best feasible gains and figures (or ``None`` gains
    when no trial was feasible) and the nominal design's figures."""
    import copy

    from .core.scenario import build_controller, tuned_spec
    from .core.simulation import ClosedLoop

    try:
        import optuna
    except ImportError:
        raise ConfigurationError("--tune: needs optuna (pip install optuna)") from None
    prepared = sw.prepare(job)
    scenario = prepared.scenario
    spec = scenario.controller_spec(key)
    kind = spec.get("type")
    if kind not in TUNABLE:
        raise ConfigurationError(f"--tune: {key!r} is a {kind}; tunable types: {', '.join(TUNABLE)}")
    space = {}
    for name, (lo, hi) in TUNABLE[kind].items():
        nominal = float(spec.get(name, 1.0))
        if nominal <= 0:
            raise ConfigurationError(f"--tune: controllers.{key}.{name} = {nominal:g}, cannot scale it")
        space[name] = (nominal * lo, nominal * hi)
    stop = min(samples, prepared.uncertainty.n_members)
    base = prepared.loop(key)

    def evaluate(gains: dict[str, float]) -> dict[str, float]:
        observer, controller, x_hat0 = build_controller(
            scenario.plant, scenario.saturation, tuned_spec(spec, gains)
        )
        loop = ClosedLoop(
            scenario.plant, observer, controller, base.setpoint, base.disturbance, base.x0, x_hat0
        )
        cols, _, _ = sw.simulate_members(prepared, loop, key, 0, stop)
        stable = ~cols["diverged"]

        def p95(name: str) -> float:
            v = cols[name][stable]
            v = v[np.isfinite(v)]
            return float(np.percentile(v, 95)) if len(v) else math.inf

        return {
            "diverged": int((~stable).sum()),
            "p95": p95(index),
            "peak_u_p95": p95("peak_abs_u"),
            "peak_alpha_p95": p95("peak_abs_alpha"),
        }

    def excess(f: dict[str, float]) -> list[float]:
        alpha = f["peak_alpha_p95"] if math.isfinite(f["peak_alpha_p95"]) else 0.0
        return [float(f["diverged"]), f["peak_u_p95"] - u_limit, alpha - alpha_limit]

    def objective(trial: Any) -> float:
        gains = {name: trial.suggest_float(name, lo, hi, log=True) for name, (lo, hi) in space.items()}
        try:
            f = evaluate(gains)
        except (ConfigurationError, DesignError):
            f = {"diverged": stop, "p95": math.inf, "peak_u_p95": math.inf, "peak_alpha_p95": math.inf}
        trial.set_user_attr("figures", f)
        limits = [min(c, 1e12) for c in excess(f)]
        trial.set_user_attr("constraints", limits)
        for name, value in zip(("diverged", "peak_u_p95", "peak_alpha_p95"), limits, strict=True):
            trial.set_constraint(name, value)
        return min(f["p95"], 1e12)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, trials))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    nominal_gains = {name: float(spec[name]) for name in space if name in spec}
    study.enqueue_trial(nominal_gains)
    bar = sw.ChunkProgress(trials, trials * stop, label=f"tune {key}")
    try:
        study.optimize(lambda t: _counted(objective, t, bar, stop), n_trials=trials)
    finally:
        bar.close()
    nominal = study.trials[0].user_attrs["figures"]
    feasible = [
        t for t in study.trials if t.value is not None and all(c <= 0 for c in t.user_attrs["constraints"])
    ]
    best = min(feasible, key=lambda t: t.value) if feasible else None
    result: dict[str, Any] = {"controller": key, "index": index, "members": stop, "nominal": nominal}
    if best is None:
        result["gains"] = None
        done = [t for t in study.trials if t.value is not None]
        closest = min(done, key=lambda t: sum(max(c, 0.0) for c in t.user_attrs["constraints"]))
        result["closest"] = {"gains": closest.params, **closest.user_attrs["figures"]}
        return result
    result["gains"] = {k: float(f"{v:.4g}") for k, v in best.params.items()}
    result["tuned"] = best.user_attrs["figures"]
    result["spec"] = tuned_spec(copy.deepcopy(dict(spec)), result["gains"])
    return result


def _counted(objective: Any, trial: Any, bar: sw.ChunkProgress, runs: int) -> float:
    value = objective(trial)
    bar.update(runs)
    return value


# --- command line ---------------------------------------------------------------------------------


def _require(module: str, hint: str) -> None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ConfigurationError(f"{module}: not installed ({hint})")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="a scenario with an uncertainty: block (a name or a .yaml path)")
    parser.add_argument("--controllers", help="comma-separated keys (default: the paper's four, or all)")
    parser.add_argument("--samples", type=int, help="random draws per grid point (default: the scenario's)")
    parser.add_argument("--seed", type=int, help="seed of the draws (default: the scenario's)")
    parser.add_argument("--out", type=Path, help="output folder (default out/sweep/<scenario>_<hash>)")
    parser.add_argument(
        "--workers", type=_positive_int, help="local Dask workers (default 0: in this process)"
    )
    parser.add_argument("--no-cluster", action="store_true", help="run the chunks in this process")
    parser.add_argument("--cluster", metavar="ADDRESS", help="an existing Dask scheduler, tcp://host:port")
    parser.add_argument("--chunk-size", type=int, default=sw.DEFAULT_CHUNK, help="members per chunk (100)")
    parser.add_argument("--horizon", type=float, help="run length [s] (default: the scenario's)")
    parser.add_argument("--mode", choices=SIMULATION_MODES, help="override the scenario's mode")
    parser.add_argument(
        "--max-chunks", type=_positive_int, help="compute at most N chunks now (resume later)"
    )
    parser.add_argument("--plots", action="store_true", help="write the figures into OUT/figures")
    parser.add_argument("--map", help="two varied parameters of the stability map (default: the first two)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON only")
    parser.add_argument("--tune", metavar="KEY", help="tune this controller's gains over the spread")
    parser.add_argument("--tune-index", default="IAE", choices=BATCH_INDEX_NAMES, help="index to minimise")
    parser.add_argument("--tune-trials", type=int, default=30, help="Optuna trials (30)")
    parser.add_argument("--tune-samples", type=int, default=100, help="members of the spread per trial (100)")
    parser.add_argument("--u-limit", type=float, default=math.inf, help="bound on p95 of peak |u| (none)")
    parser.add_argument("--alpha-limit", type=float, default=math.inf, help="bound on p95 of peak |alpha|")
    args = parser.parse_args(argv)
    quiet = args.json
    say_stream = sys.stderr if quiet else sys.stdout

    def say(text: str) -> None:
        print(text, file=say_stream, flush=True)

    try:
        job = sw.job_from_scenario(
            args.scenario,
            samples=args.samples,
            seed=args.seed,
            horizon=args.horizon,
            mode=args.mode,
            chunk_size=args.chunk_size,
        )
        prepared = sw.prepare(job)
        scenario = prepared.scenario
        if args.controllers:
            keys = [k.strip() for k in args.controllers.split(",") if k.strip()]
        else:
            keys = [k for k in PAPER_CONTROLLERS if k in scenario.controllers] or list(scenario.controllers)
        for key in keys:
            prepared.loop(key)  # unknown keys and impossible nominal designs fail before anything runs
        if args.tune:
            prepared.loop(args.tune)
        parameters: list[str] = []
        if args.map:
            names = [p.strip() for p in args.map.split(",")]
            if len(names) != 2:
                raise ConfigurationError(f"--map: expected two parameters P1,P2, got {args.map!r}")
            parameters = [sw.resolve_parameter(prepared.uncertainty, p, "--map") for p in names]
        else:
            parameters = list(prepared.uncertainty.varied[:2])
        sw.check_draws(prepared)
        manifest = sw.manifest_of(job, prepared)
        out = args.out or default_out(manifest)
        workers, why = default_workers(args)
        say(f"sweep: computing {why}")
        _require("pyarrow", "the rows are written as Parquet: pip install pyarrow")
        if workers or args.cluster:
            _require(
                "distributed", "pip install 'dask[distributed]', or run in this process with --workers 0"
            )
        if args.tune:
            _require("optuna", "--tune needs optuna: pip install optuna")
        labels = {k: scenario.label(k) for k in keys}
        say(prepared.uncertainty.describe())
        stats = run(
            job,
            keys,
            out,
            workers=workers,
            cluster=args.cluster,
            max_chunks=args.max_chunks,
            progress=False if quiet else None,
            log=say,
        )
        if not stats["complete"]:
            left = stats["planned"] - stats["on_disk_before"] - stats["computed"]
            say(f"sweep: stopped after {stats['computed']} chunk(s), {left} to go; rerun to resume")
            return 0
        summary = finish(job, keys, out, labels)
    except (ConfigurationError, DesignError) as exc:
        print(f"sweep: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "\nsweep: interrupted; the finished chunks are on disk, rerun the command to resume",
            file=sys.stderr,
        )
        return 130
    except Exception as exc:  # a chunk failed on a worker (KilledWorker, ...)
        print(
            f"sweep: a chunk failed: {type(exc).__name__}: {exc}; rerun the command to resume",
            file=sys.stderr,
        )
        return 1
    if quiet:
        print(json.dumps({"out": str(out), "labels": labels, "controllers": summary}, indent=2))
    else:
        print()
        print(sw.compact_table(summary, labels))
        print(
            f"\nsweep: rows in {out / 'runs.parquet'} and {out / 'runs.csv'}; summary in {out / 'summary.md'}"
        )
    if args.plots:
        for path in write_figures(out, keys, labels, parameters):
            say(f"wrote {path}")
    if args.tune:
        try:
            result = tune(
                job,
                args.tune,
                index=args.tune_index,
                trials=args.tune_trials,
                samples=args.tune_samples,
                u_limit=args.u_limit,
                alpha_limit=args.alpha_limit,
                seed=prepared.uncertainty.seed,
                log=say,
            )
        except (ConfigurationError, DesignError) as exc:
            print(f"sweep: {exc}", file=sys.stderr)
            return 2
        print_tuning(result, say)
    return 0


def print_tuning(result: dict[str, Any], say: Any) -> None:
    import yaml

    nominal = result["nominal"]
    name = result["index"]
    say(
        f"\ntune {result['controller']}: nominal design over {result['members']} members: {name} p95 "
        f"{nominal['p95']:.4g}, diverged {nominal['diverged']}, peak |u| p95 {nominal['peak_u_p95']:.4g}"
    )
    if result["gains"] is None:
        say("tune: no trial met the limits (every member stable, peak |u| and |alpha| p95 within them)")
        c = result["closest"]
        gains = {k: float(f"{v:.4g}") for k, v in c["gains"].items()}
        say(
            f"tune: closest {gains}: {name} p95 {c['p95']:.4g}, diverged {c['diverged']}, peak |u| p95 "
            f"{c['peak_u_p95']:.4g}, peak |alpha| p95 {c['peak_alpha_p95']:.4g}"
        )
        return
    tuned = result["tuned"]
    say(
        f"tune {result['controller']}: best gains {result['gains']}: {name} p95 {tuned['p95']:.4g}, "
        f"peak |u| p95 {tuned['peak_u_p95']:.4g}, peak |alpha| p95 {tuned['peak_alpha_p95']:.4g}"
    )
    say("Paste into the scenario (replaces the controller's entry):\n")
    say(
        yaml.safe_dump(
            {"controllers": {result["controller"]: result["spec"]}}, sort_keys=False, default_flow_style=None
        )
    )


if __name__ == "__main__":
    sys.exit(main())
