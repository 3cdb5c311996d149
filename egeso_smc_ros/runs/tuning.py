"""Gain tuning over a sweep's spread: one sliding-mode controller's gains searched by Optuna.

:func:`tune` searches the gains of :data:`TUNABLE` (log-uniform, as factors of the nominal
values) that minimise the 95th percentile of an index over the first members of the spread,
subject to every member stable and the 95th percentiles of peak |u| and peak |alpha| within
limits (Optuna's TPE sampler, seeded, with the constraints). :func:`print_tuning` prints the
outcome and the controller's spec with the gains, as YAML to paste into the scenario.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..core.closed_loop import ClosedLoop
from ..core.errors import ConfigurationError, DesignError
from . import sweep as sw

#: The gains --tune searches, per controller type: name -> (low, high) as factors of the
#: nominal value (log-uniform).
TUNABLE = {
    "proposed": {"k_s": (0.25, 4.0), "alpha": (0.25, 4.0)},
    "lesosmc": {"k_s": (0.25, 4.0), "eta": (0.1, 10.0)},
}
_CONSTRAINTS = ("diverged", "peak_u_p95", "peak_alpha_p95")


def search_space(spec: Mapping[str, Any], key: str) -> dict[str, tuple[float, float]]:
    """The gains of controller ``key`` (spec ``spec``) and their ranges around the nominal ones."""
    kind = spec.get("type")
    if kind not in TUNABLE:
        raise ConfigurationError(f"--tune: {key!r} is a {kind}; tunable types: {', '.join(TUNABLE)}")
    space = {}
    for name, (lo, hi) in TUNABLE[kind].items():
        nominal = float(spec.get(name, 1.0))
        if nominal <= 0:
            raise ConfigurationError(f"--tune: controllers.{key}.{name} = {nominal:g}, cannot scale it")
        space[name] = (nominal * lo, nominal * hi)
    return space


def spread_figures(
    prepared: sw.Prepared,
    base: ClosedLoop,
    key: str,
    spec: Mapping[str, Any],
    gains: Mapping[str, float],
    stop: int,
    index: str,
) -> dict[str, float]:
    """Controller ``key`` re-designed with ``gains`` in the nominal loop ``base``, on members
    0 .. stop - 1: the members that diverged, and the p95 of ``index``, peak |u| and peak |alpha|
    over the stable ones."""
    from ..core.scenario import build_controller, tuned_spec

    scenario = prepared.scenario
    design = tuned_spec(spec, gains)
    observer, controller, x_hat0 = build_controller(scenario.plant, scenario.saturation, design)
    loop = ClosedLoop(scenario.plant, observer, controller, base.setpoint, base.disturbance, base.x0, x_hat0)
    cols, _, _ = sw.simulate_members(prepared, loop, key, 0, stop)
    stable = ~cols["diverged"]

    def p95(name: str) -> float:
        v = cols[name][stable]
        v = v[np.isfinite(v)]
        return float(np.percentile(v, 95)) if len(v) else math.inf

    return {
        "diverged": int((~stable).sum()),
        "p95": p95(index),
        "peak_u_p95": p95("peak_abs_u"),
        "peak_alpha_p95": p95("peak_abs_alpha"),
    }


def _objective(
    evaluate: Callable[[dict[str, float]], dict[str, float]],
    space: Mapping[str, tuple[float, float]],
    stop: int,
    u_limit: float,
    alpha_limit: float,
) -> Callable[[Any], float]:
    """Optuna's objective: the p95 of the index, the limits' excess as constraints."""

    def excess(f: dict[str, float]) -> list[float]:
        alpha = f["peak_alpha_p95"] if math.isfinite(f["peak_alpha_p95"]) else 0.0
        return [float(f["diverged"]), f["peak_u_p95"] - u_limit, alpha - alpha_limit]

    def objective(trial: Any) -> float:
        gains = {name: trial.suggest_float(name, lo, hi, log=True) for name, (lo, hi) in space.items()}
        try:
            f = evaluate(gains)
        except (ConfigurationError, DesignError):
            f = {"diverged": stop, "p95": math.inf, "peak_u_p95": math.inf, "peak_alpha_p95": math.inf}
        trial.set_user_attr("figures", f)
        limits = [min(c, 1e12) for c in excess(f)]
        trial.set_user_attr("constraints", limits)
        for name, value in zip(_CONSTRAINTS, limits, strict=True):
            trial.set_constraint(name, value)
        return min(f["p95"], 1e12)

    return objective


def tune(
    job: sw.SweepJob,
    key: str,
    *,
    index: str,
    trials: int,
    samples: int,
    u_limit: float,
    alpha_limit: float,
    seed: int,
    log: Any,
) -> dict[str, Any]:
    """Optuna (TPE, seeded) over the controller's gains: minimise the p95 of ``index`` over
    members 0 .. samples - 1, subject to every member stable and p95 of peak |u| and peak
    |alpha| within the limits. Returns the best feasible gains and figures (or ``None`` gains
    when no trial was feasible) and the nominal design's figures."""
    try:
        import optuna
    except ImportError:
        raise ConfigurationError("--tune: needs optuna (pip install optuna)") from None
    prepared = sw.prepare(job)
    spec = prepared.scenario.controller_spec(key)
    space = search_space(spec, key)
    stop = min(samples, prepared.uncertainty.n_members)

    base = prepared.loop(key)

    def evaluate(gains: dict[str, float]) -> dict[str, float]:
        return spread_figures(prepared, base, key, spec, gains, stop, index)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, trials))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial({name: float(spec[name]) for name in space if name in spec})
    objective = _objective(evaluate, space, stop, u_limit, alpha_limit)
    bar = sw.ChunkProgress(trials, trials * stop, label=f"tune {key}")
    try:
        study.optimize(lambda t: _counted(objective, t, bar, stop), n_trials=trials)
    finally:
        bar.close()
    return _outcome(study, spec, {"controller": key, "index": index, "members": stop})


