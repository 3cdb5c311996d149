"""Soak: what a lifecycle manager does to the hardware bridge, 100 times over.

    python bench/soak_lifecycle.py [--cycles 100]

configure / activate / deactivate / cleanup cycles (with requests the state does not allow in
each state) while the fake driver publishes at 500 Hz and a 2 V command flows every 2 ms; see
test/lifecycle_manager.py for what is judged. Prints the counts and exits 1 unless the bridge
survived every cycle, refused every wrong request and gave the driver only 0 V outside active.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from lifecycle_manager import run_cycles
from ros_harness import probe_node


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=100)
    args = parser.parse_args()
    import domain_coordinator

    with domain_coordinator.domain_id() as domain, tempfile.TemporaryDirectory() as folder:
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        with probe_node("lifecycle_soak") as probe:
            report = run_cycles(Path(folder), args.cycles, probe)
    print(f"cycles completed          {report.cycles} / {args.cycles} in {report.seconds:.1f} s")
    print(f"transitions requested     {report.transitions}")
    wrong = len(report.wrongly_accepted)
    print(f"wrong requests refused    {report.refused_as_expected} (wrongly accepted: {wrong})")
    print(f"failed transitions        {len(report.failed_transitions)}")
    print(f"voltages at the driver    {report.voltages_seen}")
    print(f"non-zero outside active   {len(report.nonzero_outside_active)}")
    print(f"crashes                   {0 if report.crashed is None else 1}")
    print(f"bridge exit status        {report.exit_status}")
    for line in (report.wrongly_accepted + report.failed_transitions)[:10]:
        print(f"  {line}")
    if report.crashed:
        print(report.crashed)
    return 0 if report.clean and report.cycles == args.cycles else 1


if __name__ == "__main__":
    raise SystemExit(main())
