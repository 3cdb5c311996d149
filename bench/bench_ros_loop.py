"""Benchmark of the closed loop over ROS: process layouts side by side, against the floor.

Measures, in one run and in an isolated DDS domain:

- the floor: median round trip of a reliable sensor_msgs/JointState ping-pong between two nodes
  in one process on rclpy's EventsExecutor (the reference), beside the same on the
  SingleThreadedExecutor and with serialized bytes (raw, what the loop nodes send);
- lockstep SLFM (14 s of sim time): samples per second and wall time per sample for each
  process layout (``single``: the four loop nodes and the recorder in one process; ``composed``:
  the recorder in a process of its own; ``separate``: one process per node, the ``ros2 run``
  route), without and with the recorder, as multiples of the floor (rows without a recorder:
  nothing outside the loop takes its samples);
- real time at 1 kHz: missed periods, latency from publishing a measurement to the command's
  arrival at the plant (p50, p99, max), CPU of each process, and the IAE against the core's
  sampled-data loop over the same horizon.

Usage::

    python bench/bench_ros_loop.py [--lockstep-duration S] [--realtime-duration S]
        [--layouts single,composed,separate] [--no-recorder-rows] [--quick]
    python bench/bench_ros_loop.py --wake-latency --quick   # PM QoS request off/on, side by side
    python bench/bench_ros_loop.py --compare garbage_collection=true,false   # any loop parameter

Run it on an otherwise idle machine: every other process competes for the same two cores.
Targets, for the loop nodes in one process: lockstep single + recorder <= 2 x floor per sample,
composed + recorder <= 3 x; separate + recorder <= 12 x floor; real time + recorder: < 0.05 %
missed periods, latency p99 < 0.7 ms, IAE within 0.5 % of the core's, and single + recorder at
no more than 25 % of a core. Each layout that shares a process (``single``, ``composed``) also
runs with intra-process delivery off (``intra_process: false``, every delivery over DDS), the
rows labelled "intra off", beside the same rows on.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from domain_coordinator import domain_id

from egeso_smc_ros.core.metrics import performance_indices
from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import simulate
from egeso_smc_ros.nodes.scheduling import CPU_DMA_LATENCY, cpu_wake_latency_now
from egeso_smc_ros.runs.closed_loop import LAYOUTS, run_closed_loop


# ---------------------------------------------------------------- the floor
def _median_round_trip(
    executor: Any,
    node: Any,
    publisher: Any,
    payload: object,
    pong_topic: str,
    qos: Any,
    raw: bool,
    round_trips: int,
) -> float:
    """Median round trip [s]: ``payload`` out on ``publisher``, the answer back on
    ``pong_topic``, the next sent from the answer's callback, once both ends are matched; the
    first 100 left out (warm-up)."""
    times: list[float] = []
    sent = [0.0]

    def send() -> None:
        sent[0] = time.perf_counter()
        publisher.publish(payload)

    def on_pong(_msg: object) -> None:
        times.append(time.perf_counter() - sent[0])
        if len(times) < round_trips:
            send()

    subscription = node.create_subscription(publisher.msg_type, pong_topic, on_pong, qos, raw=raw)
    executor.add_node(node)
    end = time.monotonic() + 30.0
    while time.monotonic() < end and not (
        publisher.get_subscription_count() > 0 and subscription.get_publisher_count() > 0
    ):
        executor.spin_once(timeout_sec=0.01)
    send()
    end = time.monotonic() + 60.0
    while len(times) < round_trips and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    return statistics.median(times[100:]) if len(times) > 200 else float("nan")


def ping_pong(executor_kind: str, raw: bool, round_trips: int = 3000) -> float:
    """Median round trip [s] of a reliable JointState ping-pong between two nodes in this
    process on one executor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    ping = Node("bench_ping", context=context, start_parameter_services=False)
    pong = Node("bench_pong", context=context, start_parameter_services=False)
    executor = (EventsExecutor if executor_kind == "events" else SingleThreadedExecutor)(context=context)
    try:
        pub_ping = ping.create_publisher(JointState, "bench_ping", qos)
        pub_pong = pong.create_publisher(JointState, "bench_pong", qos)
        msg = JointState(name=["servo"], position=[0.5])
        payload = serialize_message(msg) if raw else msg
        pong.create_subscription(JointState, "bench_ping", pub_pong.publish, qos, raw=raw)
        executor.add_node(pong)
        return _median_round_trip(executor, ping, pub_ping, payload, "bench_pong", qos, raw, round_trips)
    finally:
        executor.shutdown()
        ping.destroy_node()
        pong.destroy_node()
        rclpy.try_shutdown(context=context)


