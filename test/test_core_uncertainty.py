"""The ``uncertainty:`` of a robustness sweep: draws, perturbed plants, bad input.

Truth used here
---------------
* Reproducibility: member i is a function of (seed, i) only, so drawing it alone, inside any
  chunk, in another order or in another Python process gives the same numbers.
* Distributions: the draws of ``uniform_pct``, ``uniform`` and ``normal`` pass a
  Kolmogorov-Smirnov test against the stated law (scipy.stats) and stay inside the stated
  bounds; ``values`` yields only the listed values, each about equally often; ``grid`` is the
  full Cartesian product (``itertools.product``), each point ``samples`` times.
* Perturbed SLFM: eq. 40-41 written out here as the two equations of motion with the motor
  torque T_l = eta_g Kg eta_m Kt (V - Kg Km theta') / Rm, linearised by evaluating them at unit
  states and a unit voltage (they are linear), independently of ``slfm_from_constants``; on
  the eq. 42 preset, a constant's effect is its physical ratio (a stiffness x 1.1 scales a32 and
  a42 by 1.1, a resistance x 2 halves b3).
* Zero perturbation returns the nominal matrices bit for bit.
* Every bad input raises one ConfigurationError line that names the field.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.plant import QuanserFlexLinkConstants, preset, slfm_from_constants
from egeso_smc_ros.core.scenario import load_scenario, parse_scenario
from egeso_smc_ros.core.uncertainty import Uncertainty, parse_uncertainty

ROOT = Path(__file__).resolve().parents[1]
K0 = QuanserFlexLinkConstants()


def parse(spec: dict, plant: str = "slfm_quanser", step: float = 1e-3, horizon: float = 14.0) -> Uncertainty:
    return parse_uncertainty(spec, preset(plant), step, horizon)


def one_line_error(spec: dict, plant: str = "slfm_quanser") -> str:
    with pytest.raises(ConfigurationError) as info:
        parse(spec, plant)
    message = str(info.value)
    assert "\n" not in message
    return message


# --- reproducibility --------------------------------------------------------------------------

MIXED = {
    "samples": 40,
    "seed": 7,
    "constants": {
        "Ks": {"uniform_pct": 20},
        "Rm": {"normal": {"sd_pct": 5}},
        "eta_g": {"values": [0.85, 0.9]},
    },
    "matrices": {"A[2,1]": {"uniform_pct": 10}},
    "delay_samples": {"values": [0, 1, 2]},
    "disturbance_scale": {"uniform": [0.5, 1.5]},
}


def test_same_seed_same_draws_other_seed_other_draws() -> None:
    a, b = parse(MIXED).draws(), parse(MIXED).draws()
    assert [d.row() for d in a] == [d.row() for d in b]
    other = parse({**MIXED, "seed": 8}).draws()
    assert all(x.row()["constants.Ks"] != y.row()["constants.Ks"] for x, y in zip(a, other, strict=True))


def test_a_member_is_the_same_alone_in_any_chunk_and_in_any_order() -> None:
    u = parse(MIXED)
    whole = [d.row() for d in u.draws()]
    for start, stop in ((0, 7), (7, 23), (23, 40), (13, 14)):
        assert [d.row() for d in u.draws(start, stop)] == whole[start:stop]
    order = np.random.default_rng(1).permutation(u.n_members)
    assert [u.draw(int(i)).row() for i in order] == [whole[i] for i in order]
    np.testing.assert_array_equal(u.arrays(u.draws(10, 20)).A, u.arrays(u.draws()).A[10:20])


def test_a_member_is_the_same_in_another_process() -> None:
    """What a cluster worker draws: a fresh interpreter (own hash seed) gives the same member."""
    code = (
        "import json, yaml, sys; from egeso_smc_ros.core.plant import preset;"
        "from egeso_smc_ros.core.uncertainty import parse_uncertainty;"
        "u = parse_uncertainty(yaml.safe_load(sys.argv[1]), preset('slfm_quanser'), 1e-3, 14.0);"
        "print(json.dumps([u.draw(i).row() for i in (3, 31)]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, yaml.safe_dump(MIXED)],
        check=True,
        capture_output=True,
        text=True,
        env={"PYTHONHASHSEED": "12345", "PATH": "/usr/bin:/bin"},
        cwd=ROOT,
    )
    u = parse(MIXED)
    assert yaml.safe_load(out.stdout) == [u.draw(3).row(), u.draw(31).row()]


def test_adding_a_parameter_leaves_the_other_draws_unchanged() -> None:
    u1 = parse({"samples": 30, "constants": {"Ks": {"uniform_pct": 20}}})
    u2 = parse({"samples": 30, "constants": {"Jl": {"uniform_pct": 5}, "Ks": {"uniform_pct": 20}}})
    assert [d.constants["Ks"] for d in u1.draws()] == [d.constants["Ks"] for d in u2.draws()]


# --- distribution properties ------------------------------------------------------------------


def test_uniform_pct_within_bounds_and_uniform() -> None:
    u = parse({"samples": 2000, "constants": {"Ks": {"uniform_pct": 20}}})
    ks = np.array([d.constants["Ks"] for d in u.draws()])
    lo, hi = 0.8 * K0.Ks, 1.2 * K0.Ks
    assert ks.min() >= lo and ks.max() <= hi
    assert ks.min() < lo + 0.01 * (hi - lo) and ks.max() > hi - 0.01 * (hi - lo)
    assert stats.kstest(ks, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-3


def test_absolute_uniform_and_normal_follow_their_laws() -> None:
    u = parse(
        {
            "samples": 2000,
            "disturbance_scale": {"uniform": [0.5, 1.5]},
            "constants": {"Rm": {"normal": {"sd_pct": 5}}, "Jl": {"normal": {"sd": 1e-4}}},
        }
    )
    draws = u.draws()
    scale = np.array([d.disturbance_scale for d in draws])
    assert scale.min() >= 0.5 and scale.max() < 1.5
    assert stats.kstest(scale, stats.uniform(0.5, 1.0).cdf).pvalue > 1e-3
    rm = np.array([d.constants["Rm"] for d in draws])
    assert stats.kstest(rm, stats.norm(K0.Rm, 0.05 * K0.Rm).cdf).pvalue > 1e-3
    jl = np.array([d.constants["Jl"] for d in draws])
    assert stats.kstest(jl, stats.norm(K0.Jl, 1e-4).cdf).pvalue > 1e-3
    # independent parameters: no correlation between the streams
    assert abs(np.corrcoef(rm, jl)[0, 1]) < 0.1


def test_values_gives_only_the_listed_values_about_equally_often() -> None:
    u = parse(
        {
            "samples": 3000,
            "constants": {"eta_g": {"values": [0.85, 0.9]}},
            "encoder_counts": {"values": [1024, 4096]},
        }
    )
    draws = u.draws()
    eta = [d.constants["eta_g"] for d in draws]
    counts = [d.encoder_counts for d in draws]
    assert set(eta) == {0.85, 0.9} and set(counts) == {1024, 4096}
    assert all(isinstance(c, int) for c in counts)
    assert stats.binomtest(eta.count(0.85), len(eta), 0.5).pvalue > 1e-3


def test_grid_is_the_full_cartesian_product_each_point_samples_times() -> None:
    spec = {
        "samples": 3,
        "constants": {"Kt": {"grid": {"pct": [-20, 0, 20]}}, "Ks": {"uniform_pct": 10}},
        "delay_samples": {"grid": [0, 2]},
        "sample_time": {"grid": [0.001, 0.002]},
    }
    u = parse(spec)
    assert u.grid_points == 12 and u.n_members == 36
    draws = u.draws()
    points = [(d.constants["Kt"], d.delay_samples, d.sample_time) for d in draws]
    want = list(itertools.product([0.8 * K0.Kt, K0.Kt, 1.2 * K0.Kt], [0, 2], [0.001, 0.002]))
    assert sorted(set(points)) == sorted(want)
    assert all(points.count(p) == 3 for p in want)
    assert [d.grid_point for d in draws] == [i // 3 for i in range(36)]
    # the random parameter is drawn afresh within a grid point
    assert len({d.constants["Ks"] for d in draws[:3]}) == 3
    groups = u.sample_time_groups(draws)
    assert set(groups) == {0.001, 0.002} and sum(map(len, groups.values())) == 36


def test_a_grid_alone_needs_no_samples_and_a_number_is_fixed() -> None:
    u = parse({"delay_samples": {"grid": [0, 1, 2]}, "disturbance_scale": 2.0, "constants": {"Jl": 0.004}})
    assert u.samples == 1 and u.n_members == 3
    assert [d.delay_samples for d in u.draws()] == [0, 1, 2]
    assert {d.disturbance_scale for d in u.draws()} == {2.0}
    assert {d.constants["Jl"] for d in u.draws()} == {0.004}


def test_unset_parameters_keep_their_nominal_values() -> None:
    d = parse({"samples": 2, "constants": {"Ks": {"uniform_pct": 5}}}, step=2e-3).draw(1)
    assert (d.sample_time, d.delay_samples, d.encoder_counts, d.disturbance_scale) == (2e-3, 0, 0, 1.0)
    assert {k: v for k, v in d.constants.items() if k != "Ks"} == {
        k: getattr(K0, k) for k in d.constants if k != "Ks"
    }
    assert list(d.row()) == ["member", "grid_point", "constants.Ks"]


def test_sensor_of_a_member() -> None:
    d = parse({"encoder_counts": {"grid": [1024]}, "delay_samples": {"grid": [2]}}).draw(0)
    sensor = d.sensor()
    assert (sensor.counts_per_rev, sensor.delay_samples) == (1024, 2)
    assert sensor.quantize(0.01) == pytest.approx(round(0.01 / (2 * np.pi / 1024)) * 2 * np.pi / 1024)


# --- perturbed plants ---------------------------------------------------------------------------


def eq40_41(k: QuanserFlexLinkConstants, x: np.ndarray, v: float) -> np.ndarray:
    """x' of eq. 40-41 with the SRV02 motor torque, straight from the equations of motion."""
    theta_dot, alpha, alpha_dot = x[2], x[1], x[3]
    torque = k.eta_g * k.Kg * k.eta_m * k.Kt * (v - k.Kg * k.Km * theta_dot) / k.Rm
    theta_ddot = torque / k.Jeq - k.Beq * theta_dot / k.Jeq + k.Ks * alpha / k.Jeq
    alpha_ddot = -k.Ks * (1 / k.Jeq + 1 / k.Jl) * alpha + k.Beq * theta_dot / k.Jeq - torque / k.Jeq
    return np.array([theta_dot, alpha_dot, theta_ddot, alpha_ddot])


