"""The batch engine against the single-run engine, member by member.

Truth used here
---------------
* :func:`~egeso_smc_ros.core.simulation.simulate` of each member's own loop
  (``member_loop``: the disturbance scaled; ``member_sensor``: its encoder and delay), in the
  same mode: every record of every member must equal it to RTOL = 1e-12 of the record's scale
  (per column for x and z), the saturated samples and NaN patterns identically, the divergence
  time exactly. (The engine computes the same floating-point operations; on this machine the
  records are identical to the last bit.)
* :mod:`~egeso_smc_ros.core.metrics` on the single run's record (``SimulationResult.summary``):
  the batch's indices, computed while it runs without keeping the records, must equal them to
  RTOL of their size (the trapezoid sums are rounded in another order).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from egeso_smc_ros.core.batch import (
    BATCH_INDEX_NAMES,
    BatchResult,
    gain_batch,
    member_loop,
    member_sensor,
    plant_batch,
    simulate_batch,
)
from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.linear_loop import census, linear_loop
from egeso_smc_ros.core.metrics import settled
from egeso_smc_ros.core.plant import LinearPlant, QuanserFlexLinkConstants, Saturation, slfm_from_constants
from egeso_smc_ros.core.profiles import Pulse
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import ClosedLoop, SimulationResult, simulate

RTOL = 1e-12
CONTROLLERS = ("gesobc", "egesobc", "lesosmc", "proposed")
MODES = ("continuous", "sampled")
HORIZON = 1.2
TRANSIENT_END = 0.6
FIELDS = ("y", "r", "w", "d", "u", "u_unsaturated", "d_hat_rate", "sigma", "sigma_star")


def _scale(a: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    with np.errstate(invalid="ignore"):
        s = np.nanmax(np.abs(a), axis=axis, initial=0.0)
    return np.where(s > 0.0, s, 1.0) if axis is not None else (float(s) if s > 0.0 else 1.0)


def assert_same_record(b: SimulationResult, s: SimulationResult, rtol: float = RTOL) -> None:
    """Batch record ``b`` equals single-run record ``s``."""
    assert (b.mode, b.controller, b.n, b.diverged_at) == (s.mode, s.controller, s.n, s.diverged_at)
    np.testing.assert_array_equal(b.t, s.t)
    for f in ("x", "z"):
        B, S = getattr(b, f), getattr(s, f)
        assert B.shape == S.shape, f
        err = np.max(np.abs(B - S), axis=0, initial=0.0) / _scale(S, axis=0)
        assert np.all(err <= rtol), (f, err)
    for f in FIELDS:
        B, S = getattr(b, f), getattr(s, f)
        assert B.shape == S.shape, f
        np.testing.assert_array_equal(np.isnan(B), np.isnan(S), err_msg=f)
        with np.errstate(invalid="ignore"):
            err = np.nanmax(np.abs(B - S), initial=0.0)
        assert err <= rtol * _scale(S), (f, err)
    np.testing.assert_array_equal(b.saturated, s.saturated)


def assert_same_indices(batch: BatchResult, i: int, s: SimulationResult, transient_end: float | None) -> None:
    """Member i's indices (and settled) equal core.metrics on the single run's record."""
    got = batch.member(i)
    assert set(got) == set(BATCH_INDEX_NAMES)
    if s.diverged_at is None:
        want = s.summary(transient_end)
        want["peak_abs_alpha"] = want.pop("peak_abs_x2")
    else:  # integrals and peaks over the recorded samples; no step-response figures
        want = s.indices()
        want |= {
            "overshoot_percent": np.nan,
            "settling_time_s": np.nan,
            "peak_abs_u": float(np.max(np.abs(s.u))),
            "peak_abs_alpha": float(np.max(np.abs(s.x[:, 1]))),
        }
    want_settled = s.diverged_at is None and settled(s.t, s.y, s.r, transient_end)
    assert bool(batch.settled[i]) == want_settled, (i, batch.settled[i])
    for name in BATCH_INDEX_NAMES:
        if np.isnan(want[name]):
            assert np.isnan(got[name]), (name, got[name])
        else:
            assert abs(got[name] - want[name]) <= RTOL * max(abs(want[name]), 1e-300), (
                name,
                got[name],
                want[name],
            )


def _slfm_loop(key: str) -> ClosedLoop:
    """The SLFM scenario's loop with the disturbance pulse moved into the short horizon."""
    loop = load_scenario("slfm").build_loop(key)
    assert isinstance(loop.disturbance, Pulse)
    loop.disturbance = dataclasses.replace(loop.disturbance, start=0.8, stop=1.0)
    return loop


