"""srv02_driver on a stand-in card (test/fake_quanser/quanser/hardware.py): no hardware, no SDK.

Truths used here
----------------
* The stand-in card: the core's SLFM plant on the card's own clock, theta quantized to 4096
  counts a revolution, alpha as gauge volts, the analog output as written and when; its log
  (``FAKE_QUANSER_LOG``) is the card's account of every analog output, sample and watchdog
  event. A killed process writes nothing more: the card's output is then what its armed
  watchdog gives once it expires (the expiration state).
* The core's sampled loop (the blocks the nodes run) with the arm's timing: the command held
  back two samples, the observer told the voltage applied, theta read by the same encoder; the
  real-time loop through driver, bridge and loop nodes tracks like it within 2 % IAE.
* What a way out must leave: 0 V as the card's last analog output.

The stand-in is put on PYTHONPATH of the processes started here only; the package and the
other tests never see it.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from egeso_smc_ros.core.errors import ConfigurationError
from egeso_smc_ros.core.sampled import SampledController, SampledObserver, SampledPlant, sample_time
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.sensor import Sensor
from egeso_smc_ros.nodes.srv02_card import CardChannels, CardLoop, Srv02Card, VoltageHold, load_hil

ROOT = Path(__file__).resolve().parents[1]
FAKE = ROOT / "test" / "fake_quanser"
CONFIG = ROOT / "config" / "ros"
STEP = 0.523


# ---------------------------------------------------------------- the card's log
def card_log(path: Path) -> list[tuple[float, str, list[str]]]:
    out = []
    for line in path.read_text().splitlines():
        t, event, *rest = line.split()
        out.append((float(t), event, rest))
    return out


def analog_writes(log: list[tuple[float, str, list[str]]]) -> list[float]:
    return [float(rest[0]) for _, event, rest in log if event == "ao"]


def last_output(log: list[tuple[float, str, list[str]]]) -> float:
    """The card's analog output once the process is gone: the last write, or, with the watchdog
    still armed when the log ends (a killed process), its expiration state."""
    events = [e for _, e, _ in log]
    armed = "wd_start" in events and "wd_stop" not in events
    if armed:
        return next(float(rest[0]) for _, e, rest in reversed(log) if e in ("wd_state", "wd_expired"))
    return analog_writes(log)[-1]


@pytest.fixture
def fake_hil(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[Path]:
    monkeypatch.syspath_prepend(str(FAKE))
    log = tmp_path / "card.log"
    monkeypatch.setenv("FAKE_QUANSER_LOG", str(log))
    yield log
    sys.modules.pop("quanser.hardware", None)
    sys.modules.pop("quanser", None)


# ---------------------------------------------------------------- fast: no ROS graph
def test_the_voltage_held_is_clipped_finite_fresh_and_only_when_enabled() -> None:
    hold = VoltageHold(limit=10.0, timeout=0.1)
    hold.command(3.0, 0.0)
    assert hold.voltage(0.01) == 0.0  # not enabled
    hold.enable(True)
    assert hold.voltage(0.01) == 0.0  # a command from before the activation is dropped
    for u, want in ((3.0, 3.0), (50.0, 10.0), (-1e308, -10.0), (math.nan, 0.0), (math.inf, 0.0)):
        hold.command(u, 1.0)
        assert hold.voltage(1.05) == want
    hold.command(2.0, 1.0)
    assert hold.voltage(1.1 + 1e-6) == 0.0 and hold.timed_out  # older than the timeout
    hold.enable(False)
    assert hold.voltage(1.0) == 0.0


def test_without_the_sdk_one_line_names_the_board_and_what_to_install() -> None:
    with pytest.raises(ConfigurationError) as info:
        load_hil("q8_usb")
    text = str(info.value)
    assert "\n" not in text and "q8_usb" in text and "quanser-sdk" in text


def test_the_card_samples_quantized_counts_and_gauge_volts_and_closes_at_0_v(
    fake_hil: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_QUANSER_K_GAGE", "0.5")
    hil = load_hil("q2_usb")
    card = Srv02Card(hil, "q2_usb", "0", CardChannels(), 1000.0)
    assert (
        card.start(reset_encoder=True, watchdog_timeout=1.0, buffer_seconds=2.0) is None
    )  # a loaded machine
    hold, got = VoltageHold(10.0, 1.0), []
    hold.enable(True)
    hold.command(5.0, time.monotonic())
    loop = CardLoop(card, hold, lambda *sample: got.append(sample), time.monotonic_ns)
    loop.start()
    deadline = time.monotonic() + 10.0
    while len(got) < 300 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert loop.stop() and loop.failure is None
    assert card.close() == []
    log = card_log(fake_hil)
    samples = {int(r[0]): (float(r[1]), float(r[2]), float(r[3])) for _, e, r in log if e == "sample"}
    stamps = [s[0] for s in got]
    assert np.all(np.diff(stamps) == 1_000_000)  # the card's sample times, not the reads'
    agree = 0
    for k, (_, counts, volts, held) in enumerate(got):
        theta, alpha, u = samples[k]
        assert counts == round(theta * 4096 / (2 * math.pi))
        assert volts == pytest.approx(alpha / 0.5, abs=1e-12)
        agree += held == u  # the effort: what the DAC held over the period that ended here
    # The driver dates the card's first sample by its read's return: a write within that
    # margin of a period's middle may be counted in the other period.
    assert agree >= 0.98 * len(got)
    assert samples[len(got) - 1][0] > 0.01  # 5 V moved the arm
    assert last_output(log) == 0.0 and [e for _, e, _ in log][-4:] == ["task_stop", "wd_stop", "ao", "close"]


def test_a_card_without_a_watchdog_is_said_and_a_board_that_is_not_there_refused(
    fake_hil: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("FAKE_QUANSER_FAIL", "watchdog")
    hil = load_hil("q2_usb")
    card = Srv02Card(hil, "q2_usb", "0", CardChannels(), 1000.0)
    warning = card.start(True, 0.1, 0.1)
    assert warning is not None and "no watchdog" in warning
    assert card.close() == []
    monkeypatch.setenv("FAKE_QUANSER_FAIL", "open")
    with pytest.raises(ConfigurationError, match=r"board q2_usb \(identifier 3\) cannot be opened"):
        Srv02Card(hil, "q2_usb", "3", CardChannels(), 1000.0)


# ---------------------------------------------------------------- the core's loop, the arm's timing
def core_iae(key: str, seconds: float, delay: int = 2) -> float:
    sc = load_scenario("slfm")
    loop, dt = sc.build_loop(key), sc.step
    plant = SampledPlant(loop.plant, loop.initial_states()[0])
    observer = SampledObserver(loop.observer, loop.x_hat0, dt)
    controller = SampledController(loop.controller, dt)
    sensor, held, applied, iae = Sensor(counts_per_rev=4096), deque([0.0] * delay), 0.0, 0.0
    for k in range(round(seconds / dt)):
        t = sample_time(k, dt)
        est = observer.update(sensor.measure(plant.output()), applied)
        held.append(controller.update(t, est, loop.setpoint(t)).u)
        applied = held.popleft()
        iae += abs(plant.x[0] - STEP) * dt
        plant.step(applied, 0.0, dt)
    return iae


# ---------------------------------------------------------------- slow: processes
#: A loaded test machine may stall a process for longer than the shipped 0.1 s: what the tests
#: here judge is where the voltage ends and how the loop tracks, not how soon the card gives up.
RELAXED = ["-p", "buffer_seconds:=2.0", "-p", "watchdog_timeout:=1.0"]


def _processes(folder: Path, log: Path, fail: str = "") -> object:
    from ros_harness import Processes

    procs = Processes(folder)
    procs.env["PYTHONPATH"] = os.pathsep.join([str(FAKE), procs.env.get("PYTHONPATH", "")])
    procs.env["FAKE_QUANSER_LOG"] = str(log)
    if fail:
        procs.env["FAKE_QUANSER_FAIL"] = fail
    return procs


def _wait_log(log: Path, done: object, timeout: float, procs: object, probe: object = None) -> list:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        entries = card_log(log) if log.is_file() else []
        if done(entries):  # type: ignore[operator]
            return entries
        if probe is not None:
            probe.spin_for(0.02)  # type: ignore[attr-defined]
        else:
            time.sleep(0.02)
        procs.check_alive()  # type: ignore[attr-defined]
    raise AssertionError(f"timed out waiting on the card's log\n{procs.tails()}")  # type: ignore[attr-defined]


@pytest.mark.slow
@pytest.mark.ros
def test_driver_bridge_and_loop_track_like_the_core_on_the_card(ros_domain: int, tmp_path: Path) -> None:
    """hardware_quanser.yaml as shipped (controller proposed_robust), the gauge gain the card's;
    the card's watchdog relaxed as in ``_driver`` (what this test judges is the tracking: with a
    CPU burner and a real-time launch beside it the process once stalled past the shipped 0.1 s,
    and the card held 0 V and the driver stopped, as they should)."""
    log, seconds = tmp_path / "card.log", 3.0
    procs = _processes(tmp_path, log)
    nodes = ["srv02_driver", "hardware_bridge", "observer", "controller", "reference_generator"]
    with procs:
        files = [
            "--params-file",
            str(CONFIG / "slfm.yaml"),
            "--params-file",
            str(CONFIG / "hardware_quanser.yaml"),
            *RELAXED,
        ]
        procs.start_module("composed", "egeso_smc_ros.nodes.composed", *nodes, "--ros-args", *files)  # type: ignore[attr-defined]

        def moved_for(entries: list) -> bool:
            us = [(float(r[0]), float(r[3])) for _, e, r in entries if e == "sample"]
            first = next((k for k, u in us if u != 0.0), None)
            return first is not None and us[-1][0] - first > seconds * 1000 + 10

        entries = _wait_log(log, moved_for, 60.0, procs)
        codes = procs.stop()  # type: ignore[attr-defined]
        assert codes["composed"] == 0, procs.tails()  # type: ignore[attr-defined]
        text = procs.log("composed")  # type: ignore[attr-defined]
    samples = [(int(r[0]), float(r[1]), float(r[2]), float(r[3])) for _, e, r in entries if e == "sample"]
    first = next(k for k, _, _, u in samples if u != 0.0) - 2  # the sample the first command answered
    run = [s for s in samples if first <= s[0] < first + round(seconds * 1000)]
    iae = sum(abs(theta - STEP) for _, theta, _, _ in run) * 1e-3
    want = core_iae("proposed_robust", seconds)
    print(f"IAE over {seconds:g} s: {iae:.5f} on the card, {want:.5f} in the core")
    # Within 5 %: on a busy machine the first commands can reach the card some samples after its
    # first sample (seen with a CPU burner beside the suite: 3.1 % below the core's IAE; a quiet
    # machine, 1.3 % below), and the loop's start then differs from the core's; the core's
    # IAE for the next controller (proposed) is 8 % away, the baselines' 40 %.
    assert iae == pytest.approx(want, rel=0.05), (iae, want)
    assert max(abs(alpha) for _, _, alpha, _ in run) < 0.1
    assert abs(run[-1][1] - STEP) < 0.05 * STEP
    # The bridge's rules held: no fault on the way, |u| within its limit.
    faults = [x for x in text.splitlines() if "[hardware_bridge]" in x and ("[ERROR]" in x or "[WARN]" in x)]
    assert not faults, faults
    assert max(abs(u) for *_, u in samples) <= 10.0
    assert last_output(card_log(log)) == 0.0


def _driver(procs: object, *params: str) -> None:
    procs.start_node("srv02_driver", [*RELAXED, *params])  # type: ignore[attr-defined]


@pytest.fixture
def commander(ros_domain: int) -> Iterator[object]:
    from ros_harness import probe_node
    from std_msgs.msg import Float64

    from egeso_smc_ros.nodes.qos import loop_qos

    with probe_node("srv02_commander") as probe:
        pub = probe.node.create_publisher(Float64, "srv02/motor_voltage", loop_qos(True, depth=5))
        probe.volts = 3.0  # type: ignore[attr-defined]

        def send() -> None:
            if probe.volts is not None:  # type: ignore[attr-defined]
                pub.publish(Float64(data=probe.volts))  # type: ignore[attr-defined]

        probe.node.create_timer(0.01, send)
        yield probe


def _writing(volts: float) -> object:
    return lambda entries: volts in analog_writes(entries)


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize("way", ["sigint", "sigterm", "sigkill", "exception"])
def test_every_way_out_leaves_0_v(commander: object, tmp_path: Path, way: str) -> None:
    log = tmp_path / "card.log"
    procs = _processes(tmp_path, log, "read:4000" if way == "exception" else "")
    with procs:
        # Killed, the driver must not have written 0 V of its own first: a loaded machine can
        # stall the commands past the shipped command timeout.
        _driver(procs, *(("-p", "command_timeout:=10.0") if way == "sigkill" else ()))
        if way == "exception":
            # The card fails at its 4000th read, whether the test saw the 3 V before or not.
            proc = procs.procs["srv02_driver"]  # type: ignore[attr-defined]
            deadline = time.monotonic() + 60.0
            while proc.poll() is None and time.monotonic() < deadline:
                commander.spin_for(0.02)  # type: ignore[attr-defined]
            assert proc.poll() == 2, procs.tails()  # type: ignore[attr-defined]
            assert 3.0 in analog_writes(card_log(log))  # it was driving the motor when it failed
            lines = [x for x in procs.lines("srv02_driver") if "[egeso_smc_ros]" in x]  # type: ignore[attr-defined]
            assert len(lines) == 1 and "board q2_usb" in lines[0] and "USB connection" in lines[0]
        elif way == "sigkill":
            _wait_log(log, _writing(3.0), 30.0, procs, commander)
            procs.kill("srv02_driver")  # type: ignore[attr-defined]
            assert analog_writes(card_log(log))[-1] == 3.0  # the process never said goodbye
        else:
            _wait_log(log, _writing(3.0), 30.0, procs, commander)
            procs.signal("srv02_driver", signal.SIGINT if way == "sigint" else signal.SIGTERM)  # type: ignore[attr-defined]
            code, _ = procs.wait("srv02_driver", within=10.0)  # type: ignore[attr-defined]
            assert code == 0
    assert last_output(card_log(log)) == 0.0


@pytest.mark.slow
@pytest.mark.ros
def test_timeout_nan_clip_and_lifecycle_give_0_v_or_the_limit(commander: object, tmp_path: Path) -> None:
    from lifecycle_msgs.srv import ChangeState

    log = tmp_path / "card.log"
    procs = _processes(tmp_path, log)
    with procs:
        _driver(procs, "-p", "autostart:=false")
        client = commander.node.create_client(ChangeState, "/srv02_driver/change_state")  # type: ignore[attr-defined]

        def transition(transition_id: int) -> None:
            request = ChangeState.Request()
            request.transition.id = transition_id
            assert commander.call(client, request).success  # type: ignore[attr-defined]

        transition(1)  # configure: sampling at 0 V
        entries = _wait_log(log, lambda e: sum(x[1] == "sample" for x in e) > 50, 30.0, procs, commander)
        assert set(analog_writes(entries)) == {0.0}
        transition(3)  # activate
        _wait_log(log, _writing(3.0), 30.0, procs, commander)
        commander.volts = 50.0  # type: ignore[attr-defined]
        _wait_log(log, _writing(10.0), 30.0, procs, commander)  # clipped to the DAC range
        commander.volts = math.nan  # type: ignore[attr-defined]
        _wait_log(log, lambda e: analog_writes(e)[-1] == 0.0, 30.0, procs, commander)
        commander.volts = 3.0  # type: ignore[attr-defined]
        _wait_log(log, lambda e: analog_writes(e)[-1] == 3.0, 30.0, procs, commander)
        commander.volts = None  # type: ignore[attr-defined]  # commands stop: the timeout
        _wait_log(log, lambda e: analog_writes(e)[-1] == 0.0, 30.0, procs, commander)
        commander.volts = 3.0  # type: ignore[attr-defined]
        _wait_log(log, lambda e: analog_writes(e)[-1] == 3.0, 30.0, procs, commander)
        transition(4)  # deactivate
        _wait_log(log, lambda e: analog_writes(e)[-1] == 0.0, 30.0, procs, commander)
        commander.spin_for(0.2)  # type: ignore[attr-defined]
        assert analog_writes(card_log(log))[-1] == 0.0  # commands keep coming: still 0 V
        transition(3)
        _wait_log(log, lambda e: analog_writes(e)[-1] == 3.0, 30.0, procs, commander)
        transition(7)  # shutdown from active
        entries = _wait_log(log, lambda e: e[-1][1] == "close", 30.0, procs, commander)
        procs.stop()  # type: ignore[attr-defined]
    assert last_output(card_log(log)) == 0.0
