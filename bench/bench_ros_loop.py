"""Benchmark of the closed loop over ROS: four nodes in four processes on this machine.

Measures, in one run and in an isolated DDS domain:

- lockstep: samples per second of the SLFM loop (target >= 2000, twice real time at 1 kHz);
- real time at 1 kHz: achieved rate, missed periods (target < 0.5 %), latency from the
  measurement stamp to the command's arrival at the plant (p50, p99 (target < 1 ms), max) and
  the CPU use of each node.

With ``--recorder`` both runs are repeated with the recorder writing a bag (a fifth process), so
its cost shows side by side.

Usage: ``python bench/bench_ros_loop.py [--lockstep-duration S] [--realtime-duration S] [--recorder]``.
Run it on an otherwise idle machine: every other process competes for the same two cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from domain_coordinator import domain_id

from egeso_smc_ros.bringup import run_closed_loop


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="slfm")
    parser.add_argument("--controller", default="proposed")
    parser.add_argument("--lockstep-duration", type=float, default=14.0)
    parser.add_argument("--realtime-duration", type=float, default=60.0)
    parser.add_argument("--recorder", action="store_true", help="repeat both runs while recording a bag")
    args = parser.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    load = os.getloadavg()[0]
    print(
        f"{args.scenario}/{args.controller}, 4 node processes on {os.cpu_count()} cores, "
        f"load average at start {load:.2f}"
    )
    failed = False
    with domain_id() as domain:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        start = time.monotonic()
        with tempfile.TemporaryDirectory(prefix="egeso_bench_") as tmp:
            failed |= _lockstep(args, None)
            failed |= _realtime(args, None)
            if args.recorder:
                failed |= _lockstep(args, Path(tmp) / "lockstep")
                failed |= _realtime(args, Path(tmp) / "realtime")
        print(f"\ntotal bench time {time.monotonic() - start:.1f} s")
    return 1 if failed else 0


def _lockstep(args: argparse.Namespace, bag: Path | None) -> bool:
    lock = run_closed_loop(args.scenario, args.controller, "lockstep", args.lockstep_duration, bag=bag)
    rate = lock.loop["steps_per_s"]
    print(
        f"\nlockstep{' + recorder' if bag else ''}, {args.lockstep_duration:g} s of sim time: "
        f"{lock.loop['steps']:.0f} steps in {lock.loop['run_wall_s']:.2f} s -> {rate:.0f} steps/s "
        f"({rate / 1000.0:.2f}x real time at 1 kHz; target >= 2000: {'met' if rate >= 2000 else 'NOT met'})"
    )
    print("  cpu: " + _cpu(lock.loop))
    return rate < 2000


def _realtime(args: argparse.Namespace, bag: Path | None) -> bool:
    rt = run_closed_loop(args.scenario, args.controller, "realtime", args.realtime_duration, bag=bag)
    loop = rt.loop
    missed_pct = 100.0 * loop["missed"] / max(loop["steps"], 1.0)
    p99_ms = loop["latency_p99_s"] * 1e3
    print(
        f"\nreal time{' + recorder' if bag else ''} at 1 kHz for {args.realtime_duration:g} s: "
        f"{loop['steps']:.0f} periods, achieved {loop['steps'] / loop['run_wall_s']:.1f} Hz of physics, "
        f"{loop['missed']:.0f} missed periods = {missed_pct:.2f} % "
        f"(target < 0.5 %: {'met' if missed_pct < 0.5 else 'NOT met'})"
    )
    print(
        f"  latency measurement stamp -> command at plant: p50 {loop['latency_p50_s'] * 1e3:.3f} ms, "
        f"p99 {p99_ms:.3f} ms (target < 1 ms: {'met' if p99_ms < 1.0 else 'NOT met'}), "
        f"max {loop['latency_max_s'] * 1e3:.3f} ms; command timeouts {loop['command_timeouts']:.0f}"
    )
    print("  cpu: " + _cpu(loop))
    return missed_pct >= 0.5 or p99_ms >= 1.0


def _cpu(loop: dict[str, float]) -> str:
    return ", ".join(
        f"{k.removeprefix('cpu_percent_')} {v:.0f} %" for k, v in loop.items() if k.startswith("cpu_percent_")
    )


if __name__ == "__main__":
    sys.exit(main())
