"""The paper's comparison done the ROS way: each controller over ROS, one bag each, one table.

Usage::

    python -m egeso_smc_ros.compare --scenario slfm [--controllers proposed,gesobc,egesobc,lesosmc]
        [--mode lockstep|realtime] [--duration S] [--out DIR] [--baseline KEY] [--plots]

Runs the closed loop (``bringup.run_closed_loop``) once per controller with the recorder,
analyses the bags (``analyze``) and prints the comparison table; the bags, the table (Markdown,
CSV, JSON) and with ``--plots`` the figures go into ``--out`` (default
``out/compare/<scenario>_<start time>``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from datetime import datetime
from pathlib import Path

from .core.errors import ConfigurationError, DesignError
from .core.sampled import LOCKSTEP, TIMING_MODES
from .core.scenario import Scenario, load_scenario
from .runs.analysis import BagRun, analyze_bag, comparison, describe, table_csv, table_text
from .runs.closed_loop import run_closed_loop
from .runs.discovery import keep_discovery_local
from .runs.progress import Progress


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="compare", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="slfm")
    parser.add_argument("--controllers", help="comma-separated keys (default: the scenario's four)")
    parser.add_argument("--mode", choices=TIMING_MODES, default=LOCKSTEP)
    parser.add_argument("--duration", type=float, help="run length [s] (default: the scenario horizon)")
    parser.add_argument("--out", type=Path, help="folder for bags and tables")
    parser.add_argument("--baseline", help="controller key of the ratio columns (default: the first)")
    parser.add_argument("--plots", action="store_true", help="also write the figures into --out")
    args = parser.parse_args(argv)
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    print(f"{parser.prog}: {keep_discovery_local()}", file=sys.stderr)  # the nodes inherit it
    try:
        scenario = load_scenario(args.scenario)
        keys = args.controllers.split(",") if args.controllers else default_controllers(scenario)
        for key in keys:
            scenario.controller_spec(key)  # unknown keys fail before anything runs
    except ConfigurationError as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("out/compare") / f"{scenario.name}_{datetime.now():%Y%m%d_%H%M%S}"
    runs: list[BagRun] = []
    horizon = scenario.horizon if args.duration is None else args.duration
    for n, key in enumerate(keys, 1):
        bag = out / key
        print(f"compare: {scenario.label(key)} over ROS ({args.mode}) -> {bag}", flush=True)
        progress = Progress(horizon, f"[{n}/{len(keys)}] {key}")  # on a terminal only
        try:
            logs = out / "logs" / key
            run_closed_loop(
                args.scenario,
                key,
                args.mode,
                args.duration,
                bag=bag,
                log_dir=logs,
                on_progress=progress.update,
            )
            progress.close()
            runs.append(analyze_bag(bag))
        except (ConfigurationError, DesignError, RuntimeError) as exc:
            progress.close()
            print(f"compare: {key}: {exc}", file=sys.stderr)
    if not runs:
        return 2
    for run in runs:
        print(describe(run))
    baseline = args.baseline if args.baseline in keys else None
    rows, base = comparison(runs, baseline)
    print()
    print(table_text(rows, base))
    (out / "table.md").write_text(table_text(rows, base, markdown=True) + "\n")
    (out / "table.csv").write_text(table_csv(rows))
    (out / "table.json").write_text(json.dumps({"baseline": base, "rows": rows}, indent=2, default=float))
    print(f"compare: bags and tables in {out}")
    if args.plots:
        from .figures.bag_figures import write_figures

        write_figures(runs, out / "figures")
    return 0 if len(runs) == len(keys) else 1


def default_controllers(scenario: Scenario) -> list[str]:
    """The paper's four, in its order, where the scenario has them; else all its controllers."""
    paper = [k for k in ("gesobc", "egesobc", "lesosmc", "proposed") if k in scenario.controllers]
    return paper or list(scenario.controllers)


if __name__ == "__main__":
    sys.exit(main())