def test_perturbed_slfm_is_eq40_41_at_the_drawn_constants() -> None:
    spec = {
        "samples": 20,
        "constants": {
            name: {"uniform_pct": 15} for name in ("Ks", "Jl", "Jeq", "Rm", "Kt", "Km", "Kg", "Beq")
        },
    }
    spec["constants"]["eta_m"] = {"uniform_pct": 30}
    u = parse(spec)
    for d in u.draws():
        k = QuanserFlexLinkConstants(**d.constants)
        plant = u.plant(d)
        A = np.column_stack([eq40_41(k, e, 0.0) for e in np.eye(4)])
        np.testing.assert_allclose(plant.A, A, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(plant.Bu[:, 0], eq40_41(k, np.zeros(4), 1.0), rtol=1e-12)
        np.testing.assert_array_equal(plant.A, slfm_from_constants(k).A)
        np.testing.assert_array_equal(plant.Bf, u.nominal_plant.Bf)
        np.testing.assert_array_equal(plant.C, u.nominal_plant.C)


def test_on_the_eq42_preset_a_constant_acts_by_its_physical_ratio() -> None:
    nominal = preset("slfm")
    u = parse({"constants": {"Ks": 1.1 * K0.Ks, "Rm": 2 * K0.Rm}}, plant="slfm")
    plant = u.plant(u.draw(0))
    np.testing.assert_allclose(plant.A[2, 1], 1.1 * nominal.A[2, 1], rtol=1e-13)
    np.testing.assert_allclose(plant.A[3, 1], 1.1 * nominal.A[3, 1], rtol=1e-13)
    np.testing.assert_allclose(plant.Bu[2:, 0], nominal.Bu[2:, 0] / 2, rtol=1e-13)
    # damping Beq + (eta_g Kg eta_m Kt / Rm) Kg Km: its motor part halves with Rm doubled
    motor = K0.eta_g * K0.Kg * K0.eta_m * K0.Kt / K0.Rm * K0.Kg * K0.Km
    ratio = (K0.Beq + motor / 2) / (K0.Beq + motor)
    np.testing.assert_allclose(plant.A[2, 2], ratio * nominal.A[2, 2], rtol=1e-13)
    np.testing.assert_allclose(plant.A[3, 2], -plant.A[2, 2], rtol=1e-13)
    assert plant.name == "slfm" and plant.state_names == nominal.state_names


@pytest.mark.parametrize("name", ["slfm", "slfm_quanser", "example2"])
def test_zero_perturbation_is_the_nominal_plant(name: str) -> None:
    nominal = preset(name)
    spec: dict = {
        "samples": 5,
        "matrices": {"A[0,1]" if name == "example2" else "A[2,1]": {"uniform_pct": 0}},
    }
    if name != "example2":
        spec["constants"] = {"Ks": {"uniform_pct": 0}, "Rm": {"grid": {"pct": [0]}}, "Kt": K0.Kt}
    u = parse(spec, plant=name)
    for d in u.draws():
        plant = u.plant(d)
        for m in ("A", "Bu", "Bf", "C"):
            np.testing.assert_array_equal(getattr(plant, m), getattr(nominal, m))


def test_matrix_entries_of_any_plant() -> None:
    nominal = preset("example2")
    u = parse(
        {
            "samples": 200,
            "matrices": {"A[0, 1]": {"uniform_pct": 10}, "Bu[0]": {"values": [1.5, 2.5]}, "C[2]": 0.5},
        },
        plant="example2",
    )
    for d in u.draws():
        plant = u.plant(d)
        assert set(d.matrices) == {"A[0,1]", "Bu[0,0]", "C[0,2]"}
        a01 = plant.A[0, 1]
        assert 1.1 * nominal.A[0, 1] <= a01 <= 0.9 * nominal.A[0, 1]  # nominal -1.5
        assert plant.Bu[0, 0] in (1.5, 2.5) and plant.C[0, 2] == 0.5
        mask = np.ones_like(plant.A, dtype=bool)
        mask[0, 1] = False
        np.testing.assert_array_equal(plant.A[mask], nominal.A[mask])
        assert plant.internal == nominal.internal


def test_matrix_pct_on_top_of_constants_scales_the_perturbed_entry() -> None:
    u = parse({"constants": {"Ks": 1.2 * K0.Ks}, "matrices": {"A[2,1]": {"grid": {"pct": [10]}}}})
    plant = u.plant(u.draw(0))
    k = QuanserFlexLinkConstants(Ks=1.2 * K0.Ks)
    np.testing.assert_allclose(plant.A[2, 1], 1.1 * k.Ks / k.Jeq, rtol=1e-13)
    np.testing.assert_allclose(plant.A[3, 1], -k.Ks * (1 / k.Jeq + 1 / k.Jl), rtol=1e-13)


def test_a_destabilising_draw_is_a_result_not_an_error() -> None:
    u = parse({"matrices": {"A[0,0]": {"values": [50.0]}}, "samples": 3}, plant="example1")
    plant = u.plant(u.draw(2))
    assert np.max(np.linalg.eigvals(plant.A).real) > 10


def test_arrays_stack_the_members() -> None:
    u = parse(MIXED)
    draws = u.draws(5, 12)
    arr = u.arrays(draws)
    assert arr.A.shape == (7, 4, 4) and arr.Bu.shape == (7, 4) and arr.C.shape == (7, 4)
    np.testing.assert_array_equal(arr.members, np.arange(5, 12))
    np.testing.assert_array_equal(arr.A[3], u.plant(draws[3]).A)
    np.testing.assert_array_equal(arr.delay_samples, [d.delay_samples for d in draws])
    assert arr.delay_samples.dtype.kind == "i"


# --- the scenario ---------------------------------------------------------------------------


def test_slfm_robustness_scenario() -> None:
    sc = load_scenario("slfm_robustness")
    nominal = load_scenario("slfm")
    assert list(sc.controllers) == ["gesobc", "egesobc", "lesosmc", "proposed", "proposed_robust"]
    assert all(sc.controllers[k] == nominal.controllers[k] for k in sc.controllers)
    u = sc.uncertainty
    assert u is not None and u.n_members == 1000 and u.spec["samples"] == 1000
    assert set(u.spec["constants"]) == {"Ks", "Rm", "Kt", "Km"}
    np.testing.assert_array_equal(sc.plant.A, nominal.plant.A)
    assert sc.build_loop("proposed").plant is sc.plant  # the design is on the nominal plant
    assert "designed once on the nominal plant" in u.describe()
    arr = u.arrays(u.draws())
    ratio = arr.A[:, 2, 1] / sc.plant.A[2, 1]  # Ks / Jeq: the stiffness ratio
    assert ratio.min() >= 0.8 and ratio.max() <= 1.2 and ratio.min() < 0.81 and ratio.max() > 1.19
    assert load_scenario("slfm").uncertainty is None


def test_overrides_of_samples_and_seed() -> None:
    u = parse(MIXED).with_overrides(samples=5, seed=7)
    assert u.n_members == 5 and [d.row() for d in u.draws()] == [d.row() for d in parse(MIXED).draws(0, 5)]
    with pytest.raises(ConfigurationError, match=r"^samples"):
        u.with_overrides(samples=0)


# --- bad input: one line naming the field ------------------------------------------------------

BAD = [
    ({"foo": 1}, "uncertainty: unknown field(s) ['foo'] (allowed: samples"),
    ({"constants": {"K_x": 1.0}}, "uncertainty.constants: unknown constant 'K_x' (allowed: Rm, Kt"),
    ({"constants": {"Ks": 1.0, "K_stiff": 2.0}}, "uncertainty.constants: 'K_stiff' and 'Ks' are the same"),
    ({"constants": {"Ks": {"triangular": 3}}}, "uncertainty.constants.Ks: unknown distribution 'triangular'"),
    (
        {"constants": {"Ks": {"uniform_pct": 5, "values": [1]}}},
        "uncertainty.constants.Ks: expected a number or",
    ),
    ({"constants": {"Ks": {"uniform_pct": -5}}}, "uncertainty.constants.Ks.uniform_pct: must be >= 0"),
    ({"constants": {"Ks": {"uniform": [2.0, 1.0]}}}, "uncertainty.constants.Ks.uniform: expected [lo, hi]"),
    ({"constants": {"Ks": {"normal": 5}}}, "uncertainty.constants.Ks.normal: expected {sd: s}"),
    ({"constants": {"Ks": {"normal": {"sd": -1}}}}, "uncertainty.constants.Ks.normal.sd: must be >= 0"),
    ({"constants": {"Ks": {"values": []}}}, "uncertainty.constants.Ks.values: expected a non-empty list"),
    ({"constants": {"Ks": {"values": [1, "a"]}}}, "uncertainty.constants.Ks.values[1]: expected a number"),
    ({"constants": {"Ks": {"uniform_pct": 120}}}, "uncertainty.constants.Ks: reaches -0.3314, not physical"),
    (
        {"constants": {"eta_g": {"uniform_pct": 20}}},
        "uncertainty.constants.eta_g: reaches 1.08, not physical (an eff",
    ),
    ({"constants": {"J_link": {"values": [0.004, -0.001]}}}, "uncertainty.constants.J_link: reaches -0.001"),
    (
        {"constants": {"Jeq": {"grid": {"pct": [-100, 0]}}}},
        "uncertainty.constants.Jeq: reaches 0, not physical",
    ),
    ({"constants": {"Beq": {"uniform": [-0.001, 0.004]}}}, "uncertainty.constants.Beq: reaches -0.001"),
    (
        {"constants": {"Ks": {"uniform_pct": 5}}},
        "uncertainty.samples: missing (how many random draws of constants.Ks",
    ),
    ({"samples": 0, "constants": {"Ks": 1.0}}, "uncertainty.samples: expected an integer >= 1, got 0"),
    ({"seed": -1}, "uncertainty.seed: expected an integer >= 0, got -1"),
    ({"seed": "x"}, "uncertainty.seed: expected an integer >= 0"),
    ({"constants": []}, "uncertainty.constants: expected a non-empty mapping"),
    ({"matrices": {"A[2]": 1.0}}, "uncertainty.matrices: A needs two indices"),
    ({"matrices": {"D[0,0]": 1.0}}, "uncertainty.matrices: unknown entry 'D[0,0]' (allowed: A[i,j], Bu[i]"),
    ({"matrices": {"A[4,0]": 1.0}}, "uncertainty.matrices: 'A[4,0]' lies outside A, which is 4x4"),
    (
        {"matrices": {"A[2,1]": 1.0, "A[2, 1]": 2.0}},
        "uncertainty.matrices: 'A[2, 1]' and 'A[2,1]' are the same",
    ),
    (
        {"matrices": {"A[0,0]": {"uniform_pct": 10}}},
        "uncertainty.matrices.A[0,0].uniform_pct: relative to a nominal",
    ),
    (
        {"sample_time": {"uniform": [0.001, 0.002]}},
        "uncertainty.sample_time.uniform: sample_time takes listed",
    ),
    ({"sample_time": {"values": [0.001, 20.0]}}, "uncertainty.sample_time: 20 s exceeds the horizon 14 s"),
    (
        {"sample_time": {"values": [0.0]}},
        "uncertainty.sample_time: reaches 0, not physical (must be positive)",
    ),
    ({"delay_samples": {"values": [0, 1.5]}}, "uncertainty.delay_samples: reaches 1.5, not physical"),
    ({"delay_samples": {"grid": [-1]}}, "uncertainty.delay_samples: reaches -1, not physical"),
    ({"encoder_counts": {"uniform_pct": 10}}, "uncertainty.encoder_counts.uniform_pct: encoder_counts takes"),
    (
        {"disturbance_scale": {"uniform": [-1.0, 1.0]}},
        "uncertainty.disturbance_scale: reaches -1, not physical",
    ),
    ({"disturbance_scale": True}, "uncertainty.disturbance_scale: expected a number or one of"),
]


@pytest.mark.parametrize(("spec", "start"), BAD, ids=[b[1][:60] for b in BAD])
def test_bad_input_is_one_line_naming_the_field(spec: dict, start: str) -> None:
    message = one_line_error(spec)
    assert message.startswith(start), message


def test_constants_on_a_plant_without_them_make_no_nominal_design() -> None:
    message = one_line_error({"constants": {"Ks": 1.0}}, plant="example1")
    assert message.startswith(
        "uncertainty.constants: the nominal plant 'example1' is not built from physical"
    )
    assert "uncertainty.matrices" in message


def test_a_non_physical_draw_names_the_field_and_the_member() -> None:
    u = parse({"samples": 200, "constants": {"Jl": {"normal": {"sd_pct": 100}}}})
    with pytest.raises(ConfigurationError) as info:
        u.draws()
    message = str(info.value)
    assert "\n" not in message
    # the documented seeding: member i's Jl from SeedSequence(seed, spawn_key=(i, crc32(field)))
    key = zlib.crc32(b"constants.Jl")
    jl = [
        np.random.Generator(np.random.PCG64(np.random.SeedSequence(0, spawn_key=(i, key)))).normal(
            K0.Jl, K0.Jl
        )
        for i in range(200)
    ]
    member = next(i for i, v in enumerate(jl) if v <= 0)
    assert message.startswith(f"uncertainty.constants.Jl: member {member} drew {jl[member]:g}, not physical")
    assert message.endswith("(must be positive)")
    assert [d.constants["Jl"] for d in u.draws(0, member)] == pytest.approx(jl[:member], rel=1e-14)


def test_the_scenario_names_its_file_and_the_field() -> None:
    data = yaml.safe_load((ROOT / "config" / "scenarios" / "slfm_robustness.yaml").read_text())
    data["uncertainty"]["constants"]["K_x"] = {"uniform_pct": 5}
    with pytest.raises(ConfigurationError) as info:
        parse_scenario(data, "robust.yaml")
    assert str(info.value).startswith("robust.yaml: uncertainty.constants: unknown constant 'K_x'")
    data["uncertainty"] = [1, 2]
    with pytest.raises(
        ConfigurationError, match=r"^robust\.yaml: uncertainty: expected a mapping, got list$"
    ):
        parse_scenario(data, "robust.yaml")


# ---------------------------------------------------------------- one fixed off-nominal plant
def test_fixed_plant_is_eq_40_41_of_the_changed_constants() -> None:
    """Km +15 % and Ks -10 % (a one-value grid and an absolute number) give the plant that
    slfm_from_constants builds from those constants (independent route: the dataclass)."""
    from dataclasses import replace

    from egeso_smc_ros.core.uncertainty import fixed_plant

    sheet = QuanserFlexLinkConstants()
    nominal = slfm_from_constants(sheet)
    spec = {"constants": {"Km": {"grid": {"pct": [15]}}, "Ks": 0.9 * sheet.Ks}}
    got = fixed_plant(spec, nominal, 0.001)
    want = slfm_from_constants(replace(sheet, Km=1.15 * sheet.Km, Ks=0.9 * sheet.Ks))
    np.testing.assert_allclose(got.A, want.A, rtol=1e-12)
    np.testing.assert_allclose(got.Bu, want.Bu, rtol=1e-12)
    entry = fixed_plant({"matrices": {"A[2,1]": 900.0}}, nominal, 0.001)
    assert entry.A[2, 1] == 900.0 and entry.A[3, 1] == nominal.A[3, 1]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"constants": {"Km": {"uniform_pct": 10}}}, "one fixed plant expected"),
        ({"constants": {"Km": {"grid": {"pct": [-5, 5]}}}}, "one fixed plant expected"),
        ({"samples": 3}, "only constants and matrices"),
        ([1, 2], "expected a mapping"),
    ],
)
def test_fixed_plant_refuses_anything_but_one_plant(spec: object, match: str) -> None:
    from egeso_smc_ros.core.uncertainty import fixed_plant

    with pytest.raises(ConfigurationError, match=match):
        fixed_plant(spec, slfm_from_constants(), 0.001)


def test_perturbed_plant_reads_the_simulators_parameter_text() -> None:
    from egeso_smc_ros.core.uncertainty import perturbed_plant

    nominal = slfm_from_constants()
    assert perturbed_plant(nominal, "  ", 0.001) is nominal
    changed = perturbed_plant(nominal, "{constants: {Ks: {grid: {pct: [-10]}}}}", 0.001)
    assert changed.A[2, 1] == pytest.approx(0.9 * nominal.A[2, 1], rel=1e-12)
    with pytest.raises(ConfigurationError, match="parameter plant_perturbation: not valid YAML"):
        perturbed_plant(nominal, "{constants: [", 0.001)