def _outcome(study: Any, spec: Mapping[str, Any], head: dict[str, Any]) -> dict[str, Any]:
    """The best feasible trial's gains and figures, or the closest trial when none is feasible."""
    from ..core.scenario import tuned_spec

    result: dict[str, Any] = {**head, "nominal": study.trials[0].user_attrs["figures"]}
    feasible = [
        t for t in study.trials if t.value is not None and all(c <= 0 for c in t.user_attrs["constraints"])
    ]
    best = min(feasible, key=lambda t: t.value) if feasible else None
    if best is None:
        result["gains"] = None
        done = [t for t in study.trials if t.value is not None]
        closest = min(done, key=lambda t: sum(max(c, 0.0) for c in t.user_attrs["constraints"]))
        result["closest"] = {"gains": closest.params, **closest.user_attrs["figures"]}
        return result
    result["gains"] = {k: float(f"{v:.4g}") for k, v in best.params.items()}
    result["tuned"] = best.user_attrs["figures"]
    result["spec"] = tuned_spec(copy.deepcopy(dict(spec)), result["gains"])
    return result


def _counted(objective: Any, trial: Any, bar: sw.ChunkProgress, runs: int) -> float:
    value = objective(trial)
    bar.update(runs)
    return value


def print_tuning(result: dict[str, Any], say: Callable[[str], None]) -> None:
    """The outcome of :func:`tune`, and the tuned spec as YAML to paste into the scenario."""
    import yaml

    nominal = result["nominal"]
    name = result["index"]
    say(
        f"\ntune {result['controller']}: nominal design over {result['members']} members: {name} p95 "
        f"{nominal['p95']:.4g}, diverged {nominal['diverged']}, peak |u| p95 {nominal['peak_u_p95']:.4g}"
    )
    if result["gains"] is None:
        say("tune: no trial met the limits (every member stable, peak |u| and |alpha| p95 within them)")
        c = result["closest"]
        gains = {k: float(f"{v:.4g}") for k, v in c["gains"].items()}
        say(
            f"tune: closest {gains}: {name} p95 {c['p95']:.4g}, diverged {c['diverged']}, peak |u| p95 "
            f"{c['peak_u_p95']:.4g}, peak |alpha| p95 {c['peak_alpha_p95']:.4g}"
        )
        return
    tuned = result["tuned"]
    say(
        f"tune {result['controller']}: best gains {result['gains']}: {name} p95 {tuned['p95']:.4g}, "
        f"peak |u| p95 {tuned['peak_u_p95']:.4g}, peak |alpha| p95 {tuned['peak_alpha_p95']:.4g}"
    )
    say("Paste into the scenario (replaces the controller's entry):\n")
    say(
        yaml.safe_dump(
            {"controllers": {result["controller"]: result["spec"]}}, sort_keys=False, default_flow_style=None
        )
    )
