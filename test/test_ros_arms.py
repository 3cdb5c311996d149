"""Two arms in one graph: two lockstep loops side by side under the namespaces arm1 and arm2.

Each loop (the four loop nodes and a recorder in one process) runs its own controller; /clock is
remapped into each namespace (``-r /clock:=clock``: lockstep time is one arm's own) and so is
/diagnostics (so that each bag holds its own arm only). Truths: the core's sampled loop of each
arm's controller (each bag's run equals it exactly), and the bags' own topic lists.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ros_harness import LOOP_NODES, SLFM_PARAMS, Processes, params_file
from test_ros_loop import TOL, core_sampled

from egeso_smc_ros.runs.analysis import analyze_bag
from egeso_smc_ros.runs.bag import read_bag

pytest.importorskip("rclpy")

pytestmark = [pytest.mark.slow, pytest.mark.ros]

ARMS = {"arm1": "proposed", "arm2": "gesobc"}
DURATION = 1.0


def test_two_namespaced_lockstep_loops_each_equal_their_own_core_run(ros_domain: int, tmp_path: Path) -> None:
    with Processes(tmp_path) as procs:
        for arm, controller in ARMS.items():
            # A parameter file per arm: its "/**/<node>" sections reach the nodes in any namespace.
            sections: dict[str, dict[str, object]] = {
                node: {"controller": controller} for node in (*LOOP_NODES, "recorder")
            }
            sections["plant_simulator"] |= {"duration": DURATION, "exit_when_finished": True}
            sections["plant_simulator"]["required_recorders"] = 1
            sections["recorder"]["output"] = str(tmp_path / arm)
            arm_params = params_file(tmp_path, f"{arm}.yaml", sections)
            args = ["--params-file", str(SLFM_PARAMS), "--params-file", str(arm_params)]
            args += ["-r", f"__ns:=/{arm}", "-r", "/clock:=clock", "-r", "/diagnostics:=diagnostics"]
            procs.start_module(
                arm, "egeso_smc_ros.nodes.composed", *LOOP_NODES, "recorder", "--ros-args", *args
            )
        for arm in ARMS:
            code, elapsed = procs.wait(arm, 120.0)
            assert code == 0, f"{arm}: status {code} after {elapsed:.1f} s:\\n{procs.log(arm)}"
            procs.no_traceback(arm)
    for arm, controller in ARMS.items():
        topics = set(read_bag(tmp_path / arm).topics)
        assert topics and all(t.startswith(f"/{arm}/") for t in topics), (arm, sorted(topics))
        assert f"/{arm}/clock" in topics and f"/{arm}/diagnostics" in topics, sorted(topics)
        analysed = analyze_bag(tmp_path / arm)
        assert analysed.controller == controller
        ref = core_sampled("slfm", controller, DURATION)
        run = analysed.run
        np.testing.assert_array_equal(run.t, ref.t)
        np.testing.assert_allclose(run.x, ref.x, rtol=0, atol=TOL)
        np.testing.assert_allclose(run.u, ref.u, rtol=0, atol=TOL)
        statuses = {
            s.name for m in read_bag(tmp_path / arm).messages(f"/{arm}/diagnostics") for s in m.msg.status
        }
        assert statuses and all(n.startswith(f"egeso_smc_ros: {arm}/") for n in statuses), statuses
    # The two controllers differ, so equal runs would mean one arm drove the other's plant.
    runs = [analyze_bag(tmp_path / arm).run.u for arm in ARMS]
    assert np.max(np.abs(runs[0] - runs[1])) > 1e-3
