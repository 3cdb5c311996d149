"""Robustness sweep: each controller, designed once on the nominal plant, on N perturbed plants.

Usage::

    python -m egeso_smc_ros.sweep SCENARIO [--controllers KEYS] [--samples N] [--seed S]
        [--out DIR] [--workers N | --no-cluster | --cluster tcp://HOST:PORT] [--chunk-size N]
        [--horizon T] [--mode continuous|sampled] [--max-chunks N] [--plots] [--map P1,P2]
        [--json] [--tune KEY [--tune-index IAE] [--tune-trials N] [--tune-samples N]
        [--u-limit U] [--alpha-limit A]]

SCENARIO is a scenario with an ``uncertainty:`` block (e.g. ``slfm_robustness``). The members
are cut into chunks (``--chunk-size``, default 100) that run on a pool of processes forked from
this one, one a core (the default: the fastest way measured on one machine, see
``bench/bench_sweep_default.py``), in this process (``--workers 0`` / ``--no-cluster``), on a
local Dask cluster of N worker processes (``--workers N``) or on an existing Dask scheduler
(``--cluster tcp://host:port``; its workers need this package installed): the cluster is for
more machines. The client writes each finished
chunk to ``OUT/chunks/`` as it completes, so memory stays O(chunk) and an interrupted sweep
resumes when the same command is run again. The same seed gives the same rows anywhere.

Output (``--out``, default ``out/sweep/<scenario>_<hash of the arguments>``): ``runs.parquet``
and ``runs.csv`` (one row per controller and member), ``summary.json`` and ``summary.md`` (per
controller: fraction stable, settled, linearly stable, p5 / p50 / p95 of each index over the
stable members; :mod:`~egeso_smc_ros.runs.sweep`), with ``--plots`` ``figures/`` (index
distributions, a stability / IAE map over two varied parameters, ``--map``), also printed.

``--tune KEY`` searches the gains of one sliding-mode controller (Optuna, TPE;
:mod:`~egeso_smc_ros.runs.tuning`) that minimise ``--tune-index`` at its 95th percentile over
the first ``--tune-samples`` members, every member stable and the 95th percentiles of peak |u|
and peak |alpha| within ``--u-limit`` and ``--alpha-limit``; it prints the controller's spec
with those gains as YAML to paste into the scenario. Exit: 0 done (or stopped by
``--max-chunks``), 2 bad input (one line), 1 a chunk failed, 130 interrupted.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path

from .core.batch import BATCH_INDEX_NAMES
from .core.errors import ConfigurationError, DesignError
from .core.simulation import SIMULATION_MODES
from .figures.sweep_figures import write_figures
from .runs import sweep as sw
from .runs import sweep_executor as se
from .runs.tuning import print_tuning, tune

PAPER_CONTROLLERS = ("gesobc", "egesobc", "lesosmc", "proposed")
JOB_ARGUMENTS = ("samples", "seed", "horizon", "mode", "chunk_size")  # flags of sw.job_from_scenario


def default_workers(args: argparse.Namespace) -> se.Choice:
    """Where the chunks run, and why (:func:`.runs.sweep_executor.choose`)."""
    return se.choose(args.no_cluster, args.workers, args.cluster)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sweep", description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("scenario", help="a scenario with an uncertainty: block (a name or a .yaml path)")
    add("--controllers", help="comma-separated keys (default: the paper's four, or all)")
    add("--samples", type=int, help="random draws per grid point (default: the scenario's)")
    add("--seed", type=int, help="seed of the draws (default: the scenario's)")
    add("--out", type=Path, help="output folder (default out/sweep/<scenario>_<hash>)")
    add("--workers", type=_positive_int, help="local Dask workers (default 0: in this process)")
    add("--no-cluster", action="store_true", help="run the chunks in this process")
    add("--cluster", metavar="ADDRESS", help="an existing Dask scheduler, tcp://host:port")
    add("--chunk-size", type=int, default=sw.DEFAULT_CHUNK, help="members per chunk (100)")
    add("--horizon", type=float, help="run length [s] (default: the scenario's)")
    add("--mode", choices=SIMULATION_MODES, help="override the scenario's mode")
    add("--max-chunks", type=_positive_int, help="compute at most N chunks now (resume later)")
    add("--plots", action="store_true", help="write the figures into OUT/figures")
    add("--map", help="two varied parameters of the stability map (default: the first two)")
    add("--json", action="store_true", help="print the summary as JSON only")
    add("--tune", metavar="KEY", help="tune this controller's gains over the spread")
    add("--tune-index", default="IAE", choices=BATCH_INDEX_NAMES, help="index to minimise")
    add("--tune-trials", type=int, default=30, help="Optuna trials (30)")
    add("--tune-samples", type=int, default=100, help="members of the spread per trial (100)")
    add("--u-limit", type=float, default=math.inf, help="bound on p95 of peak |u| (none)")
    add("--alpha-limit", type=float, default=math.inf, help="bound on p95 of peak |alpha|")
    return parser


def _fail(text: str, code: int, lead: str = "") -> int:
    print(f"{lead}sweep: {text}", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    say = functools.partial(print, file=sys.stderr if args.json else sys.stdout, flush=True)
    try:
        job = sw.job_from_scenario(args.scenario, **{k: getattr(args, k) for k in JOB_ARGUMENTS})
        sel = se.select(job, args.controllers, args.map, args.tune, PAPER_CONTROLLERS)
        out = args.out or se.default_out(sw.manifest_of(job, sel.prepared))
        choice = default_workers(args)
        say(f"sweep: computing {choice.why}")
        se.check_installed(cluster=bool(choice.dask_workers or args.cluster), tuning=bool(args.tune))
        say(sel.prepared.uncertainty.describe())
        stats = se.run(
            job, sel.controllers, out, workers=choice.dask_workers, cluster=args.cluster,
            pool=choice.pool_workers, max_chunks=args.max_chunks,
            progress=False if args.json else None, log=say,
        )  # fmt: skip
        if not stats["complete"]:
            left = stats["planned"] - stats["on_disk_before"] - stats["computed"]
            say(f"sweep: stopped after {stats['computed']} chunk(s), {left} to go; rerun to resume")
            return 0
        summary = se.finish(job, sel.controllers, out, sel.labels)
    except (ConfigurationError, DesignError) as exc:
        return _fail(str(exc), 2)
    except KeyboardInterrupt:
        return _fail("interrupted; the finished chunks are on disk, rerun the command to resume", 130, "\n")
    except Exception as exc:  # a chunk failed on a worker (KilledWorker, ...)
        return _fail(f"a chunk failed: {type(exc).__name__}: {exc}; rerun the command to resume", 1)
    if args.json:
        print(json.dumps({"out": str(out), "labels": sel.labels, "controllers": summary}, indent=2))
    else:
        print(f"\n{sw.compact_table(summary, sel.labels)}")
        where = f"rows in {out / 'runs.parquet'} and {out / 'runs.csv'}; summary in {out / 'summary.md'}"
        print(f"\nsweep: {where}")
    if args.plots:
        for path in write_figures(out, sel.controllers, sel.labels, sel.parameters):
            say(f"wrote {path}")
    if args.tune:
        try:
            result = tune(
                job, args.tune, index=args.tune_index, trials=args.tune_trials, samples=args.tune_samples,
                u_limit=args.u_limit, alpha_limit=args.alpha_limit, seed=sel.prepared.uncertainty.seed,
                log=say,
            )  # fmt: skip
        except (ConfigurationError, DesignError) as exc:
            return _fail(str(exc), 2)
        print_tuning(result, say)
    return 0


if __name__ == "__main__":
    sys.exit(main())