def _plants(rng: np.random.Generator, k: int) -> list[LinearPlant]:
    """k SLFM plants from perturbed physical constants (A and Bu change), the last two with a
    perturbed disturbance input Bf and output row C as well."""
    base = QuanserFlexLinkConstants()
    out = []
    for j in range(k):
        factors = {f: 1.0 + 0.1 * rng.uniform(-1, 1) for f in ("Beq", "Jeq", "Ks", "Jl", "Kt")}
        p = slfm_from_constants(
            dataclasses.replace(base, **{f: getattr(base, f) * v for f, v in factors.items()})
        )
        if j >= k - 2:
            p = dataclasses.replace(p, Bf=p.Bf * 1.2, C=[[1.0, 0.02 * (j - k + 2.5), 0.0, 0.0]])
        out.append(p)
    return out


def _single(loop: ClosedLoop, mode: str, scale: float, counts: int = 0, delay: int = 0) -> SimulationResult:
    sensor = member_sensor(counts, delay) if mode == "sampled" else None
    return simulate(member_loop(loop, scale), HORIZON, 1e-3, mode, sensor=sensor)


# --- each member equals its single run ------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("key", CONTROLLERS)
def test_members_equal_their_single_runs(key: str, mode: str) -> None:
    """One design on six perturbed plants: records and indices of each member."""
    rng = np.random.default_rng(CONTROLLERS.index(key) + 10 * MODES.index(mode))
    loops = plant_batch(_slfm_loop(key), _plants(rng, 6))
    scale = np.array([1.0, 0.0, 6000.0, 1.5, 1.0, 9000.0])  # large pulses saturate members 2 and 5
    kw: dict[str, list[int]] = {}
    if mode == "sampled":
        kw = {"counts_per_rev": [0, 4096, 4096, 1000, 0, 0], "delay_samples": [0, 0, 1, 2, 3, 0]}
    batch = simulate_batch(
        loops, HORIZON, 1e-3, mode, disturbance_scale=scale, transient_end=TRANSIENT_END,
        keep_trajectories=True, block=50, **kw,
    )  # fmt: skip
    assert batch.trajectories is not None and not batch.diverged.any()
    saturating = [bool(tr.saturated.any()) for tr in batch.trajectories]
    assert any(saturating) and not all(saturating)
    for i in range(len(loops)):
        counts = kw["counts_per_rev"][i] if kw else 0
        delay = kw["delay_samples"][i] if kw else 0
        single = _single(loops[i], mode, scale[i], counts, delay)
        assert_same_record(batch.trajectories[i], single)
        assert_same_indices(batch, i, single, TRANSIENT_END)


