"""Benchmark: when the hardware bridge's commands reach the driver, and what that does to the loop.

Runs the real-time SLFM loop at 1 kHz through the hardware bridge: observer, controller,
reference_generator, hardware_bridge and recorder in one process (``composed``), the driver
stand-in (test/fake_driver.py, theta from a 4096-count encoder) in a process of its own, as a
driver is. The set point steps at 2 s, once start-up is over. For each ``actuation_delay_samples`` of the
bridge it reads the bag and reports:

- the actuation delay the driver saw: for every period, which command it held over it (from
  the driver's own report of the voltage it applied, the servo's effort): the one answering the
  sample that opened the period (delay 0, the core's sampled-data loop), the one before (1),
  two before (2), or another (0 V, a repeat);
- the bridge's late commands (released at once, their time passed) and the driver's gaps;
- the overshoot of theta after the step, beside the core's sampled-data loop with the same
  encoder and the same constant actuation delay (bench/actuation_jitter.py).

Usage: ``python bench/bench_bridge_actuation.py [--seconds 8] [--delays 0,1,2]``.
Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import yaml
from domain_coordinator import domain_id

from egeso_smc_ros.core.metrics import overshoot
from egeso_smc_ros.runs.bag import read_bag

ROOT = Path(__file__).resolve().parents[1]
FAKE_DRIVER = Path(__import__("os").environ.get("FAKE_DRIVER", str(ROOT / "test" / "fake_driver.py")))
SLFM_PARAMS = ROOT / "config" / "ros" / "slfm.yaml"
COUNTS = 4096
STEP_TIME = 2.0  # [s] after the reference generator starts
STEP = f"{{type: step, time: {STEP_TIME}, final: 0.523}}"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from actuation_jitter import overshoot as core_overshoot  # noqa: E402


def run_delay(delay: int, seconds: float, folder: Path, env: dict[str, str]) -> dict[str, float]:
    """One real-time run through the bridge with ``actuation_delay_samples: delay``; its figures
    from the bag."""
    mode = f"delay{delay}"
    bag = folder / f"bag_{mode}"
    driver = {"timing": "realtime", "theta_units": "counts", "theta_counts_per_rev": float(COUNTS)}
    bridge = {
        "timing": "realtime",
        "theta_units": "counts",
        "theta_counts_per_rev": COUNTS,
        "applied_voltage": "driver_effort",
        "actuation_delay_samples": delay,
    }
    recorder = {"output": str(bag), "topics": ["measurement", "command", "setpoint", "/diagnostics"]}
    params = folder / f"params_{mode}.yaml"
    params.write_text(
        yaml.safe_dump(
            {
                "/**": {"ros__parameters": {"timing": "realtime"}},
                "/**/fake_driver": {"ros__parameters": driver},
                "/**/hardware_bridge": {"ros__parameters": bridge},
                "/**/recorder": {"ros__parameters": recorder},
                "/**/reference_generator": {"ros__parameters": {"setpoint_profile": STEP}},
            }
        )
    )
    ros_args = ["--ros-args", "--params-file", str(SLFM_PARAMS), "--params-file", str(params)]
    logs = [open(folder / f"{name}_{mode}.log", "wb") for name in ("driver", "loop")]
    driver_proc = subprocess.Popen(
        [sys.executable, str(FAKE_DRIVER), *ros_args], env=env, stdout=logs[0], stderr=subprocess.STDOUT
    )
    loop_nodes = ["observer", "controller", "reference_generator", "hardware_bridge", "recorder"]
    loop_proc = subprocess.Popen(
        [sys.executable, "-m", "egeso_smc_ros.nodes.composed", *loop_nodes, *ros_args],
        env=env,
        stdout=logs[1],
        stderr=subprocess.STDOUT,
    )
    try:
        time.sleep(STEP_TIME + seconds + 3.0)  # start-up (discovery, imports) and the run
    finally:
        for proc in (loop_proc, driver_proc):
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        for log in logs:
            log.close()
    contents = read_bag(bag)
    measurement = sorted(
        (m.stamp_ns, m.msg.position[0], m.msg.effort[0]) for m in contents.messages("measurement")
    )
    command = {m.stamp_ns: m.msg.effort[0] for m in contents.messages("command")}
    setpoint = [(m.log_ns, m.msg.position[0]) for m in contents.messages("setpoint")]
    stepped = next((log_ns for log_ns, r in setpoint if r != 0.0), None)
    if not command or stepped is None:
        raise RuntimeError(f"delay {delay}: no command or no step recorded (see the logs in {folder})")
    arrived = {m.stamp_ns: m.log_ns for m in contents.messages("measurement")}
    stamps = [s for s, _, _ in measurement]
    first = next(i for i, s in enumerate(stamps) if arrived[s] >= stepped and s in command)
    window = measurement[first : first + round(seconds * 1000)]
    # effort at sample j = the voltage held over the period (j-1, j); the command answering
    # sample j-1-d was held with an actuation delay of d periods.
    delays: Counter[str] = Counter()
    for j in range(first + 3, first + len(window)):
        held = measurement[j][2]
        found = next((d for d in range(3) if command.get(stamps[j - 1 - d]) == held and held != 0.0), None)
        delays[str(found) if found is not None else "other"] += 1
    theta = np.array([th for _, th, _ in window])
    t = (np.array([s for s, _, _ in window]) - window[0][0]) * 1e-9
    total = sum(delays.values())
    row: dict[str, float] = {"delay": float(delay)}
    for key in ("0", "1", "2", "other"):
        row[f"delay {key} [%]"] = 100.0 * delays.get(key, 0) / total
    row["overshoot [%]"] = overshoot(t, theta, setpoint[-1][1], float(theta[0]))
    bridge = [
        {v.key: v.value for v in status.values}
        for m in contents.messages("/diagnostics")
        for status in m.msg.status
        if status.name.endswith("hardware_bridge")
    ]
    row["late commands"] = float(bridge[-1].get("late_commands", "nan")) if bridge else float("nan")
    row["samples"] = float(len(window))
    row["gaps"] = float(int(np.sum(np.diff(np.array(stamps[first : first + len(window)])) > 1_500_000)))
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--delays", default="0,1,2", help="actuation_delay_samples to compare")
    args = parser.parse_args()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with domain_id() as domain, tempfile.TemporaryDirectory(prefix="egeso_actuation_") as tmp:
        env["ROS_DOMAIN_ID"] = str(domain)
        rows = [run_delay(int(d), args.seconds, Path(tmp), env) for d in args.delays.split(",")]
    print(f"real time 1 kHz through the bridge, theta from a {COUNTS}-count encoder, {args.seconds:g} s")
    head = list(rows[0])
    print("  " + " | ".join(f"{h:>14}" for h in head))
    for row in rows:
        print("  " + " | ".join(f"{v:>14.2f}" for v in row.values()))
    print("core sampled-data loop, same encoder, constant actuation delay:")
    for delay, held in ((0, (1.0, 0.0, 0.0)), (1, (0.0, 1.0, 0.0)), (2, (0.0, 0.0, 1.0))):
        print(f"  delay {delay}: overshoot {core_overshoot(COUNTS, held, args.seconds, 0):.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
