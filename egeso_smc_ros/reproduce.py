"""Regenerate the paper's comparison tables and figures from the scenario files.

Usage::

    python -m egeso_smc_ros.reproduce {table1,table2,slfm} [--json FILE] [--plots DIR]
    python -m egeso_smc_ros.reproduce my_arm.yaml [--controllers KEYS] [--json FILE] [--plots DIR]
        [--setpoint PROFILE] [--horizon S]

Prints the paper's table layout (with its scale factors): our value, the paper's value and their
ratio per cell. The paper's numbers (config/paper_tables.yaml) are only the comparison column.
Any other target is a scenario (a name or a path to a YAML file, e.g. one of your own arm): its
controllers' indices, without a paper column. ``--json`` writes our indices in plain units (no
scale factors). ``--setpoint`` (a YAML profile, as the reference generator's ``setpoint_profile``)
and ``--horizon`` run the scenario with another set point and length, e.g. those of a recorded
validation run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .core.errors import ConfigurationError, DesignError
from .core.margins import margin_warnings
from .core.scenario import load_scenario
from .core.simulation import SIMULATION_MODES
from .figures.paper_figures import write_plots
from .runs.reproduction import (
    PAPER_CONTROLLERS,
    TARGETS,
    format_table,
    paper_tables,
    run_scenario,
    with_run,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="reproduce", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "target", help=f"{', '.join(TARGETS)} (the paper's tables) or a scenario: a name or a .yaml path"
    )
    parser.add_argument("--json", type=Path, help="write our indices (plain units) to this file")
    parser.add_argument("--plots", type=Path, help="write the paper's figures (PNG) into this folder")
    parser.add_argument("--mode", choices=SIMULATION_MODES, help="override the scenario's simulation mode")
    parser.add_argument(
        "--controllers", help=f"comma-separated controller keys (default: {','.join(PAPER_CONTROLLERS)})"
    )
    parser.add_argument("--setpoint", help="run with this set-point profile (YAML) instead of the scenario's")
    parser.add_argument("--horizon", type=float, help="run this long [s] instead of the scenario's horizon")
    args = parser.parse_args(argv)
    try:
        if args.target in TARGETS:
            table = paper_tables()[args.target]
            scenario = load_scenario(table["scenario"])
            default_keys = list(PAPER_CONTROLLERS)
        else:  # a scenario of one's own: our indices only
            scenario = load_scenario(args.target)
            table = {"title": f"{scenario.name}: {scenario.description}", "scale": {}, "rows": {}}
            paper = [k for k in PAPER_CONTROLLERS if k in scenario.controllers]
            default_keys = paper or list(scenario.controllers)
        keys = args.controllers.split(",") if args.controllers else default_keys
        scenario = with_run(scenario, args.setpoint, args.horizon)
        results, notes = run_scenario(scenario, keys, args.mode)
    except (ConfigurationError, DesignError) as exc:
        print(f"reproduce: {exc}", file=sys.stderr)
        return 2
    sys.stderr.writelines(f"reproduce: warning: {w}\n" for w in margin_warnings(scenario, keys, args.mode))
    for message in notes:
        print(f"note: {message}", file=sys.stderr)
    for key, res in results.items():
        if res.diverged_at is not None:
            print(
                f"reproduce: {scenario.label(key)} diverged at t = {res.diverged_at:.3f} s", file=sys.stderr
            )
    ours = {k: r.indices() for k, r in results.items()}
    labels = {k: scenario.label(k) for k in keys}
    print(format_table(table, ours, labels))
    if table.get("kind") == "experiment":
        print(
            "note: the paper's column is its hardware experiment (staircase set points, a manual impulse);"
            " ratios are indicative only."
        )
    details = {k: r.summary(scenario.transient_end) for k, r in results.items()}
    print("\nStep response (plain units):")
    for key, d in details.items():
        extra = f", peak |alpha| {d['peak_abs_x2']:.4f} rad" if scenario.plant.name.startswith("slfm") else ""
        print(
            f"  {labels[key]:<22} overshoot {d['overshoot_percent']:6.2f} %, 2 % settling "
            f"{d['settling_time_s']:.3f} s, peak |u| {d['peak_abs_u']:.3f}{extra}"
        )
    if args.json:
        payload = {
            "scenario": scenario.name,
            "mode": args.mode or scenario.mode,
            "controllers": {labels[k]: ours[k] for k in keys},
            "details": {labels[k]: details[k] for k in keys},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2, allow_nan=True))
    if args.plots:
        target = args.target if args.target in TARGETS else "own"
        for path in write_plots(target, scenario, results, args.plots):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
