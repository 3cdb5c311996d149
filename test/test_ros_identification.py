"""Identification from bags recorded over ROS: the issue's targets (README "Your SRV02").

The unit: the simulator's plant with Km +15 % and Ks -10 % (``plant_perturbation``), theta read by
a 4096-count encoder and white noise (0.5 mrad) on alpha (config/ros/slfm_identification.yaml),
the controller designed on the data sheet's model. Truth: ``slfm_from_constants`` of the
changed constants (an independent route to eq. 42), and the bags themselves.

Recorded once for the module (about 1 min of lockstep runs here):

1. the excitation run: ``slfm_identification`` (a low-gain GESOBC tracking a +-0.2 rad PRBS), 30 s;
2. ``identify`` on it writes ``my_arm.yaml`` (the identified plant, the base's controller);
3. the validation run: ``my_arm.yaml`` over ROS on the same unit (given as its true matrix
   entries, the simulator's nominal plant being the identified one), tracking a chirp, 21 s.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from egeso_smc_ros import identify
from egeso_smc_ros.core.identification import nrmse_fit
from egeso_smc_ros.core.plant import QuanserFlexLinkConstants, slfm_from_constants
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.reproduce import run_scenario, with_run
from egeso_smc_ros.runs import closed_loop
from egeso_smc_ros.runs.bag import BagWriter, jazzy_typestore
from egeso_smc_ros.runs.identified import read_record

pytestmark = [pytest.mark.slow, pytest.mark.ros]

SHEET = QuanserFlexLinkConstants()
UNIT = replace(SHEET, Km=1.15 * SHEET.Km, Ks=0.9 * SHEET.Ks)
TRUE = slfm_from_constants(UNIT)
TRUTH = {"a32": TRUE.A[2, 1], "a33": TRUE.A[2, 2], "a42": TRUE.A[3, 1], "b3": TRUE.Bu[2, 0]}
CHIRP = "{type: chirp, amplitude: 0.15, start_frequency: 0.2, end_frequency: 8.0, duration: 20.0}"
ENTRIES = {"A[2,1]": (2, 1), "A[2,2]": (2, 2), "A[3,1]": (3, 1), "A[3,2]": (3, 2)}


def unit_as_entries() -> str:
    """The unit's eq. 42 as absolute matrix entries (for a scenario with a matrix plant)."""
    entries = {key: float(TRUE.A[i, j]) for key, (i, j) in ENTRIES.items()}
    entries |= {"Bu[2]": float(TRUE.Bu[2, 0]), "Bu[3]": float(TRUE.Bu[3, 0])}
    return json.dumps({"matrices": entries})


def without_alpha(bag: Path, out: Path) -> Path:
    """A copy of the bag without joint_states (alpha not recorded), messages untouched."""
    writer = BagWriter(out)
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        keep = [c for c in reader.connections if not c.topic.endswith("joint_states")]
        for conn in keep:
            writer.add_topic(conn.topic, conn.msgtype)
        for conn, log_ns, raw in reader.messages(connections=keep):
            writer.write(conn.topic, log_ns, raw)
    writer.set_metadata("scenario", "slfm_identification")
    writer.close()
    return out


@pytest.fixture(scope="module")
def runs(ros_domain: int, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("identification")
    perturbation = json.dumps({"constants": {"Km": UNIT.Km, "Ks": UNIT.Ks}})
    prbs = folder / "prbs"
    closed_loop.run_closed_loop(
        "slfm_identification", "identification", bag=prbs, loop_overrides={"plant_perturbation": perturbation}
    )
    my_arm = folder / "my_arm.yaml"
    assert identify.main([str(prbs), "--out", str(my_arm), "--json", str(folder / "fit.json")]) == 0
    validation = folder / "validation"
    sensor = {"encoder_counts_per_rev": 4096, "alpha_noise_std": 5e-4}
    overrides = {"plant_perturbation": unit_as_entries(), "setpoint_profile": CHIRP, **sensor}
    closed_loop.run_closed_loop(
        str(my_arm), "identification", duration=21.0, bag=validation, loop_overrides=overrides
    )
    return {"prbs": prbs, "my_arm": my_arm, "fit": folder / "fit.json", "validation": validation}


def check_recovery(parameters: dict[str, dict[str, float]]) -> None:
    for name, true in TRUTH.items():
        value, se = parameters[name]["estimate"], parameters[name]["standard_error"]
        assert abs(value / true - 1) < 0.02, (name, value, true)
        assert abs(value - true) <= 3.0 * se, (name, value, true, se)  # covered at 3 sigma


def test_identify_recovers_the_units_eq_42_with_errors_covering_it(runs: dict[str, Path]) -> None:
    fit = json.loads(runs["fit"].read_text())
    check_recovery(fit["parameters"])
    assert fit["holdout_fit_percent"]["theta"] >= 95.0


def test_theta_alone_recovers_it_too(runs: dict[str, Path], tmp_path: Path) -> None:
    """alpha not recorded: theta's transfer function fixes all four (test_core_identification
    tests the rank); recovery and coverage as with alpha."""
    bag = without_alpha(runs["prbs"], tmp_path / "theta_only")
    assert read_record(bag).record.names == ("theta",)
    out = tmp_path / "fit.json"
    assert identify.main([str(bag), "--json", str(out)]) == 0
    check_recovery(json.loads(out.read_text())["parameters"])


def test_a_validation_run_not_used_in_the_fit_is_predicted(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "fit.json"
    assert identify.main([str(runs["prbs"]), "--validate", str(runs["validation"]), "--json", str(out)]) == 0
    (fits,) = json.loads(out.read_text())["validation_fit_percent"].values()
    assert fits["theta"] >= 95.0


def test_the_identified_scenario_through_reproduce_gives_the_validation_theta(runs: dict[str, Path]) -> None:
    """reproduce's run of my_arm.yaml (the core's sampled loop, no encoder) with the validation
    run's set point: its theta against the bag's, within the fit of the identification."""
    scenario = with_run(load_scenario(str(runs["my_arm"])), CHIRP, 21.0)
    results, _ = run_scenario(scenario, ["identification"])
    core = results["identification"]
    bag = read_record(runs["validation"]).record
    n = min(len(core.y), len(bag.u))
    assert n >= 21000
    fit = json.loads(runs["fit"].read_text())["holdout_fit_percent"]["theta"]
    reproduced = nrmse_fit(bag.y[:n, 0], core.y[:n])
    assert reproduced >= 95.0 and reproduced >= fit - 1.0, (reproduced, fit)
    assert np.max(np.abs(bag.u)) <= 10.0
