"""The paper's figures from core results (matplotlib, PNG): Figures 2-4 (Example 1), 5-7
(Example 2) and 10-14 (the SLFM), or output and control of a scenario of one's own."""

from __future__ import annotations

from pathlib import Path

from ..core.scenario import Scenario
from ..core.simulation import SimulationResult
from . import plots


def write_plots(
    target: str, scenario: Scenario, results: dict[str, SimulationResult], folder: Path
) -> list[Path]:
    """The paper's figures for this target (2-4, 5-7 or 10-14); ``own``: a scenario's output and
    control signal."""
    by_label = {scenario.label(k): r for k, r in results.items()}
    proposed = results.get("proposed") or next(iter(results.values()))
    if target == "slfm":
        return slfm_figures(by_label, proposed, folder)
    if target == "own":  # a scenario of one's own: output and control signal
        path = folder / f"{scenario.name}_output_control.png"
        return [plots.output_and_control(by_label, path, "y", "u", scenario.description)]
    return example_figures(1 if target == "table1" else 2, by_label, proposed, scenario, folder)


def slfm_figures(
    by_label: dict[str, SimulationResult], proposed: SimulationResult, folder: Path
) -> list[Path]:
    """Figures 10-14: theta and alpha, the voltage, sigma, the proposed scheme's states and its
    disturbance estimate."""
    units = ["theta [rad]", "alpha [rad]", "theta' [rad/s]", "alpha' [rad/s]"]
    return [
        plots.slfm_tracking(
            by_label,
            folder / "figure10_slfm_theta_alpha.png",
            "SLFM: theta tracking and tip deflection alpha",
        ),
        plots.control_signal(by_label, folder / "figure11_slfm_control.png", "V", "SLFM: motor voltage"),
        plots.sliding_surface(by_label, folder / "figure12_slfm_sigma.png", "SLFM: sliding surface"),
        plots.states_true_and_estimated(
            proposed,
            folder / "figure13_slfm_states.png",
            units,
            "SLFM (proposed): actual and estimated states",
        ),
        plots.disturbance_estimate(
            proposed,
            folder / "figure14_slfm_disturbance.png",
            "rad/s^2",
            "SLFM (proposed): disturbance estimate and its error",
        ),
    ]


def example_figures(
    example: int,
    by_label: dict[str, SimulationResult],
    proposed: SimulationResult,
    scenario: Scenario,
    folder: Path,
) -> list[Path]:
    """Figures 2-4 (Example 1) or 5-7 (Example 2): output and control, sigma, the proposed
    scheme's estimation errors."""
    first = 2 if example == 1 else 5
    names = list(scenario.plant.state_names)
    return [
        plots.output_and_control(
            by_label,
            folder / f"figure{first:02d}_example{example}_output_control.png",
            "y",
            "u",
            f"Example {example}: output and control signal",
        ),
        plots.sliding_surface(
            by_label,
            folder / f"figure{first + 1:02d}_example{example}_sigma.png",
            f"Example {example}: sliding surface",
        ),
        plots.estimation_errors(
            proposed,
            folder / f"figure{first + 2:02d}_example{example}_errors.png",
            names,
            f"Example {example} (proposed): estimation errors",
        ),
    ]
