"""The paper's comparison tables from the scenario files: the published values, our indices.

The paper's numbers (``config/paper_tables.yaml``) are only the comparison column:
:func:`format_table` prints our value, the paper's and their ratio per cell, in the paper's
scale factors. :func:`run_scenario` simulates the controllers of a scenario.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any

import yaml

from ..core.errors import ConfigurationError
from ..core.metrics import INDEX_NAMES
from ..core.profiles import profile_from_dict
from ..core.scenario import Scenario
from ..core.simulation import SimulationResult, simulate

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
    from ..core.scenario import scenario_dirs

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
