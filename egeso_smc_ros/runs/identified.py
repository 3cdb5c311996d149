"""What ``identify`` reads and writes: a run's record from its bag, and the scenario file of the
identified plant (no rclpy).

The record is the sensors' view of the run, as ``analyze`` reads a hardware bag
(:func:`~.analysis.run_from_measurement`): theta from ``measurement`` (the encoder's reading),
alpha from ``joint_states`` where it was recorded, and u the voltage applied over each period
(the next measurement's effort). A simulated bag is read the same way: its ``ground_truth`` is
never used, so the fit sees what a real arm's bag would hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core.identification import Fit, IdentificationError, Record, slfm_constants
from ..core.plant import SLFM_STATE_NAMES, LinearPlant, QuanserFlexLinkConstants
from ..core.scenario import Scenario, load_scenario
from .analysis import AnalysisError, resolve_scenario, run_from_measurement, run_identity
from .bag import read_bag

#: The topics identification reads (diagnostics: the run's scenario); ``command`` only where the
#: measurements carry no applied voltage (each topic of a 30 s run costs about 1 s to read).
TOPICS = ("measurement", "joint_states", "setpoint", "diagnostics")


@dataclass
class RecordedRun:
    """A bag's record and the base scenario: the nominal model and the controllers."""

    path: Path
    record: Record
    base: Scenario
    notes: list[str] = field(default_factory=list)


def read_record(path: Path | str, base: str | None = None, use_alpha: bool = True) -> RecordedRun:
    """The identification record of a bag, for the plant of ``base`` (default: the scenario the
    bag's run used, from its metadata or /diagnostics).

    Raises
    ------
    IdentificationError, BagError, ConfigurationError
        One line naming the bag: unreadable, no measurement, no voltage, no scenario.
    """
    contents = read_bag(path, topics=TOPICS)
    name = base or run_identity(contents).get("scenario")
    if not name:
        raise IdentificationError(f"bag {contents.path}: which scenario? none recorded; give --base")
    scenario = load_scenario(base) if base else resolve_scenario(name, contents.path)
    plant = scenario.plant
    measurements = contents.messages("measurement")
    if not measurements:
        topics = ", ".join(sorted(contents.topics)) or "none"
        raise IdentificationError(f"bag {contents.path}: no measurement messages (topics: {topics})")
    efforts = any(len(m.msg.effort) and np.isfinite(m.msg.effort[0]) for m in measurements)
    if not efforts:
        commands = read_bag(path, topics=("command",))
        contents.topics.update(commands.topics)
        contents.types.update(commands.types)
    if not efforts and not contents.messages("command"):
        raise IdentificationError(
            f"bag {contents.path}: no voltage: measurement carries no effort and no command was recorded"
        )
    notes = list(contents.notes)
    try:
        run = run_from_measurement(contents, notes)
    except AnalysisError as exc:
        raise IdentificationError(str(exc)) from None
    if not efforts:
        notes.append("the voltage is the command, not the one applied: a safety layer's cut is not seen")
    names, rows, columns = ["y"], [plant.C[0]], [run.y]
    if plant.state_names == SLFM_STATE_NAMES:
        names = ["theta"]
        if use_alpha and run.x.shape[1] >= 2:
            alpha = run.x[:, 1]
            if np.all(np.isfinite(alpha)):
                names.append("alpha")
                rows.append(np.eye(plant.n)[1])
                columns.append(alpha)
            else:
                notes.append("joint_states misses samples of alpha: fitted on theta alone")
    dt = float(np.median(np.diff(run.t)))
    record = Record(dt, run.u, np.column_stack(columns), np.array(rows), tuple(names))
    return RecordedRun(contents.path, record, scenario, notes)


