"""Bags without ROS: writing, reading, truncation, a bag as ``ros2 bag record`` writes it, bad input.

Truth: the core's sampled-data simulation (its own indices) written into a bag with plain
``rosbags`` (not our writer), byte counts of the flushed chunks, and hand-made broken files.
"""

from __future__ import annotations

import json
import math
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from egeso_smc_ros import analyze
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import SimulationResult, simulate
from egeso_smc_ros.runs import analysis
from egeso_smc_ros.runs.bag import BagError, BagWriter, jazzy_typestore, read_bag, rosbags_qos

TS = jazzy_typestore()
JOINT_STATE = "sensor_msgs/msg/JointState"
#: The indices compared with the core (SimulationResult.summary has the same keys).
INDEX_KEYS = "IAE ISE ITAE ITSE control_ITAE overshoot_percent settling_time_s peak_abs_u".split()


def joint_state(ns: int, names: list[str], position=(), effort=()) -> bytes:
    T = TS.types
    msg = T[JOINT_STATE](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
            frame_id="",
        ),
        name=list(names),
        position=np.asarray(position, dtype=float),
        velocity=np.array([], dtype=float),
        effort=np.asarray(effort, dtype=float),
    )
    return bytes(TS.serialize_cdr(msg, JOINT_STATE))


def diagnostics(ns: int, name: str, values: dict[str, str]) -> bytes:
    T = TS.types
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=0,
        name=name,
        message="",
        hardware_id="",
        values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()],
    )
    msg = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
            frame_id="",
        ),
        status=[status],
    )
    return bytes(TS.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))


# ---------------------------------------------------------------- writer and reader
def test_round_trip_keeps_messages_stamps_and_metadata(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/measurement", JOINT_STATE, [rosbags_qos(True, True, 10)])
    writer.set_metadata("scenario", "slfm")
    for k in range(500):
        writer.write("/measurement", 10_000 - k, joint_state(k * 1_000_000, ["servo"], [0.5 * k], [1.0]))
    writer.close()
    contents = read_bag(tmp_path / "bag")
    assert not contents.truncated and contents.notes == []
    assert contents.metadata == {"scenario": "slfm"}
    assert contents.types == {"/measurement": JOINT_STATE}
    messages = contents.messages("measurement")  # found by its last name component
    assert len(messages) == 500
    # Header stamps, not the (here reversed) log times.
    assert sorted(m.stamp_ns for m in messages) == [k * 1_000_000 for k in range(500)]
    by_stamp = {m.stamp_ns: m.msg.position[0] for m in messages}
    assert by_stamp[123_000_000] == 61.5
    assert writer.counts == {"/measurement": 500}


def test_bag_decodes_with_an_independent_mcap_reader(tmp_path: Path) -> None:
    """Foxglove's own MCAP library reads our bag and decodes every message with the definitions
    the bag stores (what Foxglove and ``ros2 bag play`` rely on)."""
    from mcap import reader as mcap_reader  # in requirements.txt: fail, never skip
    from mcap_ros2 import decoder

    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/ground_truth", JOINT_STATE)
    writer.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    for k in range(300):
        writer.write("/ground_truth", k, joint_state(k * 1000, ["theta", "alpha"], [0.1 * k, -0.2 * k]))
        if k % 100 == 0:
            writer.write(
                "/diagnostics", k, diagnostics(k * 1000, "egeso_smc_ros: plant_simulator", {"k": str(k)})
            )
        if k == 150:
            writer.flush()  # two chunks
    writer.close()
    with open(tmp_path / "bag" / "bag.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert {t: (s.name, s.encoding) for t, s in schemas.items()} == {
            "/ground_truth": (JOINT_STATE, "ros2msg"),
            "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", "ros2msg"),
        }
        assert summary.statistics.message_count == 303
        positions, keys = [], []
        for _, channel, _, msg in reader.iter_decoded_messages():
            if channel.topic == "/ground_truth":
                assert list(msg.name) == ["theta", "alpha"]
                positions.append(list(msg.position))
            else:
                keys.append(msg.status[0].values[0].value)
    assert positions == [[0.1 * k, -0.2 * k] for k in range(300)]
    assert keys == ["0", "100", "200"]


