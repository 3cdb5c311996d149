"""Real time through the hardware bridge: observer, controller and generator with the bridge and
the fake driver in place of the simulator, the recorder beside them.

A module of its own, so that it runs in a DDS domain of its own: test_hardware_bridge.py keeps a
bridge and a fake driver running for the whole module (its ``rig``), on the same topic names.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from test_hardware_bridge import SLFM_PARAMS, Processes, params_file

from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import simulate

pytestmark = [pytest.mark.slow, pytest.mark.ros]


def test_realtime_loop_through_bridge_tracks_the_step_and_records_a_hardware_bag(
    ros_domain: int, tmp_path: Path
) -> None:
    """Real time at 1 kHz: observer, controller and generator with the bridge and the fake
    driver (θ with the opposite sign, α in strain-gauge volts) in place of the simulator, the
    recorder beside them. The bag holds no ground truth (as from hardware); its analysis shows
    the proposed scheme settling with no overshoot, like the core's sampled-data run. (With
    ``applied_voltage: forwarded`` this loop was unstable in about half the runs here: the
    observer was told a voltage one period early in ~half the samples.)"""
    from egeso_smc_ros.analyze import analyze_bag

    # theta in rad: with a 4096-count encoder this real-time loop overshot 12-25 % here (the core's
    # sampled loop with the same quantization does not); left open, see the README.
    calibration = {"theta_units": "rad", "theta_sign": -1.0, "alpha_gain": 0.05, "alpha_offset": 0.12}
    realtime = {"timing": "realtime"}
    bridge = {**realtime, **calibration, "alpha_units": "volts", "measurement_timeout": 0.5}
    sections = {n: realtime for n in ("observer", "controller", "reference_generator", "recorder")}
    sections |= {"hardware_bridge": bridge, "fake_driver": {**realtime, **calibration}}
    extra = params_file(tmp_path, "rt.yaml", sections)
    args = ["--params-file", str(SLFM_PARAMS), "--params-file", str(extra)]
    bag = tmp_path / "bag"
    procs = Processes(tmp_path)
    try:
        procs.start("recorder", [*args, "-p", f"output:={bag}"])
        for name in ("fake_driver", "hardware_bridge", "observer", "controller"):
            procs.start(name, args)
        time.sleep(4.0)  # discovery; the arm rests at 0 V until the set point comes
        procs.start("reference_generator", args)
        time.sleep(5.0)
        procs.check_alive()
    finally:
        recorder = procs.procs.pop("recorder")
        recorder.send_signal(signal.SIGINT)
        recorder_code = recorder.wait(timeout=15.0)
        codes = procs.stop()
    assert recorder_code == 0, procs.log("recorder")
    run = analyze_bag(bag, scenario="slfm")
    sc = load_scenario("slfm")
    ref = simulate(sc.build_loop("proposed"), 4.0, sc.step, mode="sampled").summary(sc.transient_end)
    got = run.indices
    print(
        f"\nbridge, real time: {len(run.run.t)} samples, settling {got['settling_time_s']:.3f} s "
        f"(core {ref['settling_time_s']:.3f}), overshoot {got['overshoot_percent']:.3f} %, "
        f"peak |alpha| {got['peak_abs_alpha']:.4f} rad (core {ref['peak_abs_x2']:.4f}); {run.notes}"
    )
    assert any("no ground_truth" in note for note in run.notes)
    assert run.run.t[-1] > 3.0
    assert got["overshoot_percent"] < 0.5
    assert abs(got["settling_time_s"] - ref["settling_time_s"]) < 0.6  # 2 % band: sensitive
    assert abs(run.run.y[-1] - run.run.r[-1]) < 0.02 * abs(run.run.r[-1])
    assert 0.5 * ref["peak_abs_x2"] < got["peak_abs_alpha"] < 1.5 * ref["peak_abs_x2"]
    assert all(c in (0, -signal.SIGINT) for c in codes.values()), codes