@pytest.mark.parametrize("mode", MODES)
def test_streaming_indices_equal_core_metrics_without_records(mode: str) -> None:
    """Without keep_trajectories (the O(N) path, default block) the indices are the same."""
    rng = np.random.default_rng(7)
    loops = plant_batch(_slfm_loop("proposed"), _plants(rng, 5))
    scale = rng.uniform(0.5, 60.0, 5)
    kw = (
        {"counts_per_rev": [4096, 0, 2048, 0, 4096], "delay_samples": [0, 1, 0, 2, 1]}
        if mode == "sampled"
        else {}
    )
    batch = simulate_batch(
        loops, HORIZON, 1e-3, mode, disturbance_scale=scale, transient_end=TRANSIENT_END, **kw
    )
    assert batch.trajectories is None
    np.testing.assert_array_equal(batch.t, simulate(loops[0], HORIZON, 1e-3, mode).t)
    for i in rng.choice(5, size=3, replace=False):
        counts = kw["counts_per_rev"][i] if kw else 0
        delay = kw["delay_samples"][i] if kw else 0
        assert_same_indices(batch, i, _single(loops[i], mode, scale[i], counts, delay), TRANSIENT_END)


@pytest.mark.parametrize("mode", MODES)
def test_a_diverging_member_is_frozen_and_the_others_go_on(mode: str) -> None:
    """A member with negative damping (A_33 + 60) and no saturation leaves the finite range; it
    stops at the single run's sample, its indices cover the samples recorded, the others are
    unaffected."""
    rng = np.random.default_rng(3)
    loop = _slfm_loop("gesobc")
    plants = _plants(rng, 4)
    plants[2] = dataclasses.replace(plants[2], A=plants[2].A + np.diag([0.0, 0.0, 60.0, 0.0]))
    loops = plant_batch(loop, plants)
    loops[2].controller = copy.copy(loops[2].controller)
    loops[2].controller.saturation = Saturation()
    horizon = 2.0
    batch = simulate_batch(
        loops, horizon, 1e-3, mode, transient_end=TRANSIENT_END, keep_trajectories=True, block=64
    )
    full = simulate_batch(loops, horizon, 1e-3, mode, transient_end=TRANSIENT_END)
    np.testing.assert_array_equal(batch.diverged, [False, False, True, False])
    np.testing.assert_array_equal(full.diverged, batch.diverged)
    np.testing.assert_array_equal(full.diverged_at[2], batch.diverged_at[2])
    assert batch.trajectories is not None
    for i in range(4):
        single = simulate(loops[i], horizon, 1e-3, mode)
        assert_same_record(batch.trajectories[i], single)
        assert_same_indices(batch, i, single, TRANSIENT_END)
        assert_same_indices(full, i, single, TRANSIENT_END)
    assert batch.diverged_at[2] == simulate(loops[2], horizon, 1e-3, mode).diverged_at
    assert np.isnan(batch.diverged_at[[0, 1, 3]]).all()
    # Wherever the blocks end (one before, at and after the diverging member's last sample),
    # the indices are the single runs'.
    recorded = len(batch.trajectories[2].t)
    singles = [simulate(lp, horizon, 1e-3, mode) for lp in loops]
    for block in (1, 2, 3, recorded - 1, recorded, recorded + 1):
        other = simulate_batch(loops, horizon, 1e-3, mode, transient_end=TRANSIENT_END, block=block)
        assert other.diverged_at[2] == batch.diverged_at[2]
        for i in range(4):
            assert_same_indices(other, i, singles[i], TRANSIENT_END)


def test_a_member_beyond_the_bound_at_the_start_records_nothing() -> None:
    loops = plant_batch(_slfm_loop("proposed"), _plants(np.random.default_rng(1), 3))
    loops[1].x0 = np.array([2e12, 0.0, 0.0, 0.0])
    for mode in MODES:
        batch = simulate_batch(loops, 0.3, 1e-3, mode, keep_trajectories=True)
        assert batch.trajectories is not None
        np.testing.assert_array_equal(batch.diverged, [False, True, False])
        assert batch.diverged_at[1] == 0.0 == simulate(loops[1], 0.3, 1e-3, mode).diverged_at
        assert len(batch.trajectories[1].t) == 0
        assert all(np.isnan(v) for v in batch.member(1).values())
        assert_same_record(batch.trajectories[0], simulate(loops[0], 0.3, 1e-3, mode))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("key", CONTROLLERS)