def identified_scenario(base: Scenario, fit: Fit, name: str, bag: Path) -> dict[str, Any]:
    """The base scenario (its set-up and controllers, as written) on the identified plant.

    The base's ``uncertainty:`` is dropped: its constants perturbed a preset the identified
    plant is not built from.
    """
    data = yaml.safe_load(Path(base.source).read_text())
    plant: LinearPlant = fit.plant
    spec = {
        "A": plant.A.tolist(),
        "Bu": plant.Bu.tolist(),
        "Bf": plant.Bf.tolist(),
        "C": plant.C.tolist(),
        "state_names": list(plant.state_names),
    }
    for key in ("internal_disturbance", "saturation"):
        if key in data["plant"]:
            spec[key] = data["plant"][key]
    data.pop("uncertainty", None)
    data.update(
        name=name,
        description=f"identified from {bag.name} (model {fit.structure.model}); controllers of {base.name}",
        plant=spec,
    )
    return data


def write_scenario(path: Path, data: dict[str, Any], header: list[str]) -> None:
    """The scenario as YAML, after ``header`` as comment lines."""
    lines = [f"# {line}" if line else "#" for line in header]
    lines.append(f"# written {datetime.now():%Y-%m-%d %H:%M:%S}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, width=100, default_flow_style=None)
    )


UNITS = {"Ks": "N m/rad", "Jl": "kg m^2", "torque_per_volt": "N m/V", "damping": "N m s/rad", "Km": "V s/rad"}


def report(run: RecordedRun, fit: Fit) -> list[str]:
    """The printout: what was read, each estimate with its standard error, the fit."""
    rec, names = run.record, fit.structure.names
    lines = [
        f"bag {run.path}: {rec.duration:.3f} s, {len(rec.u)} samples at {1 / rec.dt:.0f} Hz, "
        f"outputs {', '.join(rec.names)}; base {run.base.name}",
        *(f"  note: {n}" for n in run.notes),
        f"model {fit.structure.model}: {len(names)} parameters fitted on the first {fit.fit_samples} "
        f"samples ({100 * fit.fit_samples / len(rec.u):.0f} %), {fit.nfev} evaluations",
    ]
    rows = zip(names, fit.estimates, fit.standard_errors, fit.structure.initial(), strict=True)
    for name, value, se, nominal in rows:
        change = f"{100 * (value / nominal - 1):+.2f} % on nominal {nominal:.6g}" if nominal else "nominal 0"
        lines.append(f"  {name:<8} {value:14.6g} +- {se:.3g}  ({100 * se / abs(value):.3f} %)  {change}")
    fits = ", ".join(
        f"{n} {fit.holdout_fit[n]:.2f} % held out ({fit.training_fit[n]:.2f} % fitted)" for n in rec.names
    )
    lines.append(f"fit (NRMSE): {fits}")
    if fit.structure.model == "slfm":
        sheet = QuanserFlexLinkConstants()
        lines.append(
            f"eq. 40-41 constants, given the data sheet's Jeq = {sheet.Jeq} kg m^2 (Km also its Kg = "
            f"{sheet.Kg:g}, Beq = {sheet.Beq}):"
        )
        combos = slfm_constants(dict(zip(names, fit.estimates, strict=True)), fit.covariance, sheet)
        nominal = {"Ks": sheet.Ks, "Jl": sheet.Jl, "Km": sheet.Km}
        for key, (value, se) in combos.items():
            sheet_value = f" (data sheet {nominal[key]:.5g})" if key in nominal else ""
            lines.append(f"  {key:<16} {value:.6g} +- {se:.2g} {UNITS[key]}{sheet_value}")
    return lines


def summary(run: RecordedRun, fit: Fit, validation: dict[str, dict[str, float]]) -> dict[str, Any]:
    """What ``identify --json`` writes."""
    return {
        "bag": str(run.path),
        "model": fit.structure.model,
        "parameters": fit.as_dict(),
        "holdout_fit_percent": fit.holdout_fit,
        "training_fit_percent": fit.training_fit,
        "fit_samples": fit.fit_samples,
        "validation_fit_percent": validation,
        "notes": run.notes,
    }


def print_margins(scenario: Path) -> None:
    """The margins of the scenario's controllers on the identified plant (the margins command)."""
    from .. import margins as margins_command

    print(f"margins of the controllers on the identified plant (python -m egeso_smc_ros.margins {scenario}):")
    margins_command.main([str(scenario)])
