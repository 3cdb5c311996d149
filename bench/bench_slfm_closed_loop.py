"""Benchmark: the SLFM closed loop with our core against python-control, at equal accuracy.

What is measured
----------------
One trajectory of the single-link flexible manipulator scenario (``config/scenarios/slfm.yaml``:
14 s horizon, 1 ms step, one controller, default ``proposed``) is computed

- by our core with the default engine, ``simulate(loop, 14.0, 0.001, mode="continuous")``,
  which is ``engine="affine"`` for every shipped controller: classical RK4 of the stacked state
  X = [x, z, zeta] taken as one matrix-vector product per step plus scalar stage evaluations of
  the saturation / switching / internal disturbance (``egeso_smc_ros/core/affine_rk4.py``);
- by our core with ``engine="generic"``: the same classical RK4, the controller evaluated at
  every stage through plant, observer and controller objects (the reference implementation);
- by python-control, ``control.input_output_response`` on a ``control.nlsys`` whose update
  function is the *same* derivative as the generic loop, built from the *same* plant, observer
  and controller objects (no inputs, output y), evaluated on the same 1 ms grid
  (``t_eval = T``) with ``scipy.integrate.solve_ivp`` (RK45);
- and, as an extra row that is not gated, by our ``sampled`` mode (plant RK4 with the input
  held, observer and controller stepped exactly at the 1 ms sample instants, as the ROS nodes do).

Only the call that produces the trajectory is timed (``simulate`` including its recording, and
``input_output_response`` including its output evaluation); building the scenario, the loop and
the ``nlsys`` is not. Each timing is the best of N repetitions (gc disabled during a call, as
``timeit`` does), all runs interleaved so that drift of the machine hits all of them.

Why equal accuracy
------------------
A wall-time ratio means nothing unless both sides deliver the same answer. The answer here is
the IAE index, the trapezoid integral of |y - r| on the 1 ms grid. The reference is our RK4 at
a step 8 times smaller (0.125 ms, default engine), sampled on the same 1 ms grid, and
cross-checked against a tight-tolerance DOP853 ``solve_ivp`` run of the generic derivative.
|IAE - IAE_ref| <= 1e-4 is required of each gated row (both our engines and python-control).
python-control's ``solve_ivp`` tolerances are chosen as the loosest of a short ladder (starting
below SciPy's defaults) that meets that bound, and the choice is printed. The script exits with
status 1 when any accuracy condition fails, so that no ratio is read from an unequal comparison.

Run ``.venv/bin/python bench/bench_slfm_closed_loop.py`` (``--quick``: one repetition;
``--controller KEY``: another controller of the scenario; ``--profile``: cProfile hotspots of
``simulate`` with the default engine).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import pstats
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy
from scipy.integrate import solve_ivp, trapezoid

from egeso_smc_ros.core.affine_rk4 import affine_engine_problem
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, continuous_closed_loop, simulate

SCENARIO = "slfm"
IAE_TOLERANCE = 1e-4
#: The reference runs our RK4 at step / REFERENCE_REFINEMENT (0.125 ms for the 1 ms scenario).
REFERENCE_REFINEMENT = 8
#: The reference and the tight DOP853 cross-check must agree far better than IAE_TOLERANCE.
REFERENCE_AGREEMENT = 1e-6
CROSS_CHECK_KWARGS: dict[str, Any] = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-12}
#: solve_ivp settings tried for python-control, loosest first (the second is SciPy's default).
TOLERANCE_LADDER: tuple[dict[str, Any], ...] = (
    {"method": "RK45", "rtol": 1e-2, "atol": 1e-4},
    {"method": "RK45", "rtol": 1e-3, "atol": 1e-6},
    {"method": "RK45", "rtol": 1e-4, "atol": 1e-7},
    {"method": "RK45", "rtol": 1e-6, "atol": 1e-9},
    {"method": "RK45", "rtol": 1e-8, "atol": 1e-10},
)

RHS = Callable[[float, np.ndarray], np.ndarray]


def closed_loop_rhs(loop: ClosedLoop) -> tuple[RHS, np.ndarray]:
    """The continuous-mode derivative of ``simulate`` and the initial stacked state X(0).

    It is the generic engine's own derivative (``continuous_closed_loop``), on the loop's
    plant, observer and controller objects; it resets the controller (latches sigma(0)).
    """
    evaluate, X0 = continuous_closed_loop(loop)

    def rhs(t: float, X: np.ndarray) -> np.ndarray:
        return evaluate(t, X)[0]

    return rhs, X0


def python_control_system(loop: ClosedLoop) -> tuple[control.NonlinearIOSystem, np.ndarray]:
    """``control.nlsys`` of the closed loop: no inputs, output y = C x, same derivative."""
    rhs, X0 = closed_loop_rhs(loop)
    n = loop.plant.n
    C = loop.plant.C[0]

    def updfcn(t: float, X: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        return rhs(t, X)

    def outfcn(t: float, X: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> float:
        return float(C @ X[:n])

    system = control.nlsys(updfcn, outfcn, inputs=0, outputs=["y"], states=len(X0), name="slfm_loop")
    return system, X0


def _pc_response(
    system: control.NonlinearIOSystem, X0: np.ndarray, T: np.ndarray, kwargs: dict[str, Any]
) -> np.ndarray:
    resp = control.input_output_response(system, timepts=T, initial_state=X0, solve_ivp_kwargs=dict(kwargs))
    return np.asarray(resp.outputs, dtype=float).reshape(-1)


def iae(T: np.ndarray, y: np.ndarray, r: np.ndarray) -> float:
    """IAE = trapezoid integral of |y - r| on T (the rule of ``metrics.performance_indices``)."""
    return float(trapezoid(np.abs(y - r), T))


def best_time(fn: Callable[[], object]) -> float:
    """Wall time of one call of ``fn`` with the garbage collector off (as ``timeit`` does)."""
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        start = time.perf_counter()
        fn()
        return time.perf_counter() - start
    finally:
        if gc_was_enabled:
            gc.enable()


def count_law_evaluations(loop: ClosedLoop, fn: Callable[[], object]) -> int:
    """Calls of ``controller.output`` during one (untimed) call of ``fn``: one per RHS evaluation.

    Wrapping ``output`` on the instance makes ``engine="auto"`` fall back to the generic loop, so
    this counts only runs that evaluate the controller object (generic, python-control, sampled).
    """
    controller = loop.controller
    bound = controller.output
    calls = 0

    def counting(*args: Any, **kwargs: Any) -> Any:
        nonlocal calls
        calls += 1
        return bound(*args, **kwargs)

    controller.output = counting  # type: ignore[method-assign]
    try:
        fn()
    finally:
        del controller.output
    return calls


@dataclass
class Row:
    label: str
    times: list[float]
    law_evals: int
    iae: float
    max_dy: float
    gated: bool
    ok: bool

    @property
    def best(self) -> float:
        return min(self.times)


def fmt_kwargs(kwargs: dict[str, Any]) -> str:
    return " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in kwargs.items())


def profile_simulate(loop: ClosedLoop, horizon: float, step: float, top: int = 15) -> str:
    """cProfile of one continuous ``simulate`` run (default engine), sorted by own time."""
    profiler = cProfile.Profile()
    profiler.enable()
    simulate(loop, horizon, step, mode="continuous")
    profiler.disable()
    buf = io.StringIO()
    pstats.Stats(profiler, stream=buf).strip_dirs().sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one repetition instead of --repeats")
    parser.add_argument("--repeats", type=int, default=5, help="timed repetitions, best taken (default 5)")
    parser.add_argument("--controller", default="proposed", help="controller key of slfm.yaml")
    parser.add_argument("--profile", action="store_true", help="also print cProfile hotspots of simulate()")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)

    sc = load_scenario(SCENARIO)
    loop = sc.build_loop(args.controller)
    horizon, step = sc.horizon, sc.step
    steps = round(horizon / step)
    T = np.arange(0.0, horizon + 0.5 * step, step)
    if len(T) != steps + 1:
        raise RuntimeError(f"time grid has {len(T)} points, expected {steps + 1}")
    r = np.array([loop.setpoint(float(t)) for t in T])

    print(
        f"SLFM closed loop, controller {args.controller!r} ({sc.label(args.controller)}): "
        f"horizon {horizon:g} s, step {step * 1e3:g} ms = {steps} steps, best of {repeats}"
    )
    print(
        f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"python-control {control.__version__}"
    )

    # Reference: our RK4 (default engine) at a much smaller step, sampled on the 1 ms grid.
    ref_step = step / REFERENCE_REFINEMENT
    ref = simulate(loop, horizon, ref_step, mode="continuous")
    if ref.diverged_at is not None or len(ref.t) != steps * REFERENCE_REFINEMENT + 1:
        print(f"FAIL: the reference run diverged at t = {ref.diverged_at}", file=sys.stderr)
        return 1
    y_ref = ref.y[::REFERENCE_REFINEMENT]
    iae_ref = iae(T, y_ref, r)
    rhs, X0 = closed_loop_rhs(loop)
    cross = solve_ivp(rhs, (0.0, horizon), X0, t_eval=T, **CROSS_CHECK_KWARGS)
    iae_cross = iae(T, cross.y[0], r) if cross.success else float("nan")
    ref_ok = bool(abs(iae_cross - iae_ref) <= REFERENCE_AGREEMENT)
    print(
        f"reference: our RK4 at {ref_step * 1e3:g} ms, IAE on the 1 ms grid = {iae_ref:.10f}; "
        f"cross-check solve_ivp {fmt_kwargs(CROSS_CHECK_KWARGS)}: |dIAE| = {abs(iae_cross - iae_ref):.1e} "
        f"({'ok' if ref_ok else 'FAIL'}, <= {REFERENCE_AGREEMENT:g})"
    )

    # python-control: the loosest tolerances of the ladder that meet the accuracy bound.
    system, X0_pc = python_control_system(loop)
    chosen: dict[str, Any] | None = None
    print(f"python-control tolerance search (loosest with |IAE - IAE_ref| <= {IAE_TOLERANCE:g}):")
    for kwargs in TOLERANCE_LADDER:
        y_try = _pc_response(system, X0_pc, T, kwargs)
        err = abs(iae(T, y_try, r) - iae_ref)
        passed = err <= IAE_TOLERANCE
        print(f"  {fmt_kwargs(kwargs):<36} |dIAE| = {err:.2e}  {'ok -> chosen' if passed else 'too loose'}")
        if passed:
            chosen = kwargs
            break
    if chosen is None:
        print("FAIL: no tolerance of the ladder meets the accuracy bound for python-control", file=sys.stderr)
        return 1

    def ours() -> object:
        return simulate(loop, horizon, step, mode="continuous")

    def ours_generic() -> object:
        return simulate(loop, horizon, step, mode="continuous", engine="generic")

    def ours_sampled() -> object:
        return simulate(loop, horizon, step, mode="sampled")

    def theirs() -> object:
        # Reset as simulate() does, so both start from the same latched sigma(0).
        x0, z0 = loop.initial_states()
        loop.controller.reset(0.0, loop.observer.estimate(z0, loop.plant.output(x0)), loop.setpoint(0.0))
        return _pc_response(system, X0_pc, T, chosen)

    default_engine = "affine" if affine_engine_problem(loop) is None else "generic"
    print(f"our default engine for this controller: {default_engine}")

    # Timed repetitions, interleaved.
    runs: dict[str, Callable[[], object]] = {
        "affine": ours,
        "generic": ours_generic,
        "pc": theirs,
        "sampled": ours_sampled,
    }
    timings: dict[str, list[float]] = {key: [] for key in runs}
    for _ in range(repeats):
        for key, fn in runs.items():
            timings[key].append(best_time(fn))

    # Accuracy and evaluation counts (untimed runs).
    res = simulate(loop, horizon, step, mode="continuous")
    res_generic = simulate(loop, horizon, step, mode="continuous", engine="generic")
    res_sampled = simulate(loop, horizon, step, mode="sampled")
    y_pc = _pc_response(system, X0_pc, T, chosen)
    iae_ours = res.indices()["IAE"]
    iae_generic = res_generic.indices()["IAE"]
    iae_pc = iae(T, y_pc, r)
    iae_sampled = res_sampled.indices()["IAE"]
    # The affine engine evaluates the same four RK4 stages per step (plus the last sample), in
    # scalar form, without calling controller.output.
    stage_evals = 4 * steps + 1 if default_engine == "affine" else count_law_evaluations(loop, ours)
    rows = [
        Row(
            f"ours, default ({default_engine}) RK4",
            timings["affine"],
            stage_evals,
            iae_ours,
            float(np.max(np.abs(res.y - y_ref))),
            True,
            abs(iae_ours - iae_ref) <= IAE_TOLERANCE and res.diverged_at is None,
        ),
        Row(
            "ours, generic RK4",
            timings["generic"],
            count_law_evaluations(loop, ours_generic),
            iae_generic,
            float(np.max(np.abs(res_generic.y - y_ref))),
            True,
            abs(iae_generic - iae_ref) <= IAE_TOLERANCE and res_generic.diverged_at is None,
        ),
        Row(
            f"python-control ({chosen['method']}, rtol={chosen['rtol']:g})",
            timings["pc"],
            count_law_evaluations(loop, theirs),
            iae_pc,
            float(np.max(np.abs(y_pc - y_ref))),
            True,
            abs(iae_pc - iae_ref) <= IAE_TOLERANCE,
        ),
        Row(
            "ours, sampled (extra, not gated)",
            timings["sampled"],
            count_law_evaluations(loop, ours_sampled),
            iae_sampled,
            float(np.max(np.abs(res_sampled.y - y_ref))),
            False,
            res_sampled.diverged_at is None,
        ),
    ]

    header = (
        f"{'run':<36} {'best [s]':>9} {'median [s]':>10} {'steps/s':>9} {'law evals':>9} "
        f"{'IAE':>12} {'|IAE-ref|':>9} {'max|y-yref|':>11}  ok"
    )
    print()
    print(header)
    print("-" * len(header))
    for row in rows:
        flag = ("yes" if row.ok else "NO") if row.gated else "-"
        print(
            f"{row.label:<36} {row.best:>9.4f} {statistics.median(row.times):>10.4f} "
            f"{steps / row.best:>9.0f} {row.law_evals:>9d} {row.iae:>12.8f} "
            f"{abs(row.iae - iae_ref):>9.1e} {row.max_dy:>11.1e}  {flag}"
        )
    print("-" * len(header))
    print(
        "steps/s = 1 ms grid steps per second of wall time (python-control: its output grid, its own "
        "steps are adaptive);\nlaw evals = controller evaluations, one per right-hand-side evaluation "
        "(affine: the same RK4 stages, evaluated in scalar form)."
    )
    same = float(np.max(np.abs(res.y - res_generic.y)))
    print(f"max |y_default - y_generic| = {same:.1e} (the same RK4; round-off only)")

    accurate = ref_ok and all(row.ok for row in rows if row.gated)
    best_default, best_generic, best_pc = rows[0].best, rows[1].best, rows[2].best
    ratio = best_pc / best_default
    print()
    print(f"steps/s ours (default engine): {steps / best_default:.0f}, generic: {steps / best_generic:.0f}")
    print(
        f"wall time ours (default): {best_default:.4f} s, ours (generic): {best_generic:.4f} s, "
        f"python-control: {best_pc:.4f} s"
    )
    speedup = best_generic / best_default
    print(f"ratio generic / default         = {speedup:.3f}  (speed-up of the default engine)")
    print(f"ratio python-control / generic  = {best_pc / best_generic:.3f}")
    verdict = f"ours is {ratio:.2f}x faster" if ratio >= 1.0 else f"ours is {1.0 / ratio:.2f}x slower"
    print(f"ratio python-control / default  = {ratio:.3f}  (>1 means ours is faster; {verdict})")
    if not accurate:
        print(
            f"FAIL: accuracy condition not met (|IAE - IAE_ref| <= {IAE_TOLERANCE:g} for every gated "
            "row, reference cross-check); the ratios above are not a like-for-like comparison",
            file=sys.stderr,
        )
        return 1
    target = "MET" if ratio >= 1.0 else "NOT MET"
    print(f"target 'at least as fast as python-control for a single trajectory': {target}")

    if args.profile:
        print()
        print("cProfile of one continuous simulate() run, default engine (sorted by own time):")
        print(profile_simulate(loop, horizon, step))
    return 0


if __name__ == "__main__":
    sys.exit(main())
