"""Every shipped scenario file loads and every controller in it builds and runs.

Truth used here
---------------
* The scenario files are the single source of truth for a run: each must parse, and each
  controller spec must design into an observer and a controller whose loop runs (a short,
  finite simulation). Where a file's comment states a design fact (Kx of Example 2, sigma(0)
  of Example 1, the SLFM's k_d = 1 observer), that fact is re-derived independently here.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from egeso_smc_ros.core.scenario import find_scenario, load_scenario
from egeso_smc_ros.core.simulation import simulate

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "config" / "scenarios"
FILES = sorted(SCENARIO_DIR.glob("*.yaml"))
CASES = [
    pytest.param(path, key, id=f"{path.stem}-{key}")
    for path in FILES
    for key in yaml.safe_load(path.read_text())["controllers"]
]


def test_scenario_files_exist() -> None:
    """The three paper scenarios ship with the package."""
    assert {p.stem for p in FILES} >= {"example1", "example2", "slfm"}


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_scenario_file_loads_by_path_and_by_name(path: Path) -> None:
    """load_scenario(path) and load_scenario(name) give the same scenario."""
    by_path = load_scenario(path)
    by_name = load_scenario(path.stem)
    assert by_path.name == by_name.name
    np.testing.assert_array_equal(by_path.x0, by_name.x0)
    assert by_path.horizon > 0 and 0 < by_path.step <= by_path.horizon
    assert list(by_path.controllers) == list(by_name.controllers)
    assert find_scenario(path.stem).resolve() == path.resolve()


@pytest.mark.parametrize(("path", "key"), CASES)
def test_every_controller_builds_and_runs(path: Path, key: str) -> None:
    """Design succeeds without warnings (explicit k_d where eq. 8 does not apply) and 50 ms run."""
    sc = load_scenario(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loop = sc.build_loop(key)
        res = simulate(loop, 0.05, sc.step, sc.mode)
    assert res.diverged_at is None
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))
    assert loop.observer.n == sc.plant.n + 1 + loop.observer.k_d
    assert isinstance(sc.label(key), str) and sc.label(key)


def test_example2_file_kx_comment() -> None:
    """example2.yaml: poles (-5, -5, -5) give Kx = [-9, -18, -31.5] (see test_core_placement)."""
    loop = load_scenario("example2").build_loop("gesobc")
    np.testing.assert_allclose(loop.controller.Kx, [-9.0, -18.0, -31.5], rtol=1e-12)


def test_example1_file_observer_initial_state_gives_sigma0_20() -> None:
    """example1.yaml: x-hat(0) = [y(0), 0] for the SMCs (so sigma(0) = c1 y(0) = 20), zero
    for the baselines; read from the first recorded observer state of a run."""
    sc = load_scenario("example1")
    for key, x_hat0 in (("proposed", [1.0, 0.0]), ("lesosmc", [1.0, 0.0]), ("gesobc", [0.0, 0.0])):
        for mode in ("continuous", "sampled"):
            res = simulate(sc.build_loop(key), 0.01, sc.step, mode)
            np.testing.assert_allclose(res.x_hat[0], x_hat0, err_msg=f"{key} {mode}")
            assert res.d_hat[0] == 0.0
    assert sc.build_loop("proposed").observer.k_d == 1  # eq. 8
    res = simulate(sc.build_loop("proposed"), 0.01, sc.step)
    assert res.sigma[0] == pytest.approx(20.0)


def test_slfm_file_uses_kd1_with_six_state_observer() -> None:
    """slfm.yaml overrides eq. 8 (k_d = 0) with k_d = 1, as the paper's 6-entry gain implies."""
    sc = load_scenario("slfm")
    for key in ("egesobc", "proposed", "proposed_paper_gain"):
        assert sc.build_loop(key).observer.n == 6
    L = sc.build_loop("proposed_paper_gain").observer.L[:, 0]
    np.testing.assert_allclose(L, [51.81, -27.2945, -146.3584, -245.1937, 234.7045, 743.9036])
