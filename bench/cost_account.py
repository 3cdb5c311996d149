"""The cost account of a recorded lockstep sample: where each microsecond goes, layout by layout.

    python bench/cost_account.py [--duration 10] [--layouts single,composed,separate] [--rate 1000]
    python bench/cost_account.py --timed [--duration 10] [--layouts single] [--timing realtime]

``--timed`` measures instead of sampling: every callback, timer, ``publish`` and the functions of
:data:`TIMED_FUNCTIONS` are wrapped in the bringup's processes (bench/cost_hooks, on PYTHONPATH
for that run only) and their wall time and calls added up; it prints, per process, µs a sample,
calls a sample and µs a call of each item, the callbacks' sum against the run's wall time (the
rest is the executor's take and dispatch, and waiting), beside the floor. The hooks cost about
0.5 µs a wrapped call, so the run is slower than an unwrapped one by that much per call.
``--timing realtime`` runs the loop at 1 kHz instead and adds the calls longer than 0.3 ms
(EGESO_COST_LONG) a minute, item by item, beside the periods the run missed: a period is missed
when the loop thread is busy for about a period, so these are the candidates.

Each layout runs the bringup (SLFM, proposed, lockstep, with the recorder) under py-spy
(``pip install py-spy``; a sampling profiler that reads the processes from outside, so it sees
Python time that holds the GIL and time in C++ alike), every loop process sampled ``--rate``
times a second. Each sample of a process's spinning thread is counted under the concern of the
innermost frame of the stack that :data:`CONCERNS` recognises; a stack that ends in our spin
loop's call into the executor is time in the executor's C++ (taking messages, dispatching, DDS,
waiting for the next event). Samples over the loop's samples give microseconds a loop sample,
summed over the layout's processes; the run's own wall time a sample is printed beside it, with
the floor measured in the same run (an in-process JointState round trip on the EventsExecutor,
as bench_ros_loop.py measures it) and the core alone (the sampled-data loop of the core).

py-spy's non-blocking mode does not stop the processes; the shares are statistical (a share of
1 % at 10 s and 1 kHz is about 100 samples).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ros_loop import ping_pong

from egeso_smc_ros.core.scenario import load_scenario
from egeso_smc_ros.core.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]
#: (concern, fragments of a frame's "function (path:line)"), tried in order on each frame from
#: the innermost outwards; the first match decides.
CONCERNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "recording (bag writer)",
        ("runs/bag.py", "rosbags/", "typesys/", "rosbag2/", "nodes/recorder.py", "mcap"),
    ),
    ("safety layer", ("core/safety.py",)),
    ("core (observer, law, plant step)", ("egeso_smc_ros/core/",)),
    ("command-source check", ("nodes/command_source.py",)),
    ("bookkeeping (diagnostics, statistics)", ("nodes/diagnostics.py",)),
    ("message codec (CDR)", ("nodes/messages.py",)),
    ("publish (rclpy, sending)", ("rclpy/publisher.py",)),
    ("spin loop (ours)", ("nodes/runner.py",)),
    ("node callbacks (own lines)", ("egeso_smc_ros/nodes/",)),
)
EXECUTOR = "executor C++ (take, dispatch, DDS, wait)"
#: Functions on a sample's path that ``--timed`` times (inclusive), besides every callback,
#: timer and publish.
TIMED_FUNCTIONS = (
    "egeso_smc_ros.nodes.plant_simulator:PlantSimulator.publish_sample",
    "egeso_smc_ros.nodes.plant_stepping:PlantStepper.lockstep_step",
    "egeso_smc_ros.core.sampled:SampledPlant.step",
    "egeso_smc_ros.core.sampled:SampledObserver.update",
    "egeso_smc_ros.core.sampled:SampledController.update",
    "egeso_smc_ros.nodes.command_source:SourceTaggedSubscription._on_doorbell",
    "egeso_smc_ros.nodes.command_source:CommandGate._on_message",
    "egeso_smc_ros.nodes.messages:JointStateMessage.encode",
    "egeso_smc_ros.nodes.messages:JointReader.decode",
    "egeso_smc_ros.nodes.messages:JointReader.read",
    "egeso_smc_ros.nodes.recorded:RecordedPublisher.publish",
    "egeso_smc_ros.runs.bag:BagWriter.write",
    "egeso_smc_ros.runs.bag:BagWriter.flush",
    "egeso_smc_ros.nodes.diagnostics:SampleStats.add",
    "egeso_smc_ros.nodes.diagnostics:LatencyHistogram.add",
)
RCLPY = "rclpy Python (executor side)"


def concern_of(frames: list[str]) -> str:
    """The concern of one stack (frames outermost first)."""
    for k in range(len(frames) - 1, -1, -1):
        frame = frames[k]
        for name, fragments in CONCERNS:
            if any(f in frame for f in fragments):
                if name == "spin loop (ours)" and frame.startswith("spin_until "):
                    return EXECUTOR if k == len(frames) - 1 else RCLPY
                return name
    return "other Python"


def account(raw: Path) -> dict[str, Counter[str]]:
    """Samples by concern, per loop process, of the spinning thread (stacks through our spin)."""
    found: dict[str, Counter[str]] = {}
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        processes = [f for f in frames if f.startswith("process ")]
        if not processes or "egeso_smc_ros.bringup" in processes[-1]:
            continue  # the bringup's own monitor process
        if not any(f.startswith("spin_until (egeso_smc_ros/nodes/runner.py") for f in frames):
            continue  # start-up, teardown, or another thread
        command = processes[-1].split('"')[1].split(" --ros-args")[0]
        process = command.split("egeso_smc_ros.nodes.")[-1]
        frames = frames[frames.index(processes[-1]) + 1 :]
        found.setdefault(process, Counter())[concern_of(frames)] += int(count)
    return found


def run_layout(
    layout: str, duration: float, rate: int, folder: Path
) -> tuple[dict[str, Counter[str]], float]:
    """py-spy over one bringup; (samples by process and concern, wall seconds of the run)."""
    raw, report = folder / f"{layout}.txt", folder / f"{layout}.json"
    command = ["py-spy", "record", "--nonblocking", "--idle", "--subprocesses", "-r", str(rate), "-f", "raw"]
    command += ["-o", str(raw), "--", sys.executable, "-m", "egeso_smc_ros.bringup", "--scenario", "slfm"]
    command += ["--controller", "proposed", "--mode", "lockstep", "--duration", str(duration)]
    command += ["--layout", layout, "--bag-dir", str(folder / "bags"), "--json", str(report)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or not raw.is_file():
        raise SystemExit(f"{layout}: {' '.join(command)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    import json

    loop = json.loads(report.read_text()).get("loop", {})
    wall = float(loop.get("run_wall_s", "nan"))
    return account(raw), wall


#: Of the last ``run_timed``: process -> (long calls (start, seconds, item), tick gaps (start, next)).
TIMELINES: dict[str, tuple[list[list[Any]], list[list[float]]]] = {}


def run_timed(
    layout: str, duration: float, folder: Path, timing: str = "lockstep"
) -> tuple[dict[str, dict[str, list[float]]], dict[str, float]]:
    """One bringup with the timing hooks; (process -> item -> [seconds, calls, longest call,
    long calls], the run's loop figures with ``wall_a_sample`` [s])."""
    dumps = Path(tempfile.mkdtemp(prefix=f"timed_{layout}_", dir=folder))
    report = dumps / "report.json"
    hooks = str(Path(__file__).resolve().parent / "cost_hooks")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, (hooks, str(ROOT), os.environ.get("PYTHONPATH")))),
        "EGESO_COST_ACCOUNT": str(dumps),
        "EGESO_COST_FUNCTIONS": ",".join(TIMED_FUNCTIONS),
    }
    command = [sys.executable, "-m", "egeso_smc_ros.bringup", "--scenario", "slfm"]
    command += ["--controller", "proposed", "--mode", timing, "--duration", str(duration)]
    command += ["--layout", layout]
    command += ["--bag-dir", str(folder / "bags"), "--json", str(report)]
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise SystemExit(f"{layout}: {' '.join(command)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    import json

    loop = json.loads(report.read_text()).get("loop", {})
    loop["wall_a_sample"] = float(loop.get("run_wall_s", "nan")) / max(float(loop.get("steps", 1)), 1.0)
    found = {}
    for path in dumps.glob("[0-9]*.json"):
        data = json.loads(path.read_text())
        argv = data["argv"]
        if Path(argv[0]).stem == "bringup":
            continue  # the bringup's own monitor
        ros_args = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
        process = " ".join([Path(argv[0]).stem, *argv[1:ros_args]])
        found[process] = data["totals"]
        long_calls, gaps = [], []
        timeline = path.with_name(f"{path.stem}.timeline.jsonl")
        for line in timeline.read_text().splitlines() if timeline.is_file() else []:
            batch = json.loads(line)
            long_calls += batch["long_calls"]
            gaps += batch["gaps"]
        TIMELINES[process] = (long_calls, gaps)
    return found, loop


def print_timed(layout: str, found: dict[str, dict[str, list[float]]], wall: float, floor: float) -> None:
    """Each process's items, as µs a sample (the samples its dumps saw: calls of the measurement's
    publish or callback), calls a sample and µs a call; then the callbacks' sum against the wall."""
    counts = [c for t in found.values() for item, (_, c, *_) in t.items() if item.endswith("measurement")]
    samples = int(max(counts, default=1))
    print(f"\n{layout}: {samples} samples timed; wall time of the run {wall * 1e6:.1f} us a sample")
    print(f"  {'us a sample':>11s} {'calls':>6s} {'us a call':>9s}  item (process)")
    callbacks = 0.0
    for process, totals in sorted(found.items()):
        for item, (seconds, calls, *_) in sorted(totals.items(), key=lambda kv: -kv[1][0]):
            per_sample = seconds / samples * 1e6
            if item.startswith(("callback", "timer")):
                callbacks += per_sample
            if per_sample >= 0.2:
                cells = f"{per_sample:11.1f} {calls / samples:6.2f} {seconds / calls * 1e6:9.2f}"
                print(f"  {cells}  {item} ({process})")
    print(f"  callbacks and timers, summed (inclusive; they do not nest): {callbacks:.1f} us a sample")
    rest = wall * 1e6 - callbacks
    print(f"  the rest of the wall time (executor take and dispatch, waiting): {rest:.1f} us")
    print(f"  wall = {wall * 1e6 / floor:.2f} x the floor ({floor:.1f} us)")


def print_long_calls(found: dict[str, dict[str, list[float]]], loop: dict[str, float]) -> None:
    """Real time: the items with calls longer than the hooks' threshold (EGESO_COST_LONG), a
    minute, with each one's longest, beside the periods the run missed."""
    minutes = float(loop.get("run_wall_s", "nan")) / 60.0
    steps, missed = float(loop.get("steps", 0)), float(loop.get("missed", 0))
    share = 100 * missed / max(steps, 1.0)
    print(f"\n  missed periods: {missed:.0f} of {steps:.0f} ({share:.3f} %, {missed / minutes:.1f} a minute)")
    print(f"  long calls (> {float(os.environ.get('EGESO_COST_LONG', '0.0003')) * 1e3:g} ms), a minute:")
    rows = [
        (entry[3] / minutes, entry[2], item, process)
        for process, totals in found.items()
        for item, entry in totals.items()
        if len(entry) > 3 and entry[3]
    ]
    for per_minute, longest, item, process in sorted(rows, reverse=True):
        print(f"  {per_minute:9.1f} a minute, longest {longest * 1e3:6.2f} ms  {item} ({process})")


def print_gap_causes(timelines: dict[str, tuple[list[list[Any]], list[list[float]]]]) -> None:
    """Each tick gap (a missed period) against the long callbacks and timers of its process that
    overlap it: how many gaps each item overlapped, and how many no long call did (time outside
    our callbacks: the executor, DDS, the machine)."""
    for process, (long_calls, gaps) in timelines.items():
        if not gaps:
            continue
        overlapped: Counter[str] = Counter()
        busy = []
        for start, following in gaps:
            inside = [
                (s, d, item)
                for s, d, item in long_calls
                if s < following
                and s + d > start
                and not item.startswith("timer plant_simulator realtime_tick")
            ]
            for item in {item for _, _, item in inside}:
                overlapped[item] += 1
            if not inside:
                overlapped["(no long callback or timer)"] += 1
            busy.append(
                sum(min(s + d, following) - max(s, start) for s, d, _ in inside) / (following - start)
            )
        print(f"\n  {len(gaps)} tick gaps of 1.9 periods or more ({process.split(' ')[0]}); overlapped by:")
        for item, n in overlapped.most_common(12):
            print(f"  {n:6d} gaps ({100 * n / len(gaps):5.1f} %)  {item}")
        print(f"  the long calls covered {100 * sum(busy) / len(busy):.0f} % of the gaps' time on average")


def cpu_times() -> list[int]:
    """The machine's CPU times from /proc/stat (user, nice, system, idle, iowait, irq, softirq,
    steal, ...), in clock ticks; zeros where unreadable."""
    try:
        with open("/proc/stat") as f:
            return [int(v) for v in f.readline().split()[1:11]]
    except (OSError, ValueError):
        return [0] * 10


def floor_and_core(duration: float) -> tuple[float, float]:
    """The floor (an in-process JointState round trip, as bench_ros_loop.py measures it) and the
    core's sampled-data loop alone, both in µs (a round trip, a sample), in this DDS domain."""
    scenario = load_scenario("slfm")
    n = round(duration / scenario.step) + 1
    floor = ping_pong("events", raw=False) * 1e6
    t0 = time.perf_counter()
    simulate(scenario.build_loop("proposed"), duration, scenario.step, mode="sampled")
    return floor, (time.perf_counter() - t0) / n * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--layouts", default="single,composed,separate")
    parser.add_argument("--rate", type=int, default=1000)
    parser.add_argument("--timed", action="store_true", help="wrap and time instead of sampling (no py-spy)")
    parser.add_argument(
        "--timing",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="with --timed: realtime also lists the long calls a minute beside the missed periods",
    )
    args = parser.parse_args()
    if args.timed:
        return main_timed(args)
    if shutil.which("py-spy") is None:
        print("cost_account: needs py-spy on PATH (pip install py-spy)", file=sys.stderr)
        return 2
    import domain_coordinator

    scenario = load_scenario("slfm")
    n = round(args.duration / scenario.step) + 1
    with domain_coordinator.domain_id() as domain, tempfile.TemporaryDirectory() as tmp:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        floor, core = floor_and_core(args.duration)
        short = args.duration / 5
        n_short = round(short / scenario.step) + 1
        rows = {}
        for layout in args.layouts.split(","):
            long_run, wall = run_layout(layout, args.duration, args.rate, Path(tmp))
            short_run, wall_short = run_layout(layout, short, args.rate, Path(tmp))
            found = {p: c - short_run.get(p, Counter()) for p, c in long_run.items()}
            rows[layout] = (found, (wall - wall_short) / (n - n_short) * n)
    print(f"recorded lockstep SLFM, proposed, {args.duration:g} s ({n} samples), py-spy at {args.rate} Hz")
    print(
        f"floor: JointState round trip in one process {floor:.1f} us; the core alone {core:.1f} us a sample\n"
    )
    # Each process's spinning thread: its samples' shares of the run's wall time a sample (py-spy
    # does not keep its rate over several processes; the shares are what it measures).
    walls = {layout: wall / n * 1e6 for layout, (_, wall) in rows.items()}
    cost = {
        layout: {
            concern: sum(c.get(concern, 0) / max(1, sum(c.values())) for c in found.values()) * walls[layout]
            for concern in [*(c for c, _ in CONCERNS), EXECUTOR, RCLPY, "other Python"]
        }
        for layout, (found, _) in rows.items()
    }
    print(f"{'us a sample, summed over the processes':44s}" + "".join(f"{layout:>12s}" for layout in rows))
    for concern in cost[next(iter(rows))]:
        cells = [cost[layout][concern] for layout in rows]
        if any(v >= 0.5 for v in cells):
            print(f"  {concern:42s}" + "".join(f"{v:12.1f}" for v in cells))
    print(f"  {'wall time of the run a sample':42s}" + "".join(f"{walls[layout]:12.1f}" for layout in rows))
    print(f"  {'  x the floor':42s}" + "".join(f"{walls[layout] / floor:12.2f}" for layout in rows))
    print(f"  {'  x the core alone':42s}" + "".join(f"{walls[layout] / core:12.2f}" for layout in rows))
    print("\n(the executor's line includes a process's waiting for the others: each process's thread")
    print(" is counted over the whole wall time, so a layout of k processes sums to k x the wall)")
    for layout, (found, _) in rows.items():
        seen = ", ".join(f"{p} ({sum(c.values())} samples)" for p, c in found.items())
        print(f"{layout}: {seen}")
    return 0


def main_timed(args: argparse.Namespace) -> int:
    import domain_coordinator

    with domain_coordinator.domain_id() as domain, tempfile.TemporaryDirectory() as tmp:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        floor, core = floor_and_core(args.duration)
        print(f"recorded {args.timing} SLFM, proposed, {args.duration:g} s, every callback timed")
        print(f"floor: JointState round trip in one process {floor:.1f} us; the core alone {core:.1f} us")
        for layout in args.layouts.split(","):
            before = cpu_times()
            found, loop = run_timed(layout, args.duration, Path(tmp), args.timing)
            after = cpu_times()
            print_timed(layout, found, loop["wall_a_sample"], floor)
            if args.timing == "realtime":
                print_long_calls(found, loop)
                print_gap_causes(TIMELINES)
                spent = [b - a for a, b in zip(before, after, strict=True)]
                steal = 100 * spent[7] / max(sum(spent), 1)
                print(f"  the VM's steal during the run: {steal:.2f} % of the CPUs' time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
