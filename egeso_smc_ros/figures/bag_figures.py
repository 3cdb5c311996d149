"""PNG figures of analysed bags, like the paper's Figures 10-18 (matplotlib, no display).

Per bag: theta tracking with a zoom on the step, alpha, control voltage, sliding variable,
estimated against true states, disturbance estimate and its error. Across bags: theta, alpha
and voltage of every controller on one figure each.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt
import numpy as np

from .plots import _save

if TYPE_CHECKING:
    from ..runs.analysis import BagRun

#: Axis labels of the SLFM (REP-103); other plants get plain names.
SLFM_UNITS = {
    "theta": "θ [rad]",
    "alpha": "α [rad]",
    "theta_dot": "θ' [rad/s]",
    "alpha_dot": "α' [rad/s]",
    "d": "d [rad/s²]",
}


def _unit(run: BagRun, name: str) -> str:
    return SLFM_UNITS.get(name, name) if run.scenario.name.startswith("slfm") else name


def _output_label(run: BagRun) -> str:
    return "θ [rad]" if run.scenario.name.startswith("slfm") else "y"


def write_figures(runs: Sequence[BagRun], folder: Path) -> list[Path]:
    """All figures of ``runs`` into ``folder``; returns the files written."""
    paths: list[Path] = []
    for run in runs:
        stem = run.path.name
        paths.append(tracking([run], folder / f"{stem}_theta.png", f"{run.label}: output tracking"))
        if "alpha" in run.series:
            paths.append(
                signal([run], "alpha", folder / f"{stem}_alpha.png", _unit(run, "alpha"), "tip deflection")
            )
        paths.append(signal([run], "u", folder / f"{stem}_voltage.png", "u [V]", "control voltage"))
        if "ctl:sigma" in run.series:
            paths.append(signal([run], "ctl:sigma", folder / f"{stem}_sigma.png", "σ", "sliding variable"))
        states = estimated_states(run, folder / f"{stem}_states.png")
        if states is not None:
            paths.append(states)
        dist = disturbance(run, folder / f"{stem}_disturbance.png")
        if dist is not None:
            paths.append(dist)
    if len(runs) > 1:
        paths.append(tracking(runs, folder / "compare_theta.png", "output tracking"))
        if all("alpha" in r.series for r in runs):
            paths.append(
                signal(runs, "alpha", folder / "compare_alpha.png", _unit(runs[0], "alpha"), "tip deflection")
            )
        paths.append(signal(runs, "u", folder / "compare_voltage.png", "u [V]", "control voltage"))
    return paths


def tracking(runs: Sequence[BagRun], path: Path, title: str) -> Path:
    """Output and set point, with an inset zoomed on the step (rise and settling)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    first = runs[0]
    ax.plot(first.run.t, first.run.r, "k--", lw=1, label="set point r")
    for run in runs:
        ax.plot(run.run.t, run.run.y, lw=1.3, label=run.label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(_output_label(first))
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    windows = [w for w in (_step_window(run) for run in runs) if w is not None]
    if windows:
        # One zoom that shows every run's approach to the set point.
        window = (min(w[0] for w in windows), max(w[1] for w in windows), windows[0][2], windows[0][3])
        t0, t1, low, high = window
        inset = ax.inset_axes((0.45, 0.3, 0.3, 0.35))
        for run in runs:
            inset.plot(run.run.t, run.run.y, lw=1.1)
        inset.plot(first.run.t, first.run.r, "k--", lw=0.8)
        inset.set_xlim(t0, t1)
        inset.set_ylim(low, high)
        inset.set_title("zoom on the step", fontsize=7)
        inset.tick_params(labelsize=6)
        inset.grid(alpha=0.3)
        ax.indicate_inset_zoom(inset, edgecolor="0.5")
    return _save(fig, path)


def _step_window(run: BagRun) -> tuple[float, float, float, float] | None:
    """Time and value range around the approach to the set point (±5 % of the step)."""
    t, y, r = run.run.t, run.run.y, run.run.r
    step = float(r[-1] - y[0])
    if not np.isfinite(step) or abs(step) < 1e-12:
        return None
    settle = run.indices.get("settling_time_s", np.nan)
    t1 = min(float(t[-1]), 2.0 * settle if np.isfinite(settle) and settle > 0 else float(t[-1]) / 3)
    near = np.abs(y - r[-1]) <= 0.05 * abs(step)
    t0 = float(t[np.argmax(near)]) * 0.8 if np.any(near) else 0.0
    if t1 <= t0:
        return None
    margin = 0.05 * abs(step)
    return t0, t1, float(r[-1]) - margin, float(r[-1]) + margin


def signal(runs: Sequence[BagRun], key: str, path: Path, unit: str, title: str) -> Path:
    """One series of every run against time."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for run in runs:
        ax.plot(run.series["t"], run.series[key], lw=1.2, label=run.label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(unit)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def estimated_states(run: BagRun, path: Path) -> Path | None:
    """Each estimated state against the true one (where the simulator recorded it)."""
    names = [
        key.removeprefix("true:")
        for key in run.series
        if key.startswith("true:")
        and f"hat:{key.removeprefix('true:')}_hat" in run.series
        and key != "true:d"
    ]
    if not names:
        return None
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.2 * len(names)), sharex=True, squeeze=False)
    t = run.series["t"]
    for ax, name in zip(axes[:, 0], names, strict=True):
        ax.plot(t, run.series[f"true:{name}"], "k", lw=1.3, label=f"{name} (true)")
        ax.plot(t, run.series[f"hat:{name}_hat"], "--", lw=1.1, label=f"{name} (estimate)")
        ax.set_ylabel(_unit(run, name))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0, 0].set_title(f"{run.label}: estimated and true states")
    axes[-1, 0].set_xlabel("time [s]")
    return _save(fig, path)


def disturbance(run: BagRun, path: Path) -> Path | None:
    """d_hat against the true lumped disturbance d, and the estimation error."""
    if "hat:d_hat" not in run.series or "true:d" not in run.series:
        return None
    t, d, d_hat = run.series["t"], run.series["true:d"], run.series["hat:d_hat"]
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax.plot(t, d, "k", lw=1.3, label="d (true)")
    ax.plot(t, d_hat, "--", lw=1.1, label="d̂ (EGESO)")
    ax.set_ylabel(_unit(run, "d"))
    ax.set_title(f"{run.label}: disturbance estimate")
    ax_err.plot(t, d_hat - d, lw=1.1, color="tab:red")
    ax_err.set_ylabel("d̂ - d")
    ax_err.set_xlabel("time [s]")
    for a in (ax, ax_err):
        a.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
