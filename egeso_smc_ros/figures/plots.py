"""PNG figures in the style of the paper's Figures 2-7 and 10-14 (matplotlib, no display).

Each function takes {label: SimulationResult} (or one result) and writes one PNG; the caller
chooses the folder. Units follow REP-103 (rad, rad/s, V) for the SLFM and plain units for the
numerical examples.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt
import numpy as np

from ..core.simulation import SimulationResult

Results = Mapping[str, SimulationResult]


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def output_and_control(results: Results, path: Path, y_label: str, u_label: str, title: str) -> Path:
    """Output y with the set point, and the applied control u (Figures 2 and 5)."""
    fig, (ax_y, ax_u) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    first = next(iter(results.values()))
    ax_y.plot(first.t, first.r, "k--", lw=1, label="set point r")
    for label, res in results.items():
        ax_y.plot(res.t, res.y, lw=1.3, label=label)
        ax_u.plot(res.t, res.u, lw=1.1, label=label)
    ax_y.set_ylabel(y_label)
    ax_u.set_ylabel(u_label)
    ax_u.set_xlabel("time [s]")
    ax_y.set_title(title)
    for ax in (ax_y, ax_u):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def sliding_surface(results: Results, path: Path, title: str) -> Path:
    """sigma (and sigma* with reaching-phase elimination) of the sliding-mode controllers."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, res in results.items():
        if np.all(np.isnan(res.sigma)):
            continue
        ax.plot(res.t, res.sigma_star, lw=1.3, label=f"{label}: sigma*")
        if not np.allclose(res.sigma, res.sigma_star, equal_nan=True):
            ax.plot(res.t, res.sigma, lw=1.0, ls="--", label=f"{label}: sigma (no elimination)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("sliding variable")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def estimation_errors(res: SimulationResult, path: Path, state_labels: list[str], title: str) -> Path:
    """x - x-hat for every state and d - d-hat (Figures 4, 7 and 14)."""
    rows = res.n + 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 1.8 * rows + 1), sharex=True)
    for i in range(res.n):
        axes[i].plot(res.t, res.x[:, i] - res.x_hat[:, i], lw=1.2)
        axes[i].set_ylabel(f"{state_labels[i]} error")
    axes[-1].plot(res.t, res.d - res.d_hat, lw=1.2, color="C3")
    axes[-1].set_ylabel("d - d-hat")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def states_true_and_estimated(res: SimulationResult, path: Path, state_labels: list[str], title: str) -> Path:
    """Actual and estimated states (Figure 13)."""
    fig, axes = plt.subplots(res.n, 1, figsize=(8, 1.9 * res.n + 1), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(res.t, res.x[:, i], lw=1.4, label="actual")
        ax.plot(res.t, res.x_hat[:, i], lw=1.0, ls="--", label="estimated")
        ax.set_ylabel(state_labels[i])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)


def disturbance_estimate(res: SimulationResult, path: Path, unit: str, title: str) -> Path:
    """Lumped disturbance d, its estimate d-hat and the error (Figures 7 and 14)."""
    fig, (ax_d, ax_e) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax_d.plot(res.t, res.d, lw=1.4, label="d (true)")
    ax_d.plot(res.t, res.d_hat, lw=1.0, ls="--", label="d-hat (EGESO)")
    ax_d.set_ylabel(f"disturbance [{unit}]")
    ax_d.legend(fontsize=8)
    ax_e.plot(res.t, res.d - res.d_hat, lw=1.2, color="C3")
    ax_e.set_ylabel(f"d - d-hat [{unit}]")
    ax_e.set_xlabel("time [s]")
    ax_d.set_title(title)
    for ax in (ax_d, ax_e):
        ax.grid(alpha=0.3)
    return _save(fig, path)


def slfm_tracking(results: Results, path: Path, title: str) -> Path:
    """theta tracking with a zoom on the step, and the tip deflection alpha (Figure 10)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 8))
    first = next(iter(results.values()))
    axes[0].plot(first.t, first.r, "k--", lw=1, label="set point")
    for label, res in results.items():
        axes[0].plot(res.t, res.x[:, 0], lw=1.3, label=label)
        axes[1].plot(res.t, res.x[:, 0], lw=1.3, label=label)
        axes[2].plot(res.t, res.x[:, 1], lw=1.1, label=label)
    axes[1].plot(first.t, first.r, "k--", lw=1)
    axes[1].set_xlim(0, min(3.0, first.t[-1]))
    r_final = float(first.r[-1])
    axes[1].set_ylim(0.8 * r_final, 1.1 * r_final) if r_final > 0 else None
    axes[0].set_ylabel("theta [rad]")
    axes[1].set_ylabel("theta [rad] (zoom)")
    axes[2].set_ylabel("alpha [rad]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def control_signal(results: Results, path: Path, unit: str, title: str) -> Path:
    """Applied control input of each controller (Figure 11)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, res in results.items():
        ax.plot(res.t, res.u, lw=1.1, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"u [{unit}]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