PONG = """
import sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init(args=[])
node = Node("bench_xpong", start_parameter_services=False)
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "bench_xpong", qos)
node.create_subscription(JointState, "bench_xping", pub.publish, qos, raw=True)
executor = EventsExecutor()
executor.add_node(node)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.1)
"""


@contextlib.contextmanager
def _beside_a_child(name: str) -> Iterator[tuple[Any, Any, Any, bytes, Any]]:
    """A node on an EventsExecutor in this process, a reliable publisher of a serialized
    JointState on ``bench_xping`` and a child process answering it (``PONG``): yields
    (node, executor, publisher, payload, qos); the child is killed and the context shut down
    after."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    child = subprocess.Popen([sys.executable, "-c", PONG, "90"])
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = Node(name, context=context, start_parameter_services=False)
    executor = EventsExecutor(context=context)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        publisher = node.create_publisher(JointState, "bench_xping", qos)
        payload = serialize_message(JointState(name=["servo"], position=[0.5]))
        yield node, executor, publisher, payload, qos
    finally:
        child.kill()
        child.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def cross_process_ping_pong(round_trips: int = 3000) -> float:
    """Median round trip [s] of a reliable serialized JointState ping-pong between this process
    and a child (each on an EventsExecutor): the floor of one delivery out and one back across
    processes, what the ``separate`` layout pays on each of its hops."""
    with _beside_a_child("bench_xping") as (node, executor, publisher, payload, qos):
        return _median_round_trip(executor, node, publisher, payload, "bench_xpong", qos, True, round_trips)


def cross_process_publish(publishes: int = 3000) -> float:
    """Median time [s] the publishing thread spends in one reliable publication of a serialized
    JointState that a subscription in another process takes: what each recorded message costs the
    loop's thread when the recorder is in a process of its own (``composed`` + recorder)."""
    with _beside_a_child("bench_xpublish") as (node, executor, publisher, payload, _):
        executor.add_node(node)
        end = time.monotonic() + 30.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        times = []
        for _ in range(publishes):
            start = time.perf_counter()
            publisher.publish(payload)
            times.append(time.perf_counter() - start)
            executor.spin_once(timeout_sec=0)  # the acknowledgements, as the loop's executor takes them
        return statistics.median(times[100:])


def recorded_per_sample(bag: Path, steps: float) -> float:
    """Messages a sample the recorder took on the loop's topics (not /diagnostics)."""
    from egeso_smc_ros.runs.bag import read_bag

    topics = read_bag(bag).topics
    return sum(len(messages) for topic, messages in topics.items() if topic != "/diagnostics") / steps


#: A process of its own that spins an empty 1 kHz timer on the EventsExecutor and prints the
#: share of a core it used: the least a 1 kHz rclpy process costs here, whatever its loop does.
TIMER_FLOOR = """
import sys, time, rclpy
from rclpy.clock import Clock, ClockType
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future
rclpy.init()
node = Node("bench_timer_floor", start_parameter_services=False)
executor = EventsExecutor()
executor.add_node(node)
node.create_timer(0.001, lambda: None, clock=Clock(clock_type=ClockType.STEADY_TIME))
never, start, cpu = Future(), time.monotonic(), time.process_time()
while time.monotonic() - start < float(sys.argv[1]):
    executor.spin_until_future_complete(never, timeout_sec=0.1)
print(100.0 * (time.process_time() - cpu) / (time.monotonic() - start))
"""


