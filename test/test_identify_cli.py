"""``python -m egeso_smc_ros.identify`` on bags written here from the core's sampled loop (fast;
the bags recorded over ROS are test_ros_identification.py's).

Truth: the unit's eq. 42 from ``slfm_from_constants`` of the changed constants (Km +15 %,
Ks -10 %); a bag holds what the arm's bag holds: the encoder's theta on ``measurement`` with the
voltage applied over the previous period as its effort, alpha with noise on ``joint_states``,
the set point, the scenario in the metadata.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from egeso_smc_ros import identify
from egeso_smc_ros.core.plant import QuanserFlexLinkConstants, slfm_from_constants
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.sensor import Sensor
from egeso_smc_ros.core.simulation import simulate
from egeso_smc_ros.runs.bag import BagWriter, jazzy_typestore, rosbags_qos

TS = jazzy_typestore()
JOINT_STATE = "sensor_msgs/msg/JointState"
SHEET = QuanserFlexLinkConstants()
UNIT = replace(SHEET, Km=1.15 * SHEET.Km, Ks=0.9 * SHEET.Ks)


def joint_state(ns: int, names: list[str], position: list[float], effort: list[float] = ()) -> bytes:
    T = TS.types
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    msg = T[JOINT_STATE](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
        name=names,
        position=np.asarray(position, dtype=float),
        velocity=np.array([], dtype=float),
        effort=np.asarray(effort, dtype=float),
    )
    return bytes(TS.serialize_cdr(msg, JOINT_STATE))


@pytest.fixture(scope="module")
def unit_run() -> object:
    sc = load_scenario("slfm_identification")
    loop = replace(sc.build_loop("identification"), plant=slfm_from_constants(UNIT))
    return simulate(loop, 30.0, sc.step, "sampled", sensor=Sensor(counts_per_rev=4096))


def write_bag(path: Path, res: object, samples: int | None = None, **change: object) -> Path:
    """The run as a bag; ``change``: effort=False (no voltage), alpha=False, u=array."""
    enc = Sensor(counts_per_rev=4096)
    u = change.get("u", res.u)
    noise = np.random.default_rng(0).normal(0.0, 5e-4, len(res.t))
    writer = BagWriter(path)
    qos = [rosbags_qos(True, False, 10)]
    topics = ["/measurement", "/setpoint"] + ["/joint_states"] * bool(change.get("alpha", True))
    for topic in topics:
        writer.add_topic(topic, JOINT_STATE, qos)
    writer.set_metadata("scenario", "slfm_identification")
    for k in range(samples or len(res.t)):
        ns = k * 1_000_000
        theta = enc.quantize(float(res.x[k, 0]))
        effort = [float(u[k - 1]) if k else 0.0] if change.get("effort", True) else []
        writer.write("/measurement", ns, joint_state(ns, ["servo"], [theta], effort))
        writer.write("/setpoint", ns, joint_state(ns, ["servo"], [float(res.r[k])]))
        if "/joint_states" in topics:
            alpha = float(res.x[k, 1] + noise[k])
            writer.write("/joint_states", ns, joint_state(ns, ["servo", "tip"], [theta, alpha]))
    writer.close()
    return path


def test_identify_a_bag_prints_estimates_and_writes_the_units_scenario(
    unit_run: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_bag(tmp_path / "prbs", unit_run)
    out, js = tmp_path / "my_arm.yaml", tmp_path / "fit.json"
    assert identify.main([str(bag), "--base", "slfm", "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    true = slfm_from_constants(UNIT)
    want = {"a32": true.A[2, 1], "a33": true.A[2, 2], "a42": true.A[3, 1], "b3": true.Bu[2, 0]}
    got = json.loads(js.read_text())["parameters"]
    for name, value in want.items():
        assert got[name]["estimate"] == pytest.approx(value, rel=0.02)
        assert abs(got[name]["estimate"] - value) <= 3 * got[name]["standard_error"]
        assert f"  {name} " in printed
    assert "Ks " in printed and "Km " in printed
    # The margins of the base's controllers, on the identified plant.
    margins = printed.split("margins of the controllers on the identified plant", 1)[1]
    assert all(key in margins for key in ("proposed", "gesobc", "lesosmc")), margins[:2000]
    # The scenario: the identified plant (ties kept), the base's controllers and set-up.
    data = yaml.safe_load(out.read_text())
    A, Bu = np.array(data["plant"]["A"]), np.array(data["plant"]["Bu"])
    assert A[3, 2] == -A[2, 2] and Bu[3, 0] == -Bu[2, 0]
    assert A[2, 1] == pytest.approx(got["a32"]["estimate"], rel=1e-12)
    base = load_scenario("slfm")
    written = load_scenario(str(out))
    assert list(written.controllers) == list(base.controllers)
    assert written.setpoint_spec == base.setpoint_spec and written.horizon == base.horizon
    written.build_loop("proposed")  # the base's designs apply to the identified plant


@pytest.mark.parametrize(
    ("change", "samples", "message"),
    [
        ({"effort": False}, None, "no voltage: measurement carries no effort and no command was recorded"),
        ({}, 1500, "run too short: 1.500 s recorded, at least 2 s needed"),
        ({"u": "constant"}, None, "excitation too weak: the voltage is constant"),
    ],
)
def test_a_bad_bag_gets_one_line_and_exit_status_2(
    unit_run: object,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    change: dict,
    samples: int | None,
    message: str,
) -> None:
    if change.get("u") == "constant":
        change = {"u": np.full(len(unit_run.t), 0.5)}
    bag = write_bag(tmp_path / "bad", unit_run, samples, **change)
    assert identify.main([str(bag)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err


def test_a_fit_that_does_not_converge_and_a_missing_bag_get_one_line(
    unit_run: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_bag(tmp_path / "prbs", unit_run, alpha=False)
    assert identify.main([str(bag), "--max-nfev", "1"]) == 2
    err = capsys.readouterr().err
    assert "the fit did not converge" in err and err.count("\n") == 1
    assert identify.main([str(tmp_path / "nothing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


# ---------------------------------------------------------------- the walk-through's options
def test_bringup_set_gives_the_loop_nodes_their_parameters() -> None:
    from egeso_smc_ros.bringup import loop_parameters

    got = loop_parameters(
        ["encoder_counts_per_rev=4096", "alpha_noise_std=5e-4", "setpoint_profile={type: sine}"]
    )
    assert got == {
        "encoder_counts_per_rev": 4096,
        "alpha_noise_std": 5e-4,
        "setpoint_profile": "{type: sine}",
    }
    with pytest.raises(Exception, match="expected PARAMETER=VALUE"):
        loop_parameters(["plant_perturbation"])


def test_reproduce_setpoint_and_horizon_equal_a_scenario_file_that_says_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from egeso_smc_ros import reproduce

    chirp = {"type": "chirp", "amplitude": 0.1, "start_frequency": 0.5, "end_frequency": 4.0, "duration": 3.0}
    data = yaml.safe_load(Path(load_scenario("slfm_identification").source).read_text())
    edited = tmp_path / "edited.yaml"
    edited.write_text(yaml.safe_dump({**data, "setpoint": chirp, "horizon": 3.0}))
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    args = ["--setpoint", json.dumps(chirp), "--horizon", "3", "--json", str(a)]
    assert reproduce.main(["slfm_identification", *args]) == 0
    assert reproduce.main([str(edited), "--json", str(b)]) == 0
    assert json.loads(a.read_text())["controllers"] == json.loads(b.read_text())["controllers"]
    capsys.readouterr()
    assert reproduce.main(["slfm_identification", "--setpoint", "{type: chirp}"]) == 2
    assert "--setpoint" in capsys.readouterr().err
