"""Figures of a robustness sweep (matplotlib, PNG), from its ``runs.parquet``.

``figures/index_distributions.png``: a box per controller for each index, over the stable
members. ``figures/stability_map_<p1>_<p2>.png``: each member at its two varied parameters,
coloured by IAE, the diverged members as red crosses.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.batch import BATCH_INDEX_NAMES
from ..runs.sweep import TITLES


def write_figures(
    out: Path, controllers: Sequence[str], labels: dict[str, str], parameters: Sequence[str]
) -> list[Path]:
    """``figures/index_distributions.png`` (a box per controller for each index, stable
    members) and ``figures/stability_map_<p1>_<p2>.png`` (each member at its two parameters,
    coloured by IAE, diverged members as red crosses), from ``runs.parquet``."""
    import matplotlib

    matplotlib.use("Agg")
    import pyarrow.parquet as pq

    table = pq.read_table(out / "runs.parquet")
    columns = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    folder = out / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    paths = [index_distributions(columns, controllers, labels, folder / "index_distributions.png")]
    if len(parameters) == 2:
        paths.append(stability_map(columns, controllers, labels, parameters, folder))
    return paths


def index_distributions(
    columns: dict[str, Any], controllers: Sequence[str], labels: dict[str, str], path: Path
) -> Path:
    """A box (p25-p75, whiskers p5-p95) per controller for each index, over the stable members."""
    import matplotlib.pyplot as plt

    which = columns["controller"]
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
        ax.set_title(TITLES[name], fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(
        "Index distributions over the perturbed plants (stable members; box p25-p75, whiskers p5-p95)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def stability_map(
    columns: dict[str, Any],
    controllers: Sequence[str],
    labels: dict[str, str],
    parameters: Sequence[str],
    folder: Path,
) -> Path:
    """Each member at its two parameters ``parameters``, coloured by IAE (log scale), the
    diverged members as red crosses; one panel per controller."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    p1, p2 = parameters
    which = columns["controller"]
    fig, axes = plt.subplots(
        1, len(controllers), figsize=(4.2 * len(controllers), 4), squeeze=False, layout="constrained"
    )
    iae = columns["IAE"]
    good = iae[np.isfinite(iae) & (iae > 0) & ~columns["diverged"]]
    norm = LogNorm(float(good.min()), float(good.max())) if len(good) and good.max() > good.min() else None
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
    return path