def timer_floor_cpu(seconds: float = 5.0) -> float:
    """Percent of a core an empty 1 kHz EventsExecutor timer costs, in a process of its own."""
    out = subprocess.run([sys.executable, "-c", TIMER_FLOOR, str(seconds)], capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


@contextlib.contextmanager
def wake_latency_request(seconds: float) -> Iterator[str]:
    """Hold the kernel's PM QoS CPU wake-up latency at ``seconds`` (negative: hold nothing) while
    inside, as the loop nodes' ``cpu_wake_latency`` does; yields what is in force, as text."""
    fd = None
    if seconds >= 0:
        try:
            fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY)
            os.write(fd, struct.pack("=i", round(seconds * 1e6)))
        except OSError as exc:
            print(f"  (cannot hold the wake-up latency: {CPU_DMA_LATENCY}: {exc.strerror})")
    try:
        now = cpu_wake_latency_now()
        yield "unknown" if now is None else f"{now} us"
    finally:
        if fd is not None:
            os.close(fd)


# ---------------------------------------------------------------- loop runs
def lockstep_row(
    args: argparse.Namespace,
    layout: str,
    bag: Path | None,
    floor: float,
    label: str | None = None,
    overrides: dict[str, object] | None = None,
) -> dict[str, float]:
    run = run_closed_loop(
        args.scenario,
        args.controller,
        "lockstep",
        args.lockstep_duration,
        bag=bag,
        layout=layout,
        watch_samples=False,
        loop_overrides=overrides,
    )
    per_sample = run.loop["run_wall_s"] / run.loop["steps"]
    row = {"per_sample_s": per_sample, "rate": 1.0 / per_sample, "ratio": per_sample / floor}
    row["steps"] = run.loop["steps"]
    label = label or f"{layout}{' + recorder' if bag else ''}"
    print(
        f"  {label:<22} {run.loop['steps']:>6.0f} steps in {run.loop['run_wall_s']:6.2f} s: "
        f"{row['rate']:7.0f} samples/s, {per_sample * 1e6:7.1f} us a sample = {row['ratio']:5.1f} x floor"
        f"   cpu: {_cpu(run.loop)}",
        flush=True,
    )
    return row


def realtime_row(
    args: argparse.Namespace,
    layout: str,
    bag: Path | None,
    core_iae: float,
    label: str | None = None,
    overrides: dict[str, object] | None = None,
) -> dict[str, float]:
    run = run_closed_loop(
        args.scenario,
        args.controller,
        "realtime",
        args.realtime_duration,
        bag=bag,
        layout=layout,
        watch_samples=False,
        loop_overrides=overrides,
    )
    loop = run.loop
    # The IAE needs the samples: from the bag where there is one.
    iae = performance_indices(run.t, run.y - run.r, run.u)["IAE"] if bag else float("nan")
    missed = 100.0 * loop["missed"] / max(loop["steps"], 1.0)
    late = 100.0 * loop.get("late_commands", float("nan")) / max(loop["steps"], 1.0)
    peak_alpha = float(np.max(np.abs(run.x[:, 1]))) if bag and run.x.shape[1] > 1 else float("nan")
    loop_cpu = [v for k, v in loop.items() if k.startswith("cpu_percent_") and "plant_simulator" in k]
    row = {
        "missed_percent": missed,
        "cpu_percent": loop_cpu[0] if loop_cpu else float("nan"),  # the loop nodes' process
        "p99_s": loop["latency_p99_s"],
        "late_percent": late,
        "iae_ratio": iae / core_iae,
        "peak_alpha": peak_alpha,
    }
    label = label or f"{layout}{' + recorder' if bag else ''}"
    print(
        f"  {label:<22} {loop['steps']:>6.0f} periods, missed {loop['missed']:4.0f} = {missed:5.2f} %, "
        f"late commands {late:5.2f} %, "
        f"latency p50 {loop['latency_p50_s'] * 1e3:5.3f} p99 {loop['latency_p99_s'] * 1e3:5.3f} "
        f"max {loop['latency_max_s'] * 1e3:6.3f} ms, IAE {iae:.5f} = {row['iae_ratio']:.4f} x core,"
        f" peak |alpha| {peak_alpha:.4f} rad"
        f"   cpu: {_cpu(loop)}",
        flush=True,
    )
    return row


