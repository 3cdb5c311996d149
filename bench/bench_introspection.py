"""Benchmark: what looking at a running real-time loop costs it.

A real-time SLFM run at 1 kHz, with the recorder, in each process layout, once left alone and
once looked at while it runs, the way a user looks at a loop in a robot stack:

- a late subscriber on every loop topic with the publisher's own QoS (reliable, transient local:
  what ``ros2 topic echo`` takes by default), one after another, each gone after its first
  messages but the one on joint_states, kept to the end of the run (the way
  robot_state_publisher-like consumers join and stay);
- a recorder started late in a process of its own, stopped after a few seconds;
- with the upstream ``ros2`` command line (``.ros2cli``, or ``ros2`` on PATH): ``ros2 topic echo
  --once`` of measurement, estimate and command, ``ros2 topic hz /command``, ``ros2 node info
  /controller`` and ``ros2 param dump /controller``.

The same with the hardware bridge in the simulator's place (``bridge``: the driver stand-in of
test/fake_driver.py in a process of its own): the bridge's faults and late commands.

Printed side by side, per layout: missed periods, command timeouts (ticks at which the simulator
held 0 V for want of a command), late commands, the latency, and the floor of the same run (an
in-process reliable round trip). The rule this measures: looking at the loop costs it no command
timeout and no more missed periods than the same run left alone.

Usage::

    python bench/bench_introspection.py [--realtime-duration S] [--layouts single,separate]
    python bench/bench_introspection.py --looks joiners,echo --timeline   # which look, and when
    python bench/bench_introspection.py --set middleware_priority=40      # a loop parameter, both rows
    python bench/bench_introspection.py --look NAMESPACE   # (internal) the looking process

Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from domain_coordinator import domain_id

from egeso_smc_ros.runs.bag import DEFAULT_TOPICS
from egeso_smc_ros.runs.closed_loop import LAYOUTS, run_closed_loop

ROOT = Path(__file__).resolve().parents[1]
#: The loop's own topics: what the recorder takes, less /clock and /diagnostics.
LOOP_TOPICS = tuple(topic for topic in DEFAULT_TOPICS if not topic.startswith("/"))


def ros2_command() -> list[str] | None:
    """The ``ros2`` command (the kit's in ``.ros2cli``, else one on PATH), or None."""
    kit = ROOT / ".ros2cli"
    if (kit / "env.sh").is_file():
        return ["bash", "-c", f". '{kit}/env.sh' && exec ros2 \"$@\"", "ros2"]
    return ["ros2"] if shutil.which("ros2") else None


def _wait_for_run(node: object, executor: object, limit: float = 60.0) -> bool:
    """Spin until the simulator (or the bridge) reports a started run."""
    from diagnostic_msgs.msg import DiagnosticArray

    from egeso_smc_ros.nodes.qos import DIAGNOSTICS_QOS

    started = [False]

    def on_status(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get("started") == "True" or values.get("lifecycle") == "active":
                started[0] = True

    node.create_subscription(DiagnosticArray, "/diagnostics", on_status, DIAGNOSTICS_QOS)  # type: ignore[attr-defined]
    end = time.monotonic() + limit
    while not started[0] and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)  # type: ignore[attr-defined]
    return started[0]


#: The graph without the ros2 daemon (it outlives the bench), given time to discover the loop.
NO_DAEMON = ("--no-daemon", "--spin-time", "5")
LOOKS = ("joiners", "recorder", "echo", "hz", "info", "dump")


def look(namespace: str, tmp: Path, looks: tuple[str, ...] = LOOKS, timeline: bool = False) -> int:
    """The looking process: late joiners, a late recorder, the ros2 command line."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("introspection_bench")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if not _wait_for_run(node, executor):
        print("look: no run started", file=sys.stderr)
        return 1
    # The publisher's QoS, as `ros2 topic echo` takes it by default.
    joined_qos = QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    got: dict[str, int] = {}
    began = time.time()

    def said(what: str) -> None:
        if timeline:
            print(f"look: {time.time() - began:6.2f} s {what}", flush=True)

    for topic in LOOP_TOPICS if "joiners" in looks else ():
        said(f"joiner on {topic}")
        got[topic] = 0
        sub = node.create_subscription(
            JointState,
            f"{namespace}/{topic}",
            lambda _m, t=topic: got.__setitem__(t, got[t] + 1),
            joined_qos,
            raw=True,
        )
        end = time.monotonic() + 3.0
        while not got[topic] and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if topic != "joint_states":  # an echo leaves; a robot-stack consumer of joint_states stays
            node.destroy_subscription(sub)
    recorder = (
        None
        if "recorder" not in looks
        else subprocess.Popen(
            [
                sys.executable,
                "-m",
                "egeso_smc_ros.nodes.recorder",
                "--ros-args",
                "-r",
                f"__ns:={namespace or '/'}",
                "-p",
                f"output:={tmp / 'late_bag'}",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )
    end = time.monotonic() + 3.0
    while recorder and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    if recorder:
        said("late recorder stopped")
        recorder.send_signal(signal.SIGINT)
    ros2 = ros2_command()
    if ros2:
        commands = [
            *(
                ["topic", "echo", "--once", *NO_DAEMON, f"{namespace}/{t}"]
                for t in ("measurement", "estimate", "command")
            ),
            ["topic", "hz", f"{namespace}/command"],
            ["node", "info", *NO_DAEMON, f"{namespace}/controller"],
            ["param", "dump", *NO_DAEMON, f"{namespace}/controller"],
        ]
        for args in commands:
            if args[1] not in looks:
                continue
            said(f"ros2 {' '.join(a for a in args if a not in NO_DAEMON)}")
            proc = subprocess.Popen([*ros2, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            end = time.monotonic() + (3.0 if args[1] == "hz" else 15.0)
            while proc.poll() is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)  # the joiners keep taking messages
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout=10)
    if recorder:
        recorder.wait(timeout=10)
        said(f"late recorder ended ({recorder.returncode})")
    cli = "yes" if ros2 else "no"
    print(f"look: messages taken by the late joiners at their join {got}; ros2 command line: {cli}")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def missed_each_second(bag: Path) -> list[int]:
    """The simulator's missed periods in each second of the run, from its /diagnostics."""
    from egeso_smc_ros.runs.bag import read_bag

    counts = [
        int(values["missed_periods"])
        for m in read_bag(bag).messages("/diagnostics")
        for status in m.msg.status
        if status.name.endswith("plant_simulator")
        for values in [{kv.key: kv.value for kv in status.values}]
        if "missed_periods" in values
    ]
    return [b - a for a, b in itertools.pairwise(counts)]


def row(args: argparse.Namespace, layout: str, looked: bool, tmp: Path) -> dict[str, float]:
    looker = None
    tmp.mkdir(parents=True, exist_ok=True)
    if looked:
        looker = subprocess.Popen(
            [sys.executable, __file__, "--look", "", "--tmp", str(tmp), "--looks", args.looks]
            + ["--timeline"] * args.timeline
        )
    try:
        run = run_closed_loop(
            "slfm",
            "proposed",
            "realtime",
            args.realtime_duration,
            bag=None if args.no_recorder else tmp / f"bag_{layout}_{int(looked)}",
            layout=layout,
            watch_samples=False,
            loop_overrides=dict(args.set),
        )
    finally:
        if looker is not None:
            looker.wait(timeout=120)
    loop = run.loop
    if args.timeline and not args.no_recorder:
        print(f"  missed periods a second: {missed_each_second(tmp / f'bag_{layout}_{int(looked)}')}")
    steps = max(loop["steps"], 1.0)
    figures = {
        "missed": loop["missed"],
        "missed_percent": 100.0 * loop["missed"] / steps,
        "timeouts": loop.get("command_timeouts", float("nan")),
        "late_percent": 100.0 * loop.get("late_commands", float("nan")) / steps,
    }
    label = f"{layout}, {'looked at' if looked else 'left alone'}"
    print(
        f"  {label:<22} {loop['steps']:>6.0f} periods, missed {loop['missed']:4.0f} = "
        f"{figures['missed_percent']:5.3f} %, command timeouts {figures['timeouts']:3.0f}, late commands "
        f"{figures['late_percent']:5.2f} %, latency p99 {loop['latency_p99_s'] * 1e3:5.3f} max "
        f"{loop['latency_max_s'] * 1e3:6.2f} ms",
        flush=True,
    )
    return figures


def bridge_row(args: argparse.Namespace, looked: bool, tmp: Path) -> dict[str, float]:
    """The hardware bridge in the simulator's place: observer, controller, reference generator,
    bridge and recorder in one process, the driver stand-in (test/fake_driver.py) in its own;
    the bridge's faults and late commands from the bag's /diagnostics."""
    import yaml

    from egeso_smc_ros.runs.bag import read_bag

    tmp.mkdir(parents=True, exist_ok=True)
    bag = tmp / "bridge_bag"
    params = tmp / "bridge.yaml"
    bridge = {"timing": "realtime", "applied_voltage": "driver_effort"}
    sections = {
        "/**": {"timing": "realtime", **dict(args.set)},
        "/**/fake_driver": {"timing": "realtime"},
        "/**/hardware_bridge": bridge,
        "/**/recorder": {"output": str(bag)},
    }
    params.write_text(yaml.safe_dump({k: {"ros__parameters": v} for k, v in sections.items()}))
    ros_args = [
        "--ros-args",
        "--params-file",
        str(ROOT / "config/ros/slfm.yaml"),
        "--params-file",
        str(params),
    ]
    nodes = ["observer", "controller", "reference_generator", "hardware_bridge", "recorder"]
    with open(tmp / "driver.log", "wb") as driver_log, open(tmp / "loop.log", "wb") as loop_log:
        procs = [
            subprocess.Popen(
                [sys.executable, str(ROOT / "test/fake_driver.py"), *ros_args],
                stdout=driver_log,
                stderr=subprocess.STDOUT,
            ),
            subprocess.Popen(
                [sys.executable, "-m", "egeso_smc_ros.nodes.composed", *nodes, *ros_args],
                stdout=loop_log,
                stderr=subprocess.STDOUT,
            ),
        ]
        looker = None
        if looked:
            looker = subprocess.Popen(
                [sys.executable, __file__, "--look", "", "--tmp", str(tmp), "--looks", args.looks]
            )
        try:
            time.sleep(args.realtime_duration)  # a bench: the run lasts this long, looked at or not
            if looker is not None:
                looker.wait(timeout=120)
        finally:
            for proc in reversed(procs):
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
    statuses = [
        {v.key: v.value for v in status.values}
        for m in read_bag(bag).messages("/diagnostics")
        for status in m.msg.status
        if status.name.endswith("hardware_bridge")
    ]
    last = statuses[-1] if statuses else {}
    faults = sum(int(float(v)) for k, v in last.items() if k.startswith("faults "))
    figures = {
        "faults": float(faults),
        "late": float(last.get("late_commands", "nan")),
        "measurements": float(last.get("measurements", "nan")),
    }
    label = f"bridge, {'looked at' if looked else 'left alone'}"
    print(
        f"  {label:<22} {figures['measurements']:>6.0f} driver samples, faults {faults:3.0f}"
        f" ({', '.join(f'{k} {v}' for k, v in last.items() if k.startswith('faults ')) or 'none'}),"
        f" late commands {figures['late']:5.0f}",
        flush=True,
    )
    return figures


def _assignment(text: str) -> tuple[str, object]:
    """``name=value`` with the value read as YAML (``40`` an int, ``true`` a bool)."""
    import yaml

    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected PARAMETER=VALUE")
    return name, yaml.safe_load(value)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realtime-duration", type=float, default=30.0)
    parser.add_argument(
        "--layouts", default=",".join((*LAYOUTS, "bridge")), help="process layouts, and `bridge`"
    )
    parser.add_argument("--rounds", type=int, default=1, help="alternating rounds of the two rows")
    parser.add_argument("--no-recorder", action="store_true", help="the loop rows without the recorder")
    parser.add_argument(
        "--looks", default=",".join(LOOKS), help=f"what looks at the loop, of {','.join(LOOKS)}"
    )
    parser.add_argument(
        "--set",
        metavar="PARAMETER=VALUE",
        action="append",
        type=_assignment,
        default=[],
        help="a parameter of every loop node in both rows (e.g. middleware_priority=40); repeatable",
    )
    parser.add_argument(
        "--timeline", action="store_true", help="when each look came, and the missed periods a second"
    )
    parser.add_argument("--look", metavar="NAMESPACE", help=argparse.SUPPRESS)
    parser.add_argument("--tmp", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.look is not None:
        return look(args.look, args.tmp, tuple(args.looks.split(",")), args.timeline)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from bench_ros_loop import ping_pong  # the floor, measured the same way as the loop bench

    print(f"on {os.cpu_count()} cores, load average at start {os.getloadavg()[0]:.2f}")
    failures = 0
    with domain_id() as domain, tempfile.TemporaryDirectory(prefix="egeso_look_") as folder:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        floor = ping_pong("events", raw=False)
        print(f"floor: reliable JointState round trip in one process {floor * 1e6:.1f} us")
        print(f"\nreal time at 1 kHz, {args.realtime_duration:g} s, with the recorder")
        for layout in [name for name in args.layouts.split(",") if name]:
            if layout == "bridge":
                for k in range(args.rounds):
                    alone = bridge_row(args, False, Path(folder) / f"bridge_{k}_alone")
                    looked = bridge_row(args, True, Path(folder) / f"bridge_{k}_looked")
                    ok = looked["faults"] <= alone["faults"]
                    failures += not ok
                    print(
                        f"  -> bridge: {looked['faults'] - alone['faults']:+.0f} faults while looked at"
                        f" ({'met' if ok else 'NOT met'})"
                    )
                continue
            missed = {False: 0.0, True: 0.0}
            timeouts = 0.0
            for k in range(args.rounds):
                for looked in (False, True):
                    figures = row(args, layout, looked, Path(folder) / f"{layout}_{k}_{int(looked)}")
                    missed[looked] += figures["missed"]
                    timeouts += figures["timeouts"] if looked else 0.0
            # Missed periods come one by one, at random: a count of n is n +- sqrt(n) (Poisson), so
            # "no more than left alone" is judged within three of those.
            bound = missed[False] + 3.0 * math.sqrt(missed[False] + 1.0)
            ok = timeouts == 0 and missed[True] <= bound
            failures += not ok
            print(
                f"  -> {layout}, {args.rounds} round(s): missed {missed[False]:.0f} left alone,"
                f" {missed[True]:.0f} looked at (noise bound {bound:.0f});"
                f" {timeouts:.0f} command timeouts while looked at"
                f" ({'met' if ok else 'NOT met'})"
            )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    sys.exit(main())