def test_refuses_to_overwrite_unless_asked(tmp_path: Path) -> None:
    first = BagWriter(tmp_path / "bag")
    first.close()
    with pytest.raises(BagError, match=r"exists already; not overwriting"):
        BagWriter(tmp_path / "bag")
    BagWriter(tmp_path / "bag", overwrite=True).close()  # replaced
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "thesis.tex").write_text("precious")
    with pytest.raises(BagError, match="is not a bag; not removing it"):
        BagWriter(tmp_path / "notabag", overwrite=True)
    assert (tmp_path / "notabag" / "thesis.tex").read_text() == "precious"


def test_unwritable_output_path_is_named(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match=r"bag .*file/bag: cannot create .*file"):
        BagWriter(tmp_path / "file" / "bag")
    with pytest.raises(BagError, match="unknown 'zip'"):
        BagWriter(tmp_path / "b", storage="zip")


def test_sqlite3_storage_round_trip(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", storage="sqlite3")
    writer.add_topic("/setpoint", JOINT_STATE)
    for k in range(20):
        writer.write("/setpoint", k, joint_state(k, ["servo"], [0.1]))
    writer.close()
    assert list((tmp_path / "bag").glob("*.db3"))
    assert len(read_bag(tmp_path / "bag").messages("/setpoint")) == 20


def test_killed_recorder_bag_reads_up_to_the_last_flush(tmp_path: Path) -> None:
    """Cut the mcap file anywhere after a flush (what SIGKILL leaves, without metadata.yaml):
    every message flushed before the cut is read, none that was not yet written."""
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/ground_truth", JOINT_STATE)
    flushed: list[tuple[int, int]] = []  # (file size after the flush, messages written by then)
    written = 0
    for _ in range(5):
        for _k in range(700):
            writer.write("/ground_truth", written, joint_state(written, ["theta"], [written]))
            written += 1
        writer.flush()
        flushed.append((writer.writer.storage.bio.tell(), written))
    mcap = tmp_path / "bag" / "bag.mcap"
    data = mcap.read_bytes()
    rng = random.Random(7)
    cuts = [size for size, _ in flushed] + [rng.randrange(flushed[0][0], len(data)) for _ in range(8)]
    for i, cut in enumerate(cuts):
        killed = tmp_path / f"killed{i}"
        killed.mkdir()
        (killed / "killed.mcap").write_bytes(data[:cut])
        contents = read_bag(killed)
        count = len(contents.messages("/ground_truth"))
        lower = max((n for size, n in flushed if size <= cut), default=0)
        upper = min((n for size, n in flushed if size > cut), default=written)
        assert contents.truncated and any("not closed" in note for note in contents.notes)
        assert lower <= count <= upper, (cut, count, lower, upper)
        stamps = [m.stamp_ns for m in contents.messages("/ground_truth")]
        assert stamps == list(range(count)), "a truncated read must be a prefix"
    writer.close()


# ---------------------------------------------------------------- a bag as ros2 bag record writes it
def core_run(duration: float = 2.0, scenario: str = "slfm") -> tuple[SimulationResult, float]:
    sc = load_scenario(scenario)
    return simulate(sc.build_loop("proposed"), duration, sc.step, mode="sampled"), sc.step


def write_record_style_bag(path: Path, res: SimulationResult, step: float, scenario: str = "slfm") -> None:
    """The loop's topics with plain rosbags and the Jazzy types, receive times jittered and out
    of order with the stamps (as two processes' messages arrive), no custom metadata."""
    names = list(load_scenario(scenario).plant.state_names)
    rng = random.Random(3)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = {
            topic: writer.add_connection(topic, msgtype, typestore=TS)
            for topic, msgtype in (
                ("/ground_truth", JOINT_STATE),
                ("/setpoint", JOINT_STATE),
                ("/command", JOINT_STATE),
                ("/estimate", JOINT_STATE),
                ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
            )
        }
        base = 1_800_000_000_000_000_000  # receive times: wall clock, unrelated to the stamps
        period = round(step * 1e9)
        for k, t in enumerate(res.t):
            ns = round(t / step) * period
            u_prev = res.u[k - 1] if k else 0.0
            truth = [*res.x[k], res.d[k], res.w[k], u_prev]
            est = [*res.x_hat[k], res.d_hat[k]]
            for topic, data in (
                ("/ground_truth", joint_state(ns, [*names, "d", "w", "u_prev"], truth)),
                ("/setpoint", joint_state(ns, ["servo"], [res.r[k]])),
                ("/command", joint_state(ns, ["motor"], effort=[res.u[k]])),
                ("/estimate", joint_state(ns, [f"{n}_hat" for n in names] + ["d_hat"], est)),
            ):
                writer.write(conn[topic], base + k * period + rng.randrange(-3 * period, 3 * period), data)
        end = round(res.t[-1] / step) * period
        status = {"scenario": scenario, "timing": "lockstep", "steps": str(len(res.t) - 1)}
        writer.write(conn["/diagnostics"], base, diagnostics(end, "egeso_smc_ros: plant_simulator", status))
        controller = {"controller": "proposed"}
        writer.write(conn["/diagnostics"], base, diagnostics(end, "egeso_smc_ros: controller", controller))


def test_independent_bag_gives_the_core_indices(tmp_path: Path) -> None:
    res, step = core_run()
    write_record_style_bag(tmp_path / "bag", res, step)
    sc = load_scenario("slfm")
    truth = res.summary(sc.transient_end)
    run = analysis.analyze_bag(tmp_path / "bag")
    assert run.scenario.name == "slfm" and run.controller == "proposed" and run.timing == "lockstep"
    assert run.label == sc.label("proposed")
    assert not run.truncated and run.notes == []
    np.testing.assert_array_equal(run.run.t, res.t)
    for key in INDEX_KEYS:
        assert math.isclose(run.indices[key], truth[key], rel_tol=0, abs_tol=1e-9), key
    assert run.indices["peak_abs_alpha"] == pytest.approx(np.max(np.abs(res.x[:, 1])), abs=1e-12)
    # Estimation errors: a second computation straight from the core's arrays.
    for i, name in enumerate(["theta", "alpha", "theta_dot", "alpha_dot"]):
        expected = np.sqrt(np.mean((res.x_hat[:, i] - res.x[:, i]) ** 2))
        assert run.indices[f"estimation_rms_{name}"] == pytest.approx(expected, rel=1e-12)
    assert run.indices["estimation_rms_d"] == pytest.approx(
        np.sqrt(np.mean((res.d_hat - res.d) ** 2)), rel=1e-12
    )


def write_hardware_bag(
    path: Path, res: SimulationResult, step: float, efforts: bool = True, stray: float | None = None
) -> None:
    """A bag as the hardware bridge's loop records it (no ground truth) of the core's run ``res``:
    measurement (with the voltage held as effort, if ``efforts``), setpoint, command (and, with
    ``stray``, a second publisher's voltage at every stamp, after the controller's), joint_states."""
    period = round(step * 1e9)
    topics = ("/measurement", "/setpoint", "/command", "/joint_states")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = {t: writer.add_connection(t, JOINT_STATE, typestore=TS) for t in topics}
        for k in range(len(res.t)):
            ns = k * period
            u_prev = [res.u[k - 1] if k else 0.0] if efforts else []
            writer.write(conn["/measurement"], ns, joint_state(ns, ["servo"], [res.y[k]], u_prev))
            writer.write(conn["/setpoint"], ns, joint_state(ns, ["servo"], [res.r[k]]))
            writer.write(conn["/command"], ns, joint_state(ns, ["motor"], effort=[res.u[k]]))
            if stray is not None:
                writer.write(conn["/command"], ns + 1, joint_state(ns, ["motor"], effort=[stray]))
            writer.write(conn["/joint_states"], ns, joint_state(ns, ["servo", "tip"], res.x[k, :2]))


def test_sensor_only_bag_gives_the_core_indices(tmp_path: Path) -> None:
    """A hardware bag has no ground truth: y from measurement, alpha from joint_states."""
    res, step = core_run()
    write_hardware_bag(tmp_path / "hw", res, step)
    run = analysis.analyze_bag(tmp_path / "hw", scenario="slfm")
    truth = res.summary(load_scenario("slfm").transient_end)
    assert any("no ground_truth" in note for note in run.notes)
    for key in INDEX_KEYS:
        assert math.isclose(run.indices[key], truth[key], rel_tol=0, abs_tol=1e-9), key
    assert run.indices["peak_abs_alpha"] == pytest.approx(np.max(np.abs(res.x[:, 1])), abs=1e-12)
    assert not any(key.startswith("estimation_rms") for key in run.indices)


@pytest.mark.parametrize("efforts", [True, False])
def test_a_hardware_bag_takes_u_as_applied_whatever_published_command(tmp_path: Path, efforts: bool) -> None:
    """A stray publisher's commands in the bag (refused by the bridge, recorded all the same):
    with measurement's effort (the voltage held) the indices are the core's; without it u comes
    from command, says so, and the stray values count."""
    res, step = core_run()
    write_hardware_bag(tmp_path / "hw", res, step, efforts, stray=-3.0)
    run = analysis.analyze_bag(tmp_path / "hw", scenario="slfm")
    truth = res.summary(load_scenario("slfm").transient_end)
    assert f"command holds several voltages at {len(res.t)} stamps (more than one publisher)" in run.notes
    if efforts:
        np.testing.assert_array_equal(run.run.u[:-1], res.u[:-1])
        assert run.run.u[-1] == res.u[-2]  # the last command is ambiguous: the voltage held before
        for key in INDEX_KEYS:
            if key != "control_ITAE":  # its last sample is the one above
                assert math.isclose(run.indices[key], truth[key], rel_tol=0, abs_tol=1e-9), key
    else:
        assert "u from command (no finite effort in measurement)" in run.notes
        assert np.all(run.run.u == -3.0)  # the last message of each stamp: the stray's


def test_cli_table_markdown_csv_json_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    res, step = core_run(1.0)
    write_record_style_bag(tmp_path / "a", res, step)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    out = tmp_path / "out"
    args = ["--csv", str(out / "t.csv"), "--markdown", str(out / "t.md"), "--json", str(out / "r.json")]
    code = analyze.main([str(tmp_path / "a"), str(tmp_path / "b"), *args, "--plots", str(out / "fig")])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "IAE / Proposed (a)" in printed  # ratios to the first bag
    csv_lines = (out / "t.csv").read_text().splitlines()
    assert csv_lines[0].startswith("bag,controller,IAE,ISE,ITAE,ITSE,control_ITAE")
    assert len(csv_lines) == 3
    assert all(line.endswith("1.0,1.0,1.0,1.0,1.0") for line in csv_lines[1:])
    md = (out / "t.md").read_text()
    assert md.count("\n| Proposed") == 4 and "peak \\|alpha\\| rad" in md
    report = json.loads((out / "r.json").read_text())
    assert len(report["bags"]) == 2 and report["table"]["baseline"].startswith("Proposed")
    figures = sorted(p.name for p in (out / "fig").glob("*.png"))
    for name in ("a_theta.png", "a_alpha.png", "a_voltage.png", "a_states.png", "a_disturbance.png"):
        assert name in figures
    assert {"compare_theta.png", "compare_alpha.png", "compare_voltage.png"} <= set(figures)
    assert all((out / "fig" / f).stat().st_size > 10_000 for f in figures)


# ---------------------------------------------------------------- bad input
def test_bad_bags_get_one_clear_line_each(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "corrupt.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not a bag" * 10)
    empty = tmp_path / "empty"
    empty_writer = BagWriter(empty)  # a closed bag with a topic and no message
    empty_writer.add_topic("/measurement", JOINT_STATE)
    empty_writer.close()
    no_loop = tmp_path / "no_loop"
    writer = BagWriter(no_loop)
    writer.add_topic("/chatter", JOINT_STATE)
    writer.write("/chatter", 1, joint_state(1, ["a"], [1.0]))
    writer.close()
    cases = {
        tmp_path / "missing": "no such file or folder",
        corrupt: "cannot be read",
        garbage: "not an mcap file",
        empty: "empty (no messages)",
        no_loop: "no ground_truth or measurement messages (topics: /chatter)",
    }
    for path, expected in cases.items():
        code = analyze.main([str(path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, (path, err)
        assert len(err) == 1 and str(path) in err[0] and expected in err[0], err


def test_mixed_scenarios_refuse_the_table_but_keep_the_bags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res, step = core_run(0.5)
    write_record_style_bag(tmp_path / "slfm_bag", res, step)
    other, other_step = core_run(0.5, "example2")
    write_record_style_bag(tmp_path / "example2_bag", other, other_step, scenario="example2")
    code = analyze.main([str(tmp_path / "slfm_bag"), str(tmp_path / "example2_bag")])
    captured = capsys.readouterr()
    assert code == 1  # both analysed, no table
    assert f"{tmp_path / 'slfm_bag'}: slfm / Proposed" in captured.out
    assert f"{tmp_path / 'example2_bag'}: example2 / Proposed" in captured.out
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "bags of different scenarios cannot share a table" in err[0], err
    assert "slfm_bag: slfm" in err[0] and "example2_bag: example2" in err[0]
    # A scenario forced on a bag it does not fit is refused, naming both.
    code = analyze.main([str(tmp_path / "slfm_bag"), "--scenario", "example2"])
    err = capsys.readouterr().err
    assert code == 2 and "do not fit scenario example2" in err, err


def test_unknown_baseline_and_scenario(tmp_path: Path) -> None:
    res, step = core_run(0.5)
    write_record_style_bag(tmp_path / "a", res, step)
    with pytest.raises(analysis.AnalysisError, match="--baseline 'nope': no such bag"):
        analysis.comparison([analysis.analyze_bag(tmp_path / "a")], "nope")
    with pytest.raises(analysis.AnalysisError, match="scenario 'nowhere'"):
        analysis.analyze_bag(tmp_path / "a", scenario="nowhere")


def test_topic_lookup_prefers_the_root_then_a_unique_namespaced_match() -> None:
    from egeso_smc_ros.runs.bag import BagContents, BagMessage

    def one(k: int) -> list[BagMessage]:
        return [BagMessage(k, k, None)]

    topics = {"/joint_states": one(1), "/driver/joint_states": one(2), "/arm1/measurement": one(3)}
    contents = BagContents(Path("bag"), topics=topics)
    assert contents.messages("joint_states") == topics["/joint_states"]  # not ambiguous: the root's
    assert contents.messages("/driver/joint_states") == topics["/driver/joint_states"]
    assert contents.messages("measurement") == topics["/arm1/measurement"]
    assert contents.messages("setpoint") == []
    two = BagContents(Path("bag"), topics={"/a/command": one(1), "/b/command": one(2)})
    assert two.messages("command") == []  # two loops in one bag: refuse to guess


def test_topics_none_of_which_the_bag_holds_read_nothing(tmp_path: Path) -> None:
    """rosbags' messages() reads every topic for an empty connection list: not read_bag."""
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/measurement", JOINT_STATE, [rosbags_qos(True, True, 10)])
    writer.write("/measurement", 1, joint_state(1, ["servo"], [0.5], [1.0]))
    writer.close()
    contents = read_bag(tmp_path / "bag", topics=("command",))
    assert contents.topics == {} and contents.messages("command") == []