#: The rows with intra-process delivery off (nodes/intra_process.py), beside the same rows on.
INTRA_OFF = "intra off"
OFF: dict[str, object] = {"intra_process": False}
OFF_LABEL = "%s + rec, intra off"
LOOP_PROCESS = "+".join(("plant_simulator", "observer", "controller", "reference_generator"))


def _cpu(loop: dict[str, float]) -> str:
    parts = []
    for key, value in loop.items():
        if key.startswith("cpu_percent_"):
            name = key.removeprefix("cpu_percent_").replace(LOOP_PROCESS, "loop")
            parts.append(f"{name} {value:.0f} %")
    return ", ".join(parts)


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def burners(n: int, seconds: float) -> list[subprocess.Popen[bytes]]:
    """``n`` processes that burn a CPU each, ending by themselves after ``seconds``."""
    code = f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end: pass\n"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def stress_rows(args: argparse.Namespace, tmp: Path, core: object, core_iae: float) -> int:
    """Real time at 1 kHz with the recorder, for each layout of ``args.layouts``: no stress and
    ``args.stress`` burners, each with normal scheduling (thread_priority 0) and the default
    real-time scheduling."""
    core_alpha = float(np.max(np.abs(core.x[:, 1])))  # type: ignore[attr-defined]
    layouts = [name for name in args.layouts.split(",") if name]
    print(
        f"\nreal time at 1 kHz, {args.realtime_duration:g} s, with the recorder"
        f" (core: peak |alpha| {core_alpha:.4f} rad)"
    )
    rows = {}
    for layout in layouts:
        for stress in (0, args.stress):
            for realtime in (False, True):
                label = f"{layout}, {stress} burners, {'SCHED_FIFO 50' if realtime else 'normal'}"
                procs = burners(stress, args.realtime_duration + 40.0)
                try:
                    overrides = None if realtime else {"thread_priority": 0}
                    bag = tmp / f"stress_{layout}_{stress}_{int(realtime)}"
                    rows[layout, stress, realtime] = realtime_row(
                        args, layout, bag, core_iae, label, overrides
                    )
                finally:
                    for p in procs:
                        p.kill()
                        p.wait()
    for layout in layouts:
        row = rows[layout, args.stress, True]
        missed, p99 = row["missed_percent"], row["p99_s"] * 1e3
        iae_dev, alpha_dev = abs(row["iae_ratio"] - 1.0), abs(row["peak_alpha"] / core_alpha - 1.0)
        print(f"\ntargets ({layout}, {args.stress} burners, real-time scheduling)")
        print(f"  missed < 0.5 %: {missed:.3f} % ({_verdict(missed < 0.5)})")
        print(f"  latency p99 < 2 ms: {p99:.3f} ms ({_verdict(p99 < 2.0)})")
        print(f"  IAE within 5 % of the core's: {100 * iae_dev:.2f} % ({_verdict(iae_dev <= 0.05)})")
        print(
            f"  peak |alpha| within 10 % of the core's: {100 * alpha_dev:.2f} %"
            f" ({_verdict(alpha_dev <= 0.10)})"
        )
    return 0


def command_source_rows(args: argparse.Namespace, tmp: Path, floor: float, core_iae: float) -> int:
    """Lockstep and real time (with the recorder) for each layout of ``args.layouts``, with the
    one-command-source check (the default: command taken with its publisher GID beside a
    doorbell subscription) and without it, interleaved twice: what the check costs."""
    layouts = [name for name in args.layouts.split(",") if name]
    lock: dict[tuple[str, bool], list[float]] = {}
    for repeat in range(2):
        print(f"\nlockstep, {args.lockstep_duration:g} s of sim time, with the recorder (round {repeat + 1})")
        for layout in layouts:
            for check in (True, False):
                label = f"{layout}, {'one source' if check else 'check off'}"
                bag = tmp / f"source_lock_{layout}_{int(check)}_{repeat}"
                row = lockstep_row(args, layout, bag, floor, label, {"single_command_source": check})
                lock.setdefault((layout, check), []).append(row["per_sample_s"])
    print(f"\nreal time at 1 kHz, {args.realtime_duration:g} s, with the recorder")
    for layout in layouts:
        for check in (True, False):
            label = f"{layout}, {'one source' if check else 'check off'}"
            bag = tmp / f"source_rt_{layout}_{int(check)}"
            realtime_row(args, layout, bag, core_iae, label, {"single_command_source": check})
    print("\ncost of the check, lockstep wall time per sample (best of 2)")
    for layout in layouts:
        on, off = min(lock[layout, True]), min(lock[layout, False])
        print(f"  {layout}: {on * 1e6:.1f} us vs {off * 1e6:.1f} us without = {on / off:.3f} x")
    return 0


