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
import dataclasses
import json
import math
import sys
import warnings
from pathlib import Path
from typing import Any

import yaml

from .core.errors import ConfigurationError, DesignError
from .core.margins import margin_warnings
from .core.metrics import INDEX_NAMES
from .core.profiles import profile_from_dict
from .core.scenario import Scenario, load_scenario
from .core.simulation import SIMULATION_MODES, SimulationResult, simulate

TARGETS = ("table1", "table2", "slfm")
PAPER_CONTROLLERS = ("gesobc", "egesobc", "lesosmc", "proposed")
COLUMN_TITLES = {
    "IAE": "IAE",
    "ISE": "ISE",
    "ITAE": "ITAE",
    "ITSE": "ITSE",
    "control_ITAE": "u ITAE",
}


def paper_tables() -> dict[str, Any]:
    """The published tables (comparison column only), from config/paper_tables.yaml."""
    from .core.scenario import scenario_dirs

    for d in scenario_dirs():
        path = d.parent / "paper_tables.yaml"
        if path.is_file():
            return yaml.safe_load(path.read_text())
    raise ConfigurationError("paper_tables.yaml: not found beside the scenario files")


def _scale_label(scale: float) -> str:
    if scale == 1.0:
        return ""
    return f" (1e{round(math.log10(scale))})"


def format_table(table: dict[str, Any], ours: dict[str, dict[str, float]], labels: dict[str, str]) -> str:
    """The paper's table with 'ours / paper (ratio)' in each cell, in the paper's scale."""
    scale = {k: table["scale"].get(k, 1.0) for k in INDEX_NAMES}
    head = ["Controller".ljust(22)] + [
        f"{COLUMN_TITLES[k]}{_scale_label(scale[k])}".ljust(25) for k in INDEX_NAMES
    ]
    lines = [table["title"], "cell: ours / paper (ours/paper)", " | ".join(head)]
    lines.append("-" * len(lines[-1]))
    for key, indices in ours.items():
        paper_row = table["rows"].get(key, {})
        cells = [labels[key].ljust(22)]
        for k in INDEX_NAMES:
            value = indices[k] / scale[k]
            if k in paper_row:
                ref = float(paper_row[k])
                cells.append(f"{value:.4g} / {ref:.4g} ({value / ref:.3f})".ljust(25))
            else:
                cells.append(f"{value:.4g} / -".ljust(25))
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def run_scenario(
    scenario: Scenario, keys: list[str], mode: str | None = None
) -> tuple[dict[str, SimulationResult], list[str]]:
    """Simulate each controller key of ``scenario``; returns results by key and design notes."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loops = {key: scenario.build_loop(key) for key in keys}
    results = {
        key: simulate(loop, scenario.horizon, scenario.step, mode or scenario.mode)
        for key, loop in loops.items()
    }
    return results, sorted({str(w.message) for w in caught})


def write_plots(
    target: str, scenario: Scenario, results: dict[str, SimulationResult], folder: Path
) -> list[Path]:
    """The paper's figures for this target (2-4, 5-7 or 10-14)."""
    from .figures import plots

    by_label = {scenario.label(k): r for k, r in results.items()}
    proposed = results.get("proposed") or next(iter(results.values()))
    names = list(scenario.plant.state_names)
    out = []
    if target == "slfm":
        out.append(
            plots.slfm_tracking(
                by_label,
                folder / "figure10_slfm_theta_alpha.png",
                "SLFM: theta tracking and tip deflection alpha",
            )
        )
        out.append(
            plots.control_signal(by_label, folder / "figure11_slfm_control.png", "V", "SLFM: motor voltage")
        )
        out.append(
            plots.sliding_surface(by_label, folder / "figure12_slfm_sigma.png", "SLFM: sliding surface")
        )
        units = ["theta [rad]", "alpha [rad]", "theta' [rad/s]", "alpha' [rad/s]"]
        out.append(
            plots.states_true_and_estimated(
                proposed,
                folder / "figure13_slfm_states.png",
                units,
                "SLFM (proposed): actual and estimated states",
            )
        )
        out.append(
            plots.disturbance_estimate(
                proposed,
                folder / "figure14_slfm_disturbance.png",
                "rad/s^2",
                "SLFM (proposed): disturbance estimate and its error",
            )
        )
        return out
    if target == "own":  # a scenario of one's own: output and control signal
        out.append(
            plots.output_and_control(
                by_label, folder / f"{scenario.name}_output_control.png", "y", "u", scenario.description
            )
        )
        return out
    first, example = (2, 1) if target == "table1" else (5, 2)
    out.append(
        plots.output_and_control(
            by_label,
            folder / f"figure{first:02d}_example{example}_output_control.png",
            "y",
            "u",
            f"Example {example}: output and control signal",
        )
    )
    out.append(
        plots.sliding_surface(
            by_label,
            folder / f"figure{first + 1:02d}_example{example}_sigma.png",
            f"Example {example}: sliding surface",
        )
    )
    out.append(
        plots.estimation_errors(
            proposed,
            folder / f"figure{first + 2:02d}_example{example}_errors.png",
            names,
            f"Example {example} (proposed): estimation errors",
        )
    )
    return out


def with_run(scenario: Scenario, setpoint: str | None, horizon: float | None) -> Scenario:
    """``scenario`` with the set point and horizon given on the command line (None: its own)."""
    if setpoint is not None:
        try:
            spec = yaml.safe_load(setpoint)
        except yaml.YAMLError:
            raise ConfigurationError(f"--setpoint: not valid YAML: {setpoint!r}") from None
        profile_from_dict(spec, "--setpoint")
        scenario = dataclasses.replace(scenario, setpoint_spec=spec)
    if horizon is not None:
        if not (math.isfinite(horizon) and horizon > 0):
            raise ConfigurationError(f"--horizon: must be positive, got {horizon}")
        scenario = dataclasses.replace(scenario, horizon=horizon)
    return scenario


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