def test_a_batch_of_one_is_the_single_run(key: str, mode: str) -> None:
    loop = _slfm_loop(key)
    batch = simulate_batch([loop], HORIZON, 1e-3, mode, transient_end=TRANSIENT_END, keep_trajectories=True)
    single = simulate(loop, HORIZON, 1e-3, mode)
    assert batch.size == 1 and batch.trajectories is not None
    assert_same_record(batch.trajectories[0], single)
    assert_same_indices(batch, 0, single, TRANSIENT_END)


def test_plant_substeps_in_sampled_mode() -> None:
    loops = plant_batch(_slfm_loop("egesobc"), _plants(np.random.default_rng(5), 3))
    batch = simulate_batch(loops, 0.5, 1e-3, "sampled", plant_substeps=3, keep_trajectories=True)
    assert batch.trajectories is not None
    for i, lp in enumerate(loops):
        assert_same_record(batch.trajectories[i], simulate(lp, 0.5, 1e-3, "sampled", plant_substeps=3))


# --- N gain sets -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("key", "gains"),
    [
        ("proposed", [{"k_s": 30.0}, {"k_s": 20.0, "alpha": 3.0}, {"k_s": 45.0, "alpha": 8.0}, {"c_d": 0.5}]),
        ("lesosmc", [{"eta": 1.0}, {"eta": 3.0, "boundary_layer": 0.05}, {"k_s": 20.0, "eta": 0.5}]),
        ("lesosmc", [{"switching": "sign", "eta": 0.5}, {"switching": "sign", "eta": 2.0}]),
        ("egesobc", [{}, {"compensator": {"remainder": "damped", "damping": 0.3}}]),
    ],
)
@pytest.mark.parametrize("mode", MODES)
def test_gain_sets_on_one_plant(key: str, gains: list[dict[str, object]], mode: str) -> None:
    sc = load_scenario("slfm")
    loops = gain_batch(sc, key, gains)
    for lp in loops:
        lp.disturbance = dataclasses.replace(lp.disturbance, start=0.8, stop=1.0)  # type: ignore[arg-type]
    batch = simulate_batch(loops, HORIZON, 1e-3, mode, transient_end=TRANSIENT_END, keep_trajectories=True)
    assert batch.trajectories is not None
    for i, lp in enumerate(loops):
        single = simulate(lp, HORIZON, 1e-3, mode)
        assert_same_record(batch.trajectories[i], single)
        assert_same_indices(batch, i, single, TRANSIENT_END)


# --- other plants: internal disturbance terms ---------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("key", ["proposed", "egesobc"])
@pytest.mark.parametrize("name", ["example1", "example2"])
def test_plants_with_an_internal_disturbance(name: str, key: str, mode: str) -> None:
    """Example 1 (exp(x1), x-hat(0) from y(0)) and Example 2 (tanh(x3); EGESOBC with a
    compensator state), zero-order-held y, perturbed A and internal gain; the deflection index
    is NaN for plants without an ``alpha`` state."""
    sc = load_scenario(name)
    loop = sc.build_loop(key)
    rng = np.random.default_rng(11)
    plants = []
    for _ in range(3):
        A = sc.plant.A * (1.0 + 0.05 * rng.uniform(-1, 1, sc.plant.A.shape))
        internal = dataclasses.replace(sc.plant.internal, gain=1.0 + 0.1 * rng.uniform(-1, 1))
        plants.append(dataclasses.replace(sc.plant, A=A, internal=internal))
    loops = plant_batch(loop, plants)
    horizon = 1.5
    batch = simulate_batch(loops, horizon, sc.step, mode, keep_trajectories=True)
    assert batch.trajectories is not None
    assert np.isnan(batch.indices["peak_abs_alpha"]).all()
    for i, lp in enumerate(loops):
        single = simulate(lp, horizon, sc.step, mode)
        assert_same_record(batch.trajectories[i], single)
        for j, value in enumerate(single.indices().values()):
            got = batch.indices[list(single.indices())[j]][i]
            assert abs(got - value) <= RTOL * abs(value)