def wake_latency_rows(args: argparse.Namespace, tmp: Path, core_iae: float) -> int:
    """The CPU wake-up latency not asked (-1) and asked at 0 (the real-time default), side by
    side, twice in alternation: the floors in one process and across processes, then lockstep
    and real time with the recorder for each of ``args.layouts``, every node asking the same."""
    layouts = [name for name in args.layouts.split(",") if name]
    best: dict[tuple[str, float], float] = {}
    for repeat in range(2):
        for latency in (-1.0, 0.0):
            with wake_latency_request(latency) as in_force:
                asked = "not asked" if latency < 0 else f"{latency * 1e6:.0f} us asked"
                print(f"\nwake-up latency {asked} (in force: {in_force}), round {repeat + 1}")
                floor, cross = ping_pong("events", raw=False), cross_process_ping_pong()
                print(f"  floor {floor * 1e6:.1f} us; across processes (raw) {cross * 1e6:.1f} us")
                overrides = {"cpu_wake_latency": latency}
                for layout in layouts:
                    bag = tmp / f"wake_lock_{layout}_{latency:g}_{repeat}"
                    row = lockstep_row(args, layout, bag, floor, f"lockstep {layout} + rec", overrides)
                    key = (layout, latency)
                    best[key] = min(best.get(key, float("inf")), row["ratio"])
                for layout in layouts:
                    bag = tmp / f"wake_rt_{layout}_{latency:g}_{repeat}"
                    realtime_row(args, layout, bag, core_iae, f"real time {layout} + rec", overrides)
    print("\nlockstep with the recorder, x its own run's floor (best of 2): not asked -> 0 us")
    for layout in layouts:
        print(f"  {layout}: {best[layout, -1.0]:.1f} x -> {best[layout, 0.0]:.1f} x")
    return 0


