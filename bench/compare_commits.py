"""Before and after, side by side: the recorded lockstep loop of an earlier commit against this tree.

    python bench/compare_commits.py --before 714140b [--layout single] [--no-recorder] [--pairs 5]

The earlier commit is checked out into a temporary git worktree; the runs alternate between it
and this working tree (before, after, before, after, ...), each a lockstep SLFM run (proposed
controller, ``--duration`` s of sim time) in ``--layout`` with or without the recorder, its
nodes' processes importing the tree under test (``PYTHONPATH``, from a neutral working
directory: ``python -m`` puts the current directory first on the path). Alternation is what
makes the figures comparable here: this VM's speed drifts by 1.5 x within a day. Prints each
run's microseconds a sample and the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ONE_RUN = """
import json, sys, tempfile, pathlib
from egeso_smc_ros.runs.closed_loop import run_closed_loop
layout, duration, recorded = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1"
bag = pathlib.Path(tempfile.mkdtemp()) / "bag" if recorded else None
run = run_closed_loop("slfm", "proposed", "lockstep", duration, bag=bag, layout=layout, watch_samples=False)
print(json.dumps({"us": run.loop["run_wall_s"] / run.loop["steps"] * 1e6}))
"""


def one_run(tree: Path, args: argparse.Namespace, folder: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cmd = [sys.executable, "-c", ONE_RUN, args.layout, str(args.duration), "0" if args.no_recorder else "1"]
    out = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out.strip().splitlines()[-1])["us"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", required=True, help="the earlier commit (any git revision)")
    parser.add_argument("--layout", default="single", choices=("single", "composed", "separate"))
    parser.add_argument("--no-recorder", action="store_true")
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--duration", type=float, default=14.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(before), args.before],
            check=True,
        )
        try:
            runs: dict[str, list[float]] = {"before": [], "after": []}
            for pair in range(args.pairs):
                for label, tree in (("before", before), ("after", ROOT)):
                    runs[label].append(one_run(tree, args, Path(tmp)))
                before_us, after_us = runs["before"][-1], runs["after"][-1]
                print(f"pair {pair + 1}: before {before_us:7.1f} us, after {after_us:7.1f} us", flush=True)
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)], check=False
            )
    b, a = statistics.median(runs["before"]), statistics.median(runs["after"])
    recorder = "without" if args.no_recorder else "with"
    change = 100 * (a / b - 1)
    print(f"{args.layout} {recorder} the recorder, median of {args.pairs} pairs:", end=" ")
    print(f"before {b:.1f} us a sample, after {a:.1f} us ({change:+.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