# --- arguments ---------------------------------------------------------------------------------


def test_bad_batches_are_refused() -> None:
    sc = load_scenario("slfm")
    loops = plant_batch(_slfm_loop("proposed"), _plants(np.random.default_rng(0), 2))
    with pytest.raises(ConfigurationError, match="sampled mode only"):
        simulate_batch(loops, 0.1, 1e-3, "continuous", counts_per_rev=[4096, 4096])
    with pytest.raises(ConfigurationError, match="one per member"):
        simulate_batch(loops, 0.1, 1e-3, "sampled", disturbance_scale=[1.0, 2.0, 3.0])
    with pytest.raises(ConfigurationError, match="whole numbers"):
        simulate_batch(loops, 0.1, 1e-3, "sampled", delay_samples=[0.5, 1])
    with pytest.raises(ConfigurationError, match="no members"):
        simulate_batch([], 0.1)
    with pytest.raises(ConfigurationError, match="mode"):
        simulate_batch(loops, 0.1, 1e-3, "exact")
    mixed = [loops[0], _slfm_loop("egesobc")]
    with pytest.raises(ConfigurationError, match="differ"):
        simulate_batch(mixed, 0.1)
    other = sc.build_loop("proposed")
    with pytest.raises(ConfigurationError, match="disturbance"):
        simulate_batch([loops[0], other], 0.1)  # the unmoved pulse: another profile


def test_the_callers_loops_are_not_started() -> None:
    """The batch starts copies of the controllers: the caller's sigma(0) is not touched."""
    loop = _slfm_loop("proposed")
    loop.x0 = np.array([0.1, 0.0, 0.0, 0.0])
    before = loop.controller.sigma0  # type: ignore[attr-defined]
    simulate_batch([loop], 0.05, 1e-3)
    assert loop.controller.sigma0 == before  # type: ignore[attr-defined]


def test_a_limit_cycle_member_is_not_settled() -> None:
    """Member 103 of ``slfm_robustness`` under the paper's design: its linear loop is unstable
    and the saturation holds it in a ±10 V limit cycle. Its error happens to be inside the 2 %
    band at the last sample before transient_end, so the old "settled" (a finite settling time
    of the step) counted it; the band throughout the last quarter of the window does not.
    Member 0 (linearly stable) settles by either reading."""
    sc = load_scenario("slfm_robustness")
    u = sc.uncertainty
    assert u is not None
    draws = u.draws(0, 104)
    draws = [draws[0], draws[103]]
    loop = sc.build_loop("proposed")
    batch = simulate_batch(
        plant_batch(loop, [u.plant(d) for d in draws]), sc.horizon, sc.step,
        transient_end=sc.transient_end, keep_trajectories=True,
    )  # fmt: skip
    assert batch.trajectories is not None and not batch.diverged.any()
    arr = u.arrays(draws)
    _, linear = census(linear_loop(loop), arr.A, arr.Bu, arr.C)
    assert list(linear) == [True, False]
    cycle = batch.trajectories[1]
    late = (cycle.t > 8.0) & (cycle.t < sc.transient_end)
    assert np.abs(cycle.e[late]).max() > 0.3  # 30 times the band: a limit cycle
    assert np.mean(np.abs(cycle.u[late]) >= 10.0 - 1e-9) > 0.5  # at the DAC limit most of the time
    k = int(np.searchsorted(cycle.t, sc.transient_end)) - 1
    assert abs(cycle.e[k]) <= 0.02 * 0.523  # in the band at the window's last sample ...
    assert np.isfinite(batch.indices["settling_time_s"][1])  # ... so the old reading said settled
    assert list(batch.settled) == [True, False]
    for i, run in enumerate(batch.trajectories):
        assert settled(run.t, run.y, run.r, sc.transient_end) == batch.settled[i]