def compare_rows(args: argparse.Namespace, tmp: Path, core_iae: float) -> int:
    """``--compare PARAMETER=A,B``: real time with the recorder, A and B alternated three times,
    then the missed periods and CPU of each value, run by run."""
    import yaml

    name, _, values_text = args.compare.partition("=")
    values = [yaml.safe_load(v) for v in values_text.split(",")]
    if not name or len(values) != 2:
        raise SystemExit(f"--compare: expected PARAMETER=A,B, got {args.compare!r}")
    rows: dict[tuple[str, int], list[dict[str, float]]] = {}
    for repeat in range(3):
        for index, value in enumerate(values):
            print(f"\n{name} = {value!r}, round {repeat + 1}")
            for layout in [n for n in args.layouts.split(",") if n]:
                bag = tmp / f"compare_{layout}_{index}_{repeat}"
                row = realtime_row(args, layout, bag, core_iae, f"{layout} + rec", {name: value})
                rows.setdefault((layout, index), []).append(row)
    print(f"\nmissed periods (%), run by run, {name}: {values[0]!r} -> {values[1]!r}")
    for (layout, index), runs in sorted(rows.items()):
        cells = ", ".join(f"{r['missed_percent']:.3f}" for r in runs)
        print(f"  {layout:<10} {values[index]!r:<8} {cells}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="slfm")
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--lockstep-duration", type=float, default=14.0)
    parser.add_argument("--realtime-duration", type=float, default=60.0)
    parser.add_argument(
        "--layouts", default=None, help="comma-separated process layouts (default: all; single with --stress)"
    )
    parser.add_argument("--no-recorder-rows", action="store_true", help="only the rows without a recorder")
    parser.add_argument("--quick", action="store_true", help="3 s lockstep, 10 s real time")
    parser.add_argument(
        "--stress",
        type=int,
        default=0,
        metavar="N",
        help="instead of the layout rows: real time with the recorder (each of --layouts, default "
        "single) without and with N CPU burners, each with normal and with real-time scheduling",
    )
    parser.add_argument(
        "--command-source",
        action="store_true",
        help="instead of the layout rows: each of --layouts (default single,separate) with the "
        "one-command-source check and without, side by side",
    )
    parser.add_argument(
        "--compare",
        metavar="PARAMETER=A,B",
        help="instead of the layout rows: real time with the recorder, each of --layouts (default "
        "single), every loop node given PARAMETER=A, then B, in three alternating rounds "
        "(e.g. garbage_collection=true,false)",
    )
    parser.add_argument(
        "--wake-latency",
        action="store_true",
        help="instead of the layout rows: each of --layouts (default single,separate) with the CPU "
        "wake-up latency not asked and asked at 0 (PM QoS), side by side",
    )
    args = parser.parse_args()
    if args.quick:
        args.lockstep_duration, args.realtime_duration = 3.0, 10.0
    if args.layouts is None:
        args.layouts = (
            "single"
            if args.stress
            else "single,separate"
            if args.command_source or args.wake_latency
            else "single"
            if args.compare
            else ",".join(LAYOUTS)
        )
    layouts = [name for name in args.layouts.split(",") if name]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    print(
        f"{args.scenario}/{args.controller} on {os.cpu_count()} cores, load average at start "
        f"{os.getloadavg()[0]:.2f}; layouts {', '.join(layouts)}; CPU wake-up latency in force: "
        f"{cpu_wake_latency_now()} us (real-time loop nodes ask 0 while they run)"
    )
    start = time.monotonic()
    sc = load_scenario(args.scenario)
    core_t0 = time.perf_counter()
    core = simulate(sc.build_loop(args.controller), args.realtime_duration, sc.step, mode="sampled")
    core_per_sample = (time.perf_counter() - core_t0) / len(core.t)
    core_iae = performance_indices(core.t, core.e, core.u)["IAE"]
    with domain_id() as domain, tempfile.TemporaryDirectory(prefix="egeso_bench_") as tmp:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        print("\nfloor: reliable JointState ping-pong, two nodes in one process, median round trip")
        floors = {
            "EventsExecutor, message objects (the floor)": ping_pong("events", raw=False),
            "SingleThreadedExecutor, message objects": ping_pong("single", raw=False),
            "EventsExecutor, serialized bytes (raw)": ping_pong("events", raw=True),
            "two processes, EventsExecutors, serialized bytes": cross_process_ping_pong(),
        }
        floor = floors["EventsExecutor, message objects (the floor)"]
        for label, value in floors.items():
            print(f"  {label:<45} {value * 1e6:7.1f} us = {value / floor:4.2f} x floor")
        print(f"  core sampled-data loop alone (no ROS): {core_per_sample * 1e6:.1f} us a sample")
        publish_out = cross_process_publish()
        print(
            f"  one reliable publication taken in another process (the publisher's time): "
            f"{publish_out * 1e6:.1f} us"
        )
        timer_cpu = timer_floor_cpu()
        print(f"  an empty 1 kHz timer on the EventsExecutor, a process alone: {timer_cpu:.1f} % of a core")

        if args.stress:
            return stress_rows(args, Path(tmp), core, core_iae)
        if args.command_source:
            return command_source_rows(args, Path(tmp), floor, core_iae)
        if args.compare:
            return compare_rows(args, Path(tmp), core_iae)
        if args.wake_latency:
            return wake_latency_rows(args, Path(tmp), core_iae)
        recorder_options = [False] if args.no_recorder_rows else [False, True]
        print(f"\nlockstep, {args.lockstep_duration:g} s of sim time")
        lock: dict[tuple[str, bool], dict[str, float]] = {}
        for layout in layouts:
            for with_bag in recorder_options:
                bag = Path(tmp) / f"lockstep_{layout}" if with_bag else None
                lock[layout, with_bag] = lockstep_row(args, layout, bag, floor)
            if layout != "separate" and True in recorder_options:  # intra-process delivery off
                bag = Path(tmp) / f"lockstep_{layout}_intra_off"
                lock[layout, INTRA_OFF] = lockstep_row(args, layout, bag, floor, OFF_LABEL % layout, OFF)
        composed_recorded = (
            recorded_per_sample(Path(tmp) / "lockstep_composed", lock["composed", True]["steps"])
            if ("composed", True) in lock
            else float("nan")
        )
        print(f"\nreal time at 1 kHz, {args.realtime_duration:g} s")
        rt: dict[tuple[str, bool], dict[str, float]] = {}
        for layout in layouts:
            for with_bag in recorder_options:
                bag = Path(tmp) / f"realtime_{layout}" if with_bag else None
                rt[layout, with_bag] = realtime_row(args, layout, bag, core_iae)
            if layout != "separate" and True in recorder_options:
                bag = Path(tmp) / f"realtime_{layout}_intra_off"
                rt[layout, INTRA_OFF] = realtime_row(args, layout, bag, core_iae, OFF_LABEL % layout, OFF)

    print("\ntargets (loop nodes in one process: `single` has the recorder in it, `composed` beside it)")
    for layout, bound in (("single", 2.0), ("composed", 3.0)):
        if (layout, True) in lock:
            ratio = lock[layout, True]["ratio"]
            off = lock.get((layout, INTRA_OFF), {}).get("ratio", float("nan"))
            print(
                f"  lockstep {layout} + recorder <= {bound:g} x floor: {ratio:.1f} x "
                f"({_verdict(ratio <= bound)}; intra-process delivery off: {off:.1f} x)"
            )
    if ("composed", True) in lock and ("composed", False) in lock:
        # The recorder in its own process takes every loop topic: each message is a reliable
        # publication to another process on the loop's thread, on top of the loop without it.
        per = composed_recorded
        least = lock["composed", False]["per_sample_s"] + per * publish_out
        print(
            f"    composed + recorder can cost no less than composed alone + {per:.1f} recorded messages"
            f" a sample x {publish_out * 1e6:.1f} us = {least / floor:.1f} x floor"
        )
    if ("separate", True) in lock:
        ratio = lock["separate", True]["ratio"]
        print(f"  lockstep separate + recorder <= 12 x floor: {ratio:.1f} x ({_verdict(ratio <= 12.0)})")
    for layout in ("single", "composed"):
        if (layout, True) in rt:
            row, off = rt[layout, True], rt.get((layout, INTRA_OFF), {})
            missed, p99, dev = row["missed_percent"], row["p99_s"] * 1e3, abs(row["iae_ratio"] - 1.0)
            was = f"; intra-process delivery off: {off['missed_percent']:.3f} %" if off else ""
            print(
                f"  real time {layout} + recorder, missed < 0.05 %: {missed:.3f} % "
                f"({_verdict(missed < 0.05)}{was})"
            )
            was = f"; off: {off['p99_s'] * 1e3:.3f} ms" if off else ""
            print(
                f"  real time {layout} + recorder, latency p99 < 0.7 ms: {p99:.3f} ms "
                f"({_verdict(p99 < 0.7)}{was})"
            )
            was = f"; off: {100 * abs(off['iae_ratio'] - 1.0):.2f} %" if off else ""
            print(
                f"  real time {layout} + recorder, IAE within 0.5 % of the core: {100 * dev:.2f} %"
                f" ({_verdict(dev <= 0.005)}{was})"
            )
            if layout == "single":
                cpu = row["cpu_percent"]
                was = f"; off: {off['cpu_percent']:.0f} %" if off else ""
                print(
                    f"  real time single + recorder, <= 25 % of a core: {cpu:.0f} % "
                    f"({_verdict(cpu <= 25.0)}{was}; an empty 1 kHz timer alone: {timer_cpu:.1f} %)"
                )
    print(f"\ntotal bench time {time.monotonic() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
